"""One run of a scenario: its prior map first, then the closed loop, then the results.

The prior map is built (or found in the cache) only when a component needs one; the results
folder is :mod:`orchard_sim.harness.results`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchard_sim.config import Scenario
from orchard_sim.harness.closed_loop import RunResult, drive_closed_loop
from orchard_sim.harness.nav_setup import NavStack
from orchard_sim.harness.prior_map import prior_map_for
from orchard_sim.harness.results import write_results
from orchard_sim.scoring.metrics import Metric
from orchard_sim.scoring.navigation import MOVING_SPEED_MPS
from orchard_sim.sim.truth import GroundTruth
from orchard_sim.viz.recorder import NullRecorder


def simulate(
    scenario: Scenario,
    recorder: NullRecorder | None = None,
    observers: Sequence[Callable[[NavStack], Any]] = (),
    keep_lidar_points: bool = True,
) -> RunResult:
    """Run a scenario in memory (see :func:`~orchard_sim.harness.closed_loop.drive_closed_loop`).

    A localizer that needs a prior map and is given none gets the cached map of the
    scenario's orchard, built first (the mapping route driven) when there is none; the
    result's ``notes`` say which.

    A scenario with ``obstacles`` is driven a second time without them (same seed, nothing
    recorded) for ``time_lost_s``: how much longer the drive took with them, from the robot's
    first motion to the end (NaN unless both runs completed the route).

    Raises:
        ScenarioError: If the route, the nav components or the vector map are refused.
    """
    map_path, note = prior_map_for(scenario)
    result = drive_closed_loop(scenario, map_path, recorder, observers, keep_lidar_points)
    if scenario.obstacles:
        clear = drive_closed_loop(
            scenario.model_copy(update={"obstacles": ()}), map_path, keep_lidar_points=False
        )
        result.metrics.update(time_lost_metrics(result, clear))
    return dataclasses.replace(result, notes=(note,) if note else ())


def drive_duration_s(truth: GroundTruth) -> float:
    """Time from the robot's first motion to the end of the run (0 if it never moved).

    A localizer's start-up (waiting for a fix, a first match) is not driving: the two runs
    ``time_lost_s`` compares may spend different times standing at the start.
    """
    speed = np.linalg.norm(truth.linear_velocity_mps[:, :2], axis=1)
    moving = np.flatnonzero(speed > MOVING_SPEED_MPS)
    return float(truth.time_s[-1] - truth.time_s[moving[0]]) if len(moving) else 0.0


def time_lost_metrics(with_obstacles: RunResult, clear: RunResult) -> dict[str, Metric]:
    """``time_lost_s`` and ``clear_duration_s`` from a run and the same run without obstacles."""
    both = (
        with_obstacles.metrics["route_completed"].value == 1
        and clear.metrics["route_completed"].value == 1
    )
    clear_s = drive_duration_s(clear.truth)
    lost = drive_duration_s(with_obstacles.truth) - clear_s if both else float("nan")
    return {
        "time_lost_s": Metric(
            lost,
            "s",
            "drive time (first motion to end) minus that of the same route without obstacles",
        ),
        "clear_duration_s": Metric(
            clear_s, "s", "drive time (first motion to end) of the same route without obstacles"
        ),
    }


def run_scenario(
    scenario: Scenario, out_dir: str | Path, recorder: NullRecorder | None = None
) -> RunResult:
    """Run a scenario and write its results folder (atomically: see ``harness.results``)."""
    result = simulate(scenario, recorder, keep_lidar_points=False)
    write_results(scenario, result, out_dir)
    return result
