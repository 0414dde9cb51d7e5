"""One run of a scenario: its prior map first, then the closed loop, then the results.

The prior map is built (or found in the cache) only when a component needs one; the results
folder is :mod:`orchard_sim.harness.results`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from orchard_sim.config import Scenario
from orchard_sim.harness.closed_loop import RunResult, drive_closed_loop
from orchard_sim.harness.nav_setup import NavStack
from orchard_sim.harness.prior_map import prior_map_for
from orchard_sim.harness.results import write_results
from orchard_sim.scoring.metrics import Metric
from orchard_sim.viz.recorder import NullRecorder


def simulate(
    scenario: Scenario,
    recorder: NullRecorder | None = None,
    observers: Sequence[Callable[[NavStack], Any]] = (),
) -> RunResult:
    """Run a scenario in memory (see :func:`~orchard_sim.harness.closed_loop.drive_closed_loop`).

    A localizer that needs a prior map and is given none gets the cached map of the
    scenario's orchard, built first (the mapping route driven) when there is none; the
    result's ``notes`` say which.

    A scenario with ``obstacles`` is driven a second time without them (same seed, nothing
    recorded) for ``time_lost_s``: how much longer the route took with them (NaN unless both
    runs completed it).

    Raises:
        ScenarioError: If the route, the nav components or the vector map are refused.
    """
    map_path, note = prior_map_for(scenario)
    result = drive_closed_loop(scenario, map_path, recorder, observers)
    if scenario.obstacles:
        clear = drive_closed_loop(scenario.model_copy(update={"obstacles": ()}), map_path)
        result.metrics.update(time_lost_metrics(result.metrics, clear.metrics))
    return dataclasses.replace(result, notes=(note,) if note else ())


def time_lost_metrics(
    with_obstacles: dict[str, Metric], clear: dict[str, Metric]
) -> dict[str, Metric]:
    """``time_lost_s`` and ``clear_duration_s`` from a run and the same run without obstacles."""
    both = with_obstacles["route_completed"].value == 1 and clear["route_completed"].value == 1
    lost = with_obstacles["duration_s"].value - clear["duration_s"].value if both else float("nan")
    return {
        "time_lost_s": Metric(
            lost, "s", "duration minus that of the same route without obstacles (both completed)"
        ),
        "clear_duration_s": Metric(
            clear["duration_s"].value, "s", "duration of the same route without obstacles"
        ),
    }


def run_scenario(
    scenario: Scenario, out_dir: str | Path, recorder: NullRecorder | None = None
) -> RunResult:
    """Run a scenario and write its results folder (atomically: see ``harness.results``)."""
    result = simulate(scenario, recorder)
    write_results(scenario, result, out_dir)
    return result
