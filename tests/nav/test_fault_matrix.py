"""Every registered localizer against the faults its sensors can have, in the closed loop.

One run per localizer schedules the faults of the sensors it reads, one after the other, and
each fault is held to what a localizer that knows when it is wrong must do: never state a
covariance its error breaks for longer than it takes a measurement to contradict it
(misleading time), no error beyond that while claiming a mode (silent error), and leave its
mode within a bound when an input it relies on is gone (detect). Frozen streams repeat
their last message with fresh stamps (a hung driver); a stuck encoder stops counting; a
spike knocks the IMU for 0.1 s (20 m/s^2, 3 rad/s: 17 degrees of heading if integrated).

Before the checks of issue 17's last part (measured on these runs, seed 0): a frozen LiDAR
pulled ``ndt`` / ``ndt_only`` back onto the frozen sweep (silent 1.8 / 3.9 m, misleading
2.1 / 3.8 s); a frozen RTK fix moved ``ndt`` 3.6 m; frozen encoders catching up made ``ndt``
jump 4.7 m and stand still 61 % of the run; a gyro knock left ``gnss_ins_ekf`` misleading
for 1 s; a frozen IMU went unnoticed; ``lio_sam_gnss`` stayed 1-1.3 m off after a kidnap,
misleading 1.4-4.5 s; ``ndt`` took float fixes 1.5 m off after corrections returned (silent
2.8 m).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from orchard_sim.config import Scenario
from orchard_sim.harness.run import simulate
from tests.nav.test_ins import dense_canopy, field_run, open_sky
from tests.nav.test_lio_sam import tag_alley

KNOCK = {"accel_mps2": [20.0, 0.0, 0.0], "gyro_radps": [0.0, 0.0, 3.0]}
SECTOR = {"azimuth_deg": 90.0, "width_deg": 120.0}  # mud on the window, the left third
# The biases jump (a knock, a temperature step): 0.1 m/s^2 forward, 0.01 rad/s about z.
BIAS_STEP = {"accel_mps2": [0.1, 0.0, 0.0], "gyro_radps": [0.0, 0.0, 0.01]}


def _fault(kind: str, start_s: float, duration_s: float | None = None, **extra: Any) -> dict:
    window = {} if duration_s is None else {"duration_s": duration_s}
    return {"kind": kind, "start_s": start_s, **window, **extra}


def _clear(seed: int, localizer: str) -> Scenario:
    """Open canopy with the LiDAR, driven on whatever the estimate says (lio_sam drifts)."""
    scenario = field_run(seed, localizer, {"porosity": 1.0}, 40.0)
    nav = scenario.nav.model_copy(update={"controller_params": {"max_position_sd_m": None}})
    return scenario.model_copy(update={"nav": nav})


LIDAR_INERTIAL = (  # GNSS gone so that the LiDAR carries the filter
    [
        # To the end of the run: after a frozen IMU the filter is lost until a fix, and the
        # receiver's first fixed solutions under this canopy are 8-9 cm off while it reports
        # 0.9 cm (multipath; misleading 0.7 s in rtk, an issue of the receiver's model and
        # the EKF's belief of it, not of these faults: see tests/nav/test_ins.py).
        _fault("gnss_outage", 6.0, 60.0),
        _fault("frozen", 9.0, 2.0, sensor="lidar"),
        _fault("imu_spike", 12.0, **KNOCK),
        _fault("imu_bias_step", 14.0, 4.0, **BIAS_STEP),
        _fault("lidar_sector", 18.0, 5.0, **SECTOR),
        _fault("frozen", 26.0, 1.0, sensor="imu"),
    ],
    {0: 0.15, 1: 0.6, 5: 0.15},
)

KIDNAP_MISLEADING_S = {"april_lio_sam": 0.6}
"""How long a kidnap may mislead, where not 0.15 s: until the next tag confirms it when the
registration did not see the move. In the tag alley the along-track geometry is weak (the
wires and the canopy look alike 1 m on): on an AVX2-only machine, whose Embree rounds hits
differently (tests/sensors/test_lidar.py), KISS-ICP registered the sweep across the 1 m kidnap
3.7 cm from the IMU's prediction, so only the tags said it; misleading 0.38 / 0.58 / 0.38 s,
seeds 0-2, the second or third camera frame at 5 Hz (2026-12-25; 0.08 s for seed 0 on the
machine the matrix was written on, where the registration refused that sweep)."""

# localizer: (scenario, faults, {fault index: largest detect_s}). Faults in the order they
# happen; each one's metrics stop where the next begins.
MATRIX: dict[str, tuple[Any, list[dict], dict[int, float]]] = {
    "gnss_ins_ekf": (
        open_sky,
        [
            _fault("frozen", 5.0, 1.0, sensor="imu"),
            _fault("frozen", 8.0, 2.0, sensor="gnss"),
            _fault("encoder_stuck", 12.0, 3.0, wheel="rear_left"),
            _fault("frozen", 16.0, 3.0, sensor="wheel_odometry"),
            _fault("imu_spike", 20.0, **KNOCK),
        ],
        {0: 0.15, 1: 0.6},
    ),
    "ins_only": (  # lost within seconds of driving off: nothing left to detect
        open_sky,
        [_fault("imu_spike", 8.0, **KNOCK), _fault("frozen", 14.0, 1.0, sensor="imu")],
        {},
    ),
    "ndt": (
        dense_canopy,
        [
            _fault("frozen", 8.0, 2.0, sensor="lidar"),
            _fault("frozen", 13.0, 2.0, sensor="gnss"),
            _fault("frozen", 17.0, 3.0, sensor="wheel_odometry"),
            _fault("imu_spike", 21.0, **KNOCK),
            _fault("frozen", 23.0, 1.0, sensor="imu"),
            _fault("lidar_sector", 25.0, 3.0, **SECTOR),
        ],
        {0: 0.5, 4: 0.15},
    ),
    "ndt_only": (
        dense_canopy,
        [
            _fault("frozen", 8.0, 2.0, sensor="lidar"),
            _fault("encoder_stuck", 13.0, 3.0, wheel="front_right"),
            _fault("imu_spike", 19.0, **KNOCK),
            _fault("frozen", 22.0, 1.0, sensor="imu"),
            _fault("lidar_sector", 25.0, 3.0, **SECTOR),
        ],
        {0: 0.5, 3: 0.15},
    ),
    "kiss_icp_ins": (dense_canopy, *LIDAR_INERTIAL),
    "sift_icp_ins": (dense_canopy, *LIDAR_INERTIAL),
    "lio_sam": (
        _clear,
        [  # (its sigma passes 1 m within 20 s or so: lost, nothing left to detect)
            _fault("frozen", 5.0, 1.0, sensor="imu"),
            _fault("frozen", 8.0, 2.0, sensor="lidar"),
            _fault("imu_spike", 13.0, **KNOCK),
            _fault("lidar_blackout", 16.0, 3.0),
        ],
        {0: 0.15, 1: 0.6, 3: 0.6},
    ),
    "lio_sam_gnss": (
        _clear,
        [  # The kidnap once the receiver has fixed again (5-8 s after corrections return):
            # while it has only float fixes the kidnap is invisible. With the kidnap at 19 s
            # (corrections back at 17 s) the float fixes stated 0.15 m, were 0.7 m off, in the
            # kidnap's direction: they agreed with the moved estimate until RTK, 4.5 s.
            _fault("frozen", 5.0, 2.0, sensor="gnss"),
            _fault("rtk_lost", 9.0, 4.0),
            _fault("kidnap", 22.0, offset_m=[1.0, 0.0]),
        ],
        {0: 2.5, 1: 0.15},
    ),
    "april_lio_sam": (
        tag_alley,
        [
            _fault("frozen", 8.0, 2.0, sensor="camera"),
            _fault("lidar_blackout", 14.0, 3.0),
            _fault("kidnap", 22.0, offset_m=[1.0, 0.0]),
        ],
        # The kidnap: the LiDAR registration refuses the sweep across it (its 0.98 m are
        # stated at once) and the next tag confirms it; measured, seed 0: seen in 0.1 s,
        # misleading 0.08 s, 1.5 s to be back within 3 cm. Where the registration does not
        # see the move, the tags alone say it (KIDNAP_MISLEADING_S): seen in 0.4 / 0.6 /
        # 0.4 s, seeds 0-2, on an AVX2-only machine.
        {1: 1.5, 2: 0.7},
    ),
    "april_lio_sam_gnss": (
        tag_alley,
        [
            _fault("gnss_outage", 8.0, 4.0),
            _fault("frozen", 14.0, 2.0, sensor="camera"),
            _fault("frozen", 19.0, 2.0, sensor="lidar"),
        ],
        {0: 0.15, 2: 2.0},
    ),
}


@pytest.mark.parametrize("localizer", sorted(MATRIX))
def test_each_localizer_knows_when_its_inputs_fail(localizer: str) -> None:
    make, faults, detect_within_s = MATRIX[localizer]
    base = make(0, localizer)
    scenario = base.model_validate({**base.model_dump(), "faults": faults})
    result = simulate(scenario)
    m = result.metrics
    assert m["collisions"].value == 0
    for k, fault in enumerate(faults):
        prefix = f"fault{k}_{fault['kind']}"
        what = f"{prefix} ({fault.get('sensor', '')})"
        # Every fault began before the route ended (NaN: no estimate after its start).
        assert math.isfinite(m[f"{prefix}_misleading_s"].value), what
        # A kidnap is invisible until the next fix or tag: 0.1 s; nothing else may mislead.
        bound = KIDNAP_MISLEADING_S.get(localizer, 0.15) if fault["kind"] == "kidnap" else 0.0
        assert m[f"{prefix}_misleading_s"].value <= bound, what
        if fault["kind"] != "kidnap":
            assert m[f"{prefix}_silent_error"].value == 0.0, what
        if k in detect_within_s:
            assert m[f"{prefix}_detect_s"].value < detect_within_s[k], what
    # Beside the faults' windows: the run's other estimates, less a kidnap's bounded time.
    claimed_s = float(np.sum(result.estimate.mode != "lost")) / scenario.sim.control_rate_hz
    kidnapped_s = sum(
        m[f"fault{k}_kidnap_misleading_s"].value
        for k, fault in enumerate(faults)
        if fault["kind"] == "kidnap"
    )
    misleading = m["loc_misleading_fraction"].value - kidnapped_s / claimed_s
    assert misleading < 0.005
