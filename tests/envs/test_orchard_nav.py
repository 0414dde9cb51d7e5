"""The Gymnasium environment passes gymnasium's own checker and behaves as documented."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import orchard_sim.envs  # noqa: F401  (registers OrchardNav-v0)
from orchard_sim.config import Scenario
from orchard_sim.envs.orchard_nav import OrchardNavEnv

SMALL = Scenario.model_validate(
    {
        "orchard": {"n_rows": 3, "trees_per_row": 4},
        "route": {"alleys": [0]},
        "sim": {"max_duration_s": 20.0},
    }
)


@pytest.fixture(scope="module")
def env():
    e = OrchardNavEnv(SMALL, render_mode="rgb_array")
    yield e
    e.close()


def test_passes_gymnasiums_env_checker(env) -> None:
    check_env(env, skip_render_check=False)


def test_same_seed_same_episode_and_progress_is_rewarded(env) -> None:
    def episode(seed: int) -> tuple[list[float], dict]:
        obs, _ = env.reset(seed=seed)
        rewards = []
        for _ in range(30):
            obs, reward, terminated, truncated, _ = env.step(np.array([1.0, 0.0]))
            rewards.append(reward)
            assert not terminated and not truncated
        return rewards, obs

    a, obs_a = episode(3)
    b, obs_b = episode(3)
    assert a == b
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    _, obs_c = episode(4)
    assert not np.array_equal(obs_a["imu"], obs_c["imu"])  # other noise
    # Driving straight down the alley at ~1 m/s for 3 s: ~2.5 m of progress (with the ramp).
    assert 1.5 < sum(a) < 3.2
    assert obs_a["lidar"].min() < 5.0  # trees and posts either side
    assert obs_a["gnss"][3] in (1.0, 2.0, 4.0, 5.0)


def test_driving_into_a_row_terminates_with_a_penalty() -> None:
    env = OrchardNavEnv(SMALL, observation=("imu",))
    env.reset(seed=0)
    total, terminated = 0.0, False
    # Turn left on the spot to face the row's end post 3 m away, then drive at it.
    for k in range(200):
        action = np.array([0.0, 1.0]) if k < 12 else np.array([0.8, 0.0])
        _, reward, terminated, _, info = env.step(action)
        total += reward
        if terminated:
            break
    env.close()
    assert terminated and info["collisions"] >= 1
    assert total < -5.0


def test_make_by_id_and_render() -> None:
    env = gymnasium.make("OrchardNav-v0", scenario=SMALL, render_mode="rgb_array")
    env.reset(seed=1)
    frame = env.render()
    env.close()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 5
