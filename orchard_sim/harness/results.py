"""A run's results folder: what :func:`orchard_sim.harness.run.run_scenario` writes.

``config.yaml`` (the resolved scenario), ``truth.tum`` / ``truth.npz`` (ground truth),
``estimate.tum``, ``path.csv``, the ``vector_map/`` the robot was given, ``orchard.csv`` (the
true layout as a survey table, for plots), ``metrics.json``, the sensor logs (``gnss.csv``,
``imu.npz``, ``wheel_odometry.npz``), ``calibration.yaml`` (what the robot believed about its
mounts, wheels and site field: all the nav stack was given of itself) and
``calibration_truth.yaml`` (how far each belief was from the simulated world). The folder is
staged and moved into place whole, so a folder that exists is complete and a failed run never
touches an earlier one.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nav_stack.atomic_io import atomic_folder
from nav_stack.messages import Extrinsics
from nav_stack.planning.path import PlannedPath
from orchard_sim.config import Scenario, scenario_to_yaml
from orchard_sim.harness.closed_loop import RunResult
from orchard_sim.scoring.metrics import write_metrics
from orchard_sim.sensors.calibration import robot_calibration
from orchard_sim.sensors.suite import SensorLog
from orchard_sim.sim.truth import write_tum
from orchard_sim.world.survey import export_survey


def write_results(scenario: Scenario, result: RunResult, out_dir: str | Path) -> None:
    """Write the results folder of a run (see the module docstring), atomically."""
    with atomic_folder(out_dir) as staging:
        (staging / "config.yaml").write_text(scenario_to_yaml(scenario))
        result.truth.write_tum(staging / "truth.tum")
        result.truth.save_npz(staging / "truth.npz")
        track = result.estimate
        write_tum(staging / "estimate.tum", track.time_s, track.position_m, track.quat_wxyz)
        if result.path is not None:
            write_path_csv(result.path, staging / "path.csv")
        result.nav.vector_map.save(staging / "vector_map")
        export_survey(result.layout, staging / "orchard.csv")
        write_metrics(result.metrics, staging / "metrics.json")
        write_sensor_logs(result.sensor_log, staging)
        write_calibration(scenario, result, staging)


def _extrinsics_dict(extrinsics: Extrinsics) -> dict[str, list[float]]:
    return {
        "translation_m": [float(v) for v in extrinsics.translation_m],
        "quat_wxyz": [float(v) for v in extrinsics.quat_wxyz],
    }


def write_calibration(scenario: Scenario, result: RunResult, folder: Path) -> None:
    """``calibration.yaml`` (the belief side the nav stack had) and ``calibration_truth.yaml``."""
    calibration = robot_calibration(scenario)
    context = result.nav.context
    believed: dict[str, Any] = {
        "realism": scenario.realism.profile,
        "extrinsics": {
            "gnss_antenna": _extrinsics_dict(context.gnss_antenna),
            "imu": _extrinsics_dict(context.imu),
        },
        **calibration.as_dict(),
    }
    for name in ("lidar", "camera"):
        readings = result.sensor_log.readings.get(name)
        if readings:
            believed["extrinsics"][name] = _extrinsics_dict(readings[0].extrinsics)
    (folder / "calibration.yaml").write_text(yaml.safe_dump(believed, sort_keys=False))
    (folder / "calibration_truth.yaml").write_text(
        yaml.safe_dump(calibration.truth_dict(), sort_keys=False)
    )


def write_sensor_logs(log: SensorLog, folder: Path) -> None:
    """GNSS fixes as CSV (with their true errors), IMU and encoder samples as NumPy archives.

    LiDAR scans and camera frames are not written: a 90 s run holds 15 million points.
    """
    fixes = log.readings.get("gnss", [])
    if fixes:
        rows = []
        for fix, truth in zip(fixes, log.truth["gnss"], strict=True):
            rows.append(
                [
                    fix.stamp_s,
                    fix.latitude_deg,
                    fix.longitude_deg,
                    fix.height_m,
                    int(fix.quality),
                    fix.satellites_used,
                    *fix.sigma_enu_m,
                    *truth.error_enu_m,
                    truth.view.clear,
                    truth.view.blocked_fraction,
                ]
            )
        header = (
            "stamp_s,latitude_deg,longitude_deg,height_m,quality,satellites_used,"
            "sigma_e_m,sigma_n_m,sigma_u_m,true_error_e_m,true_error_n_m,true_error_u_m,"
            "clear_satellites,blocked_fraction"
        )
        np.savetxt(
            folder / "gnss.csv",
            np.array(rows),
            delimiter=",",
            header=header,
            comments="",
            fmt="%.9g",
        )
    samples = log.readings.get("imu", [])
    if samples:
        np.savez(
            folder / "imu.npz",
            stamp_s=np.array([s.stamp_s for s in samples]),
            specific_force_mps2=np.array([s.specific_force_mps2 for s in samples]),
            angular_velocity_radps=np.array([s.angular_velocity_radps for s in samples]),
            magnetic_field_t=np.array([s.magnetic_field_t for s in samples]),
        )
    ticks = log.readings.get("wheel_odometry", [])
    if ticks:
        np.savez(
            folder / "wheel_odometry.npz",
            stamp_s=np.array([m.stamp_s for m in ticks]),
            ticks=np.array([m.ticks for m in ticks]),
            ticks_per_revolution=ticks[0].ticks_per_revolution,
        )


def write_path_csv(path: PlannedPath, out: Path) -> None:
    """The planned path: one row per point with heading, curvature, speed and turn flag."""
    np.savetxt(
        out,
        np.column_stack(
            [
                path.arc_length_m,
                path.points_xy_m,
                path.heading_rad,
                path.curvature_per_m,
                path.speed_mps,
                path.in_turn.astype(int),
            ]
        ),
        delimiter=",",
        header="arc_length_m,x_m,y_m,heading_rad,curvature_per_m,speed_mps,in_turn",
        comments="",
        fmt="%.6g",
    )
