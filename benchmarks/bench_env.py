"""OrchardNav-v0: environment steps per second, alone and vectorised, and a new orchard's cost.

Issue 16: a vectorised version (``gymnasium.make_vec``, sync and async) with its throughput
on this machine's two cores. The env is the default scenario (3 × 8 trees, all four
observation parts, ideal realism, the LiDAR at 10 Hz), 0.1 s per step; every measurement
drives ``STEPS`` steps at half speed after a reset, in one process run:

- one env (``gymnasium.make``);
- two envs, ``vectorization_mode="sync"`` (one process, in turn) and ``"async"`` (a process
  each): env steps per second is ``2 × vector steps / s``;
- ``reset(options={"new_orchard": True})``: the wall time of growing a new orchard (layout,
  MuJoCo model, ray-casting BVH, route) and resetting.

    .venv/bin/python benchmarks/bench_env.py
"""

from __future__ import annotations

import time

import gymnasium
import numpy as np

ENV_ID = "orchard_sim.envs:OrchardNav-v0"
STEPS = 200


def single_steps_per_s() -> float:
    """Env steps per second of one environment."""
    env = gymnasium.make(ENV_ID, normalize_actions=True)
    env.reset(seed=0)
    action = np.array([0.33, 0.0], dtype=np.float32)
    tic = time.perf_counter()
    for _ in range(STEPS):
        env.step(action)
    rate = STEPS / (time.perf_counter() - tic)
    env.close()
    return rate


def vector_steps_per_s(mode: str, num_envs: int = 2) -> float:
    """Env steps per second (all envs together) of ``num_envs`` envs in ``mode``."""
    envs = gymnasium.make_vec(
        ENV_ID, num_envs=num_envs, vectorization_mode=mode, normalize_actions=True
    )
    envs.reset(seed=list(range(num_envs)))
    action = np.tile(np.array([0.33, 0.0], dtype=np.float32), (num_envs, 1))
    tic = time.perf_counter()
    for _ in range(STEPS):
        envs.step(action)
    rate = num_envs * STEPS / (time.perf_counter() - tic)
    envs.close()
    return rate


def new_orchard_s(resets: int = 5) -> np.ndarray:
    """Wall times (s) of resets that grow a new orchard."""
    env = gymnasium.make(ENV_ID)
    env.reset(seed=0)
    out = []
    for k in range(resets):
        tic = time.perf_counter()
        env.reset(seed=k + 1, options={"new_orchard": True})
        out.append(time.perf_counter() - tic)
    env.close()
    return np.array(out)


def main() -> None:
    """Print the three throughputs and the reset cost."""
    one = single_steps_per_s()
    sync = vector_steps_per_s("sync")
    asyn = vector_steps_per_s("async")
    print(f"OrchardNav-v0, default scenario, {STEPS} steps of 0.1 s each:")
    print(f"  one env              {one:6.1f} env steps/s  ({one * 0.1:.1f}x real time)")
    print(f"  make_vec sync,  2    {sync:6.1f} env steps/s  ({sync / one:.2f}x one env)")
    print(f"  make_vec async, 2    {asyn:6.1f} env steps/s  ({asyn / one:.2f}x one env)")
    grow = new_orchard_s()
    print(
        f"  reset with a new orchard: median {np.median(grow):.2f} s, "
        f"max {grow.max():.2f} s ({len(grow)} resets)"
    )


if __name__ == "__main__":
    main()
