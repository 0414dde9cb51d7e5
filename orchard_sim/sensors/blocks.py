"""Work over a range of rays cut into one block per thread.

Embree's traces (:mod:`.embree_scene`) and the compiled per-ray kernels (:mod:`.lidar_kernel`)
run without holding the GIL, so a range of independent rays cut into blocks runs on every
core. Each ray's result is written by the one block that holds it, whatever the cut, so it is
the same, to the bit, on any number of threads.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

import numpy as np

T = TypeVar("T")


class BlockRunner:
    """Runs ``work(start, stop)`` over ``[0, n)`` in blocks, one per thread.

    Args:
        threads: Threads the work is spread over (the calling one included).
    """

    def __init__(self, threads: int) -> None:
        self.threads = max(1, threads)
        self._pool: ThreadPoolExecutor | None = None

    def blocks(self, n: int, min_block: int) -> list[tuple[int, int]]:
        """The ``(start, stop)`` blocks ``[0, n)`` is cut into.

        At most one per thread, none shorter than ``min_block`` (one block when ``n`` is too
        small to share).
        """
        count = max(1, min(self.threads, n // max(min_block, 1)))
        # The cuts np.linspace(0, n, count + 1) made (the same for every n < 5,000 and the
        # scans' sizes on 1-8 threads), in integers: a microsecond, not ten, and a LiDAR scan
        # cuts some twenty ranges.
        cuts = [i * n // count for i in range(count + 1)]
        return list(itertools.pairwise(cuts))

    def run(self, work: Callable[[int, int], T], n: int, min_block: int) -> list[T]:
        """``work(start, stop)`` for each block, the first on this thread.

        Returns the results in block order. ``work`` must release the GIL to gain anything
        (compiled ``nogil`` kernels, Embree's traces).
        """
        parts = self.blocks(n, min_block)
        if len(parts) == 1:
            return [work(*parts[0])]
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="blocks")
        futures = [self._pool.submit(work, a, b) for a, b in parts[1:]]
        first = work(*parts[0])
        return [first] + [f.result() for f in futures]

    def concatenated(
        self, work: Callable[[int, int], tuple[np.ndarray, ...]], n: int, min_block: int
    ) -> tuple[np.ndarray, ...]:
        """:meth:`run` for work that returns arrays.

        Each array is joined over the blocks, in block order: what one block over ``[0, n)``
        would have returned.
        """
        done = self.run(work, n, min_block)
        if len(done) == 1:
            return done[0]
        return tuple(np.concatenate(parts) for parts in zip(*done, strict=True))

    def close(self) -> None:
        """Stop the threads (running afterwards starts them again)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
