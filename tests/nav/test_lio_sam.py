"""LIO-SAM on gtsam: RTK accuracy with GNSS factors in the open, an honest ``lost`` without;
with AprilTag factors, a bounded error where it is lost, robust to a wrong tag id."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from nav_stack.localization.lio_sam import AprilLioSam
from nav_stack.messages import FixQuality
from orchard_sim.config import Scenario
from orchard_sim.harness import nav_setup
from orchard_sim.harness.run import simulate
from tests.nav.test_ins import dense_canopy, field_run


@pytest.mark.parametrize("seed", [0, 1])
def test_with_gnss_factors_the_graph_holds_rtk_accuracy_in_the_open(seed: int) -> None:
    result = simulate(field_run(seed, "lio_sam_gnss", {"porosity": 1.0}, 40.0))
    metrics = result.metrics
    # Measured, seeds 0 and 1: 3.5 and 2.9 cm horizontal RMS (gnss_ins_ekf: 2.3 cm on seed 0);
    # 2026-12-24 on an AVX-512 host (NumPy's SIMD power differs from libm's in the last bit,
    # so the closed loop drives a little differently): 2.6 cm on seed 1.
    assert metrics["route_completed"].value == 1.0
    assert metrics["loc_ate_horizontal_rmse"].value < 0.05
    # In mode rtk while the receiver has its fix, and not once it has lost it. Whether it
    # does lose it is the world's (a satellite behind a post or wire, a slip: on that host
    # seed 1's receiver was float 16.6-22.6 s and the localizer in rtk 67 % of the run; seed
    # 0's stayed fixed, 92 %), so the share of the whole run is not what is tested. Measured:
    # rtk 100 % / 97.7 % of the time the latest fix was fixed (after the first keyframe in
    # rtk; the rest is the keyframe that takes the first fix again), 0.3 % of the time it
    # was float (the one estimate before the float fix arrived).
    fixes = result.sensor_log.readings["gnss"]
    fix_s = np.array([fix.stamp_s for fix in fixes])
    fixed = np.array([fix.quality == FixQuality.RTK_FIXED for fix in fixes])
    track = result.estimate
    latest = np.searchsorted(fix_s, track.time_s, side="right") - 1
    held = (latest >= 0) & fixed[np.maximum(latest, 0)]
    after = track.time_s >= track.time_s[np.flatnonzero(track.mode == "rtk")[0]]
    in_rtk = track.mode == "rtk"
    assert np.mean(in_rtk[held & after]) > 0.95
    if np.any(~held & after):
        assert np.mean(in_rtk[~held & after]) < 0.02
    # Its covariances hold the errors (horizontal NEES, measured 1.38 / 0.82; 0.14-0.21 while
    # the odometry-scale consider term grew with all the distance driven).
    assert metrics["loc_nees"].value < 4.0
    assert metrics["loc_misleading_fraction"].value < 0.01


def test_without_gnss_it_says_lost_before_its_error_is_large() -> None:
    # No GNSS after the alignment: the magnetometer's heading (3 deg sigma) turns the whole
    # trajectory, so the lateral sigma passes 1 m after ~20 m and the localizer says lost
    # (the controller stops the robot). Measured, seed 0: lost at 20.6 s, 0.52 m error then.
    scenario = dense_canopy(0, "lio_sam")
    # Driven on a doubtful estimate (the controller's stop at 0.5 m would hold the robot
    # before the localizer has drifted far enough to say lost, which is what this tests).
    nav = scenario.nav.model_copy(update={"controller_params": {"max_position_sd_m": None}})
    result = simulate(scenario.model_copy(update={"nav": nav}))
    estimate = result.estimate
    true_xy = np.column_stack(
        [
            np.interp(estimate.time_s, result.truth.time_s, result.truth.position_m[:, k])
            for k in (0, 1)
        ]
    )
    error = np.linalg.norm(estimate.position_m[:, :2] - true_xy, axis=1)
    confident = estimate.mode != "lost"
    assert confident.any() and (~confident).any()
    assert error[confident].max() < 1.0
    assert result.metrics["loc_mode_lost_fraction"].value > 0.2


def tag_alley(
    seed: int,
    localizer: str,
    camera: bool = True,
    tag_spacing_m: float = 5.0,
    duration_s: float = 45.0,
) -> Scenario:
    """Down alley 0 of a 36 m row under field realism, no GNSS after the alignment, the left
    camera on the tags of row 1 (every 5 m; at 0.8 m, below the lowest leaves at 1 m)."""
    return Scenario.model_validate(
        {
            "seed": seed,
            "orchard": {
                "n_rows": 3,
                "trees_per_row": 12,
                "tags": {"height_m": 0.8, "spacing_m": tag_spacing_m},
            },
            "route": {"alleys": [0]},
            # Driven on whatever the estimate says: these tests measure how far each
            # localizer drifts along the row (the controller's stop on a doubtful estimate,
            # max_position_sd_m, would end lio_sam's run before it says lost).
            "nav": {"localizer": localizer, "controller_params": {"max_position_sd_m": None}},
            "sim": {"max_duration_s": duration_s},
            "sensors": {"camera": {"enabled": camera, "mount": "left", "rate_hz": 5.0}},
            "realism": {
                "profile": "field",
                "gnss": {"time_to_first_fix_s": 0.0, "rtk_convergence_s": 0.0},
            },
        }
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tags_keep_the_error_bounded_where_lio_sam_loses_itself(seed: int) -> None:
    # LIO-SAM alone: the magnetometer's heading and the alley's weak along-track geometry
    # let its sigma pass 1 m, it says lost and the robot stops short of the row's end. With
    # reprojection factors per tag sighting it drives the row in "tag" mode. Measured, seeds
    # 0-2: 5.0 / 2.4 / 5.7 cm RMS, 0.08-0.28 m at most (the first tags, seen with the
    # magnetometer's heading), "tag" 83-94 % of the run; lio_sam lost 55 % (14-65 cm RMS over
    # what it drove).
    tags = simulate(tag_alley(seed, "april_lio_sam")).metrics
    alone = simulate(tag_alley(seed, "lio_sam", camera=False)).metrics
    assert tags["route_completed"].value == 1.0
    assert tags["loc_ate_horizontal_rmse"].value < 0.1
    # Neither states a covariance its errors break (horizontal NEES 2 when right; measured,
    # seeds 0-2: with tags 0.3-1.1, alone 0.6-1.2, never misleading).
    for metrics in (tags, alone):
        assert metrics["loc_nees"].value < 4.0
        assert metrics["loc_misleading_fraction"].value < 0.01
    assert tags["loc_mode_tag_fraction"].value > 0.75
    assert tags["loc_mode_lost_fraction"].value < 0.05
    assert alone["route_completed"].value == 0.0
    assert alone["loc_mode_lost_fraction"].value > 0.4


@pytest.mark.parametrize("seed", [0, 1])
def test_on_tags_the_stated_sd_stays_small_so_the_follower_drives_the_row(seed: int) -> None:
    # With the follower's default hold (stated horizontal SD past 0.5 m stops the robot).
    # The odometry-scale consider term (2 % of the travel) counted from the last GNSS fix
    # only, never from a tag: without GNSS the stated SD grew with all the distance driven
    # on tags (0.72 m after 26 m, 0.03-0.07 m off), and the robot was held at 26 m of this
    # 36 m row. Counted from each sighting's keyframe: measured, seeds 0 / 1, the row driven,
    # stated SD at most 0.10 / 0.09 m (sqrt of the x and y variances' sum), NEES 1.1 / 0.30,
    # never misleading. Seed 1's NEES was 0.75 with KISS-ICP's tight default criterion: the
    # coarse one (LIO_SAM_KISS_CONVERGENCE) left it 2.4 cm RMS off instead of 3.7 under the
    # same stated SD, whose floor on tags is consider terms (per axis: the alignment fix's
    # correlated share 1.6 cm, 2 % of the ~1 m since the sighting's keyframe, the lever
    # arm's 1 cm). The lower bound says the stated SD is not several times the error.
    scenario = tag_alley(seed, "april_lio_sam")
    scenario = scenario.model_validate(
        {**scenario.model_dump(), "nav": {"localizer": "april_lio_sam"}}
    )
    result = simulate(scenario)
    m = result.metrics
    assert m["route_completed"].value == 1.0
    covariance = result.estimate.covariance
    driving = result.estimate.time_s > 5.0  # after the first tags
    stated_sd_m = np.sqrt(covariance[driving, 0, 0] + covariance[driving, 1, 1])
    assert stated_sd_m.max() < 0.3
    assert 0.2 < m["loc_nees"].value < 3.0
    assert m["loc_misleading_fraction"].value < 0.01


def test_a_tag_id_swapped_in_the_survey_does_not_pull_the_estimate_away(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Two tags of row 1 facing alley 0, 10 m apart, swap ids in the survey the robot gets:
    # each sighting of either lies hundreds of pixels from where the estimate expects it and
    # is gated out (before the gate, the Huber kernel alone left the graph indeterminate);
    # the other tags hold the estimate. Measured, seed 0: 4.3 cm RMS, 0.11 m at most (the
    # same run with the true survey: 5.5 cm, 0.13 m).
    survey = nav_setup.surveyed_tag_map

    def swapped(layout, rng):  # type: ignore[no-untyped-def]
        tag_map = survey(layout, rng)
        row_1 = np.flatnonzero(
            (tag_map.normal_xy[:, 1] < -0.5) & (np.abs(tag_map.centre_xyz_m[:, 1] - 6.0) < 0.3)
        )
        a, b = row_1[2], row_1[4]
        ids = tag_map.tag_id.copy()
        ids[[a, b]] = ids[[b, a]]
        return dataclasses.replace(tag_map, tag_id=ids)

    monkeypatch.setattr(nav_setup, "surveyed_tag_map", swapped)
    metrics = simulate(tag_alley(0, "april_lio_sam")).metrics
    assert metrics["route_completed"].value == 1.0
    assert metrics["loc_ate_horizontal_rmse"].value < 0.1
    assert metrics["loc_horizontal_max"].value < 0.3


def test_the_error_grows_with_the_tag_spacing() -> None:
    # The tag study's spacing test in small (its sweep, scenarios/papers/april_lio_sam/
    # spacing.yaml, runs five seeds at 0.3 m/s: 4.2 / 4.3 / 6.4 / 7.1 cm RMS at 3 / 5 / 7 /
    # 10 m). Here at 1 m/s over three seeds; measured: 4.7 / 3.9 / 6.0 cm at 3 m (4.9 mean),
    # 8.4 / 5.8 / 8.0 cm at 10 m (7.4 mean, 1.5 times).
    rmse = {
        spacing: np.mean(
            [
                simulate(tag_alley(seed, "april_lio_sam", tag_spacing_m=spacing))
                .metrics["loc_ate_horizontal_rmse"]
                .value
                for seed in (0, 1, 2)
            ]
        )
        for spacing in (3.0, 10.0)
    }
    assert rmse[10.0] > 1.3 * rmse[3.0]


def test_frames_made_on_threads_and_frames_not_detected_change_nothing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The camera makes its frames on a worker thread and the detector runs on its own; a
    # frame in which every tag that could be sighted already was is not detected. The run
    # must be the same, to the bit, as one that detects every frame; and the sensor log keeps
    # the frames without their pixels.
    scenario = tag_alley(0, "april_lio_sam", duration_s=20.0)
    skipping = simulate(scenario)
    monkeypatch.setattr(AprilLioSam, "_could_add", lambda self, view, w, h: True)
    detecting_all = simulate(scenario)
    graph, every = skipping.nav.localizer, detecting_all.nav.localizer
    assert graph.frames_not_detected > 0.3 * len(graph.timings_s["tag_detection"])
    assert every.frames_not_detected == 0
    assert graph.tag_factors == every.tag_factors > 10
    np.testing.assert_array_equal(skipping.estimate.position_m, detecting_all.estimate.position_m)
    frames = skipping.sensor_log.readings["camera"]
    assert len(frames) == skipping.metrics["camera_messages"].value >= 90  # 5 Hz, 20 s
    assert all(frame.image_rgb.shape == (0, 0, 3) for frame in frames)


class _FailingOnce:
    """An iSAM2 whose next update with new factors raises as gtsam's
    IndeterminantLinearSystemException does (a RuntimeError); otherwise the real one."""

    def __init__(self, isam: Any) -> None:
        self._isam = isam
        self.raised = False

    def update(self, *args: Any) -> Any:
        if args and not self.raised:
            self.raised = True
            raise RuntimeError("Indeterminant linear system detected while working near x42")
        return self._isam.update(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._isam, name)


def test_a_graph_that_cannot_be_solved_starts_again_instead_of_ending_the_run() -> None:
    # iSAM2 raised IndeterminantLinearSystemException once (near v88, lio_sam without GNSS,
    # a mapping drive); uncaught it ended the run. Here the update of the keyframe after
    # 15 s raises: the graph starts again at that keyframe from the filter's state, the
    # run goes on, the tags bring the estimate back. Measured, seed 0: 1 restart, 4.8 cm
    # RMS (4.8 without the failure), never misleading, every keyframe in the map.
    localizers: list[AprilLioSam] = []

    class Rider:
        def __init__(self, nav: Any) -> None:
            self.graph = nav.localizer
            self.installed = False
            localizers.append(self.graph)

        def update(self, message: Any) -> None:
            if self.graph.stamp_s > 15.0 and not self.installed:
                self.graph.isam = _FailingOnce(self.graph.isam)
                self.installed = True

    result = simulate(tag_alley(0, "april_lio_sam"), observers=[Rider])
    graph = localizers[0]
    assert graph.graph_restarts == 1
    m = result.metrics
    assert m["route_completed"].value == 1.0
    assert m["loc_ate_horizontal_rmse"].value < 0.1
    assert m["loc_misleading_fraction"].value < 0.01
    assert len(graph._keyframe_poses) == len(graph.keyframe_clouds) == graph.keyframes + 1
    assert len(graph.keyframe_map()) > 1000
