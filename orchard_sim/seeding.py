"""One seed per run, split into independent child generators by purpose.

``numpy.random.SeedSequence(seed).spawn`` gives statistically independent streams; each
purpose always takes the same child, so adding a consumer of one stream never changes the
numbers of another. New purposes are appended to :data:`STREAMS`, never inserted.
"""

from __future__ import annotations

import numpy as np

STREAMS = ("world", "sensors", "nav", "map_survey")


def child_generators(seed: int) -> dict[str, np.random.Generator]:
    """A generator per purpose in :data:`STREAMS`, all derived from ``seed``."""
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {
        name: np.random.default_rng(child) for name, child in zip(STREAMS, children, strict=True)
    }
