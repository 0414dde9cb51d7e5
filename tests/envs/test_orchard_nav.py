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


def test_a_tiled_orchard_renders_the_whole_orchard_as_it_drives() -> None:
    frames = {}
    for tiling in ("off", "on"):
        scenario = SMALL.model_copy(
            update={
                "orchard": SMALL.orchard.model_copy(update={"trees_per_row": 20}),
                "sim": SMALL.sim.model_copy(
                    update={"physics_tiling": tiling, "max_duration_s": 60.0}
                ),
            }
        )
        env = OrchardNavEnv(scenario, render_mode="rgb_array")
        env.reset(seed=1)
        shots = [env.render()]
        for _ in range(250):  # 25 s down the alley: the physics window moves
            *_, terminated, truncated, _ = env.step(np.array([1.0, 0.0], np.float32))
            assert not (terminated or truncated)
        shots.append(env.render())
        tiles = env.session.tiling
        assert (tiles is not None and tiles.compiles >= 2) or tiling == "off"
        env.close()
        frames[tiling] = shots
    for plain, tiled in zip(frames["off"], frames["on"], strict=True):
        np.testing.assert_array_equal(plain, tiled)


def test_make_by_module_id_in_a_fresh_interpreter() -> None:
    """No import first: gymnasium imports ``orchard_sim.envs`` from the id itself."""
    import subprocess
    import sys

    code = (
        "import gymnasium\n"
        "env = gymnasium.make('orchard_sim.envs:OrchardNav-v0', observation=('imu',))\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(env.spec.id, env.spec.max_episode_steps, obs['imu'].shape)\n"
        "env.close()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["OrchardNav-v0", "1200", "(6,)"]


def test_normalized_actions_and_bounded_observations_pass_the_checker_without_warnings() -> None:
    import warnings

    env = OrchardNavEnv(SMALL, normalize_actions=True)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env, skip_render_check=True)
        messages = [str(w.message) for w in caught]
        assert not [m for m in messages if "normali" in m or "unbounded" in m.lower()], messages
        assert env.action_space.low.tolist() == [-1.0, -1.0]
        for name, space in env.observation_space.spaces.items():
            assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)), name
        # Full throttle, normalised, is the Scout's top speed (1.5 m/s).
        env.reset(seed=0)
        for _ in range(30):
            env.step(np.array([1.0, 0.0], dtype=np.float32))
        speed = float(np.linalg.norm(env.session.sim.state.linear_velocity_mps[:2]))
        assert speed == pytest.approx(1.5, abs=0.1)
        # The IMU part is bounded by the unit's full scale (4 g, 500 deg/s by default).
        imu = env.observation_space["imu"]
        assert imu.high[0] == pytest.approx(4 * 9.81, rel=1e-6)
        assert imu.high[3] == pytest.approx(np.radians(500.0), rel=1e-6)
    finally:
        env.close()


def test_a_new_orchard_each_episode_and_the_same_one_for_the_same_seed() -> None:
    env = OrchardNavEnv(SMALL, observation=("route",))
    try:
        env.reset(seed=0)
        first = env.layout.tree_base_xyz_m.copy()
        env.reset(seed=0, options={"new_orchard": True})
        grown = env.layout.tree_base_xyz_m.copy()
        env.reset(seed=5, options={"new_orchard": True})
        other = env.layout.tree_base_xyz_m.copy()
        env.reset(seed=0, options={"new_orchard": True})
        again = env.layout.tree_base_xyz_m.copy()
        env.reset(seed=1)  # no option: the orchard stays
        kept = env.layout.tree_base_xyz_m.copy()
    finally:
        env.close()
    assert not np.array_equal(first, grown)  # planting jitter differs
    assert not np.array_equal(grown, other)
    np.testing.assert_array_equal(grown, again)
    np.testing.assert_array_equal(again, kept)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_steps_two_orchards(mode: str) -> None:
    envs = gymnasium.make_vec(
        "orchard_sim.envs:OrchardNav-v0",
        num_envs=2,
        vectorization_mode=mode,
        scenario=SMALL,
        observation=("imu", "gnss"),
        normalize_actions=True,
    )
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs["imu"].shape == (2, 6)
        for _ in range(5):
            obs, reward, terminated, _, _ = envs.step(np.array([[0.5, 0.0], [0.5, 0.0]]))
        assert reward.shape == (2,) and not terminated.any()
        # Each moved forward: more progress than the lateral cost of standing.
        assert np.all(reward > 0.0)
    finally:
        envs.close()
