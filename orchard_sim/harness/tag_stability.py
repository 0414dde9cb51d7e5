"""The tag study's detection-stability test, on rendered field-camera frames.

Detection rate and pose error of the AprilTag detector against occlusion, illumination and
distance.

The robot stands in alley 0 with its left camera (``sensors.camera.mount: left``) looking
square across the alley at a tag of row 1 (16 cm, 36h11, under field realism: lens
distortion, auto exposure, noise, the calibration the robot believes); each condition is
seen from three places along the alley (the tag straight across, and 0.25 m to either side).
Per condition and seed: the share of frames in which the tag is decoded with its id, and the
error of the detector's tag position (solvePnP, IPPE square, with the believed intrinsics)
against the true one in the camera's optical frame, and that error against the covariance
the detection states (the position NEES, 3 on average where the covariance is right). Seeds
change the orchard (tree and tag placement), the camera's noise and its calibration error.

    python -m orchard_sim.harness.tag_stability OUT.csv [--seeds 5]

Conditions: leaves over the tag's upper part (``orchard.tags.occlusion_fraction`` 0-50 %,
at 2 m), the sun's diffuse intensity (0.1-1.0 with little ambient light, at 2 m), and the
distance (1-6 m, no occlusion, default light).
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from nav_stack.atomic_io import atomic_file
from nav_stack.perception.apriltag import AprilTagDetector
from orchard_sim.config import Scenario
from orchard_sim.sensors.base import SensorContext
from orchard_sim.sensors.camera import MUJOCO_TO_OPTICAL, Camera
from orchard_sim.world.build import TAG_HALF_THICKNESS_M, build_model
from orchard_sim.world.layout import generate_layout

OCCLUSIONS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
SUN_INTENSITIES = (0.1, 0.2, 0.4, 0.7, 1.0)
DISTANCES_M = (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0)
OFFSETS_M = (-0.25, 0.0, 0.25)
"""Where along the alley the camera stands, from straight across the tag."""
WARM_UP_FRAMES = 5
"""Frames rendered first and not scored."""
LEFT_MOUNT_Y_M = 0.20
"""The left camera's offset from base_link (robot.xml): its distance to the tag is the
robot's minus this."""


@dataclass(frozen=True)
class Condition:
    """One condition of the test: what is varied and its value."""

    factor: str
    value: float
    distance_m: float
    occlusion: float
    sun_intensity: float


def conditions() -> list[Condition]:
    """Every condition of the test (module docstring)."""
    out = [Condition("occlusion", o, 2.0, o, 0.8) for o in OCCLUSIONS]
    out += [Condition("sun_intensity", i, 2.0, 0.0, i) for i in SUN_INTENSITIES]
    out += [Condition("distance_m", d, d, 0.0, 0.8) for d in DISTANCES_M]
    return out


def measure(condition: Condition, seed: int) -> dict[str, Any]:
    """Detection rate and position errors for one condition and seed."""
    scenario = Scenario.model_validate(
        {
            "seed": seed,
            "orchard": {
                "n_rows": 3,
                "trees_per_row": 8,
                "tags": {"height_m": 0.8, "occlusion_fraction": condition.occlusion},
                "lighting": {"intensity": condition.sun_intensity, "ambient": 0.15},
            },
            "sensors": {
                "camera": {"enabled": True, "mount": "left", "tag_detection_range_m": 10.0}
            },
            "realism": {"profile": "field"},
        }
    )
    layout = generate_layout(scenario.orchard, np.random.default_rng(seed))
    tags = layout.tags
    facing_alley_0 = np.flatnonzero(
        (tags.normal_xy[:, 1] < -0.5) & (np.abs(tags.centre_xyz_m[:, 1] - 6.0) < 0.5)
    )
    index = int(facing_alley_0[len(facing_alley_0) // 2])
    centre = tags.centre_xyz_m[index]
    face = centre + TAG_HALF_THICKNESS_M * np.array([*tags.normal_xy[index], 0.0])
    y_robot = face[1] - condition.distance_m - LEFT_MOUNT_Y_M
    model = build_model(layout, scenario.robot, (centre[0] + OFFSETS_M[0], y_robot, 0.0))
    data = mujoco.MjData(model)
    camera = Camera(
        scenario.sensors.camera, model, data, layout, scenario.realism.active("camera"), seed
    )
    detector = AprilTagDetector(tags.size_m)
    rng = np.random.default_rng(seed)
    context = SensorContext(model, data, 0.002)
    errors_mm: list[float] = []
    nees: list[float] = []
    try:
        mujoco.mj_forward(model, data)
        for _ in range(WARM_UP_FRAMES):  # auto exposure settles, as on a camera already running
            context.reset(0.0)
            camera.measure(context, rng)
        for offset in OFFSETS_M:
            data.qpos[0] = centre[0] + offset
            mujoco.mj_forward(model, data)
            context.reset(0.0)
            frame = camera.measure(context, rng)
            if frame is None:
                continue
            found = [d for d in detector.detect(frame) if d.tag_id == int(tags.tag_id[index])]
            if not found:
                continue
            rotation = data.cam_xmat[camera.camera_id].reshape(3, 3) @ MUJOCO_TO_OPTICAL
            truth = rotation.T @ (face - data.cam_xpos[camera.camera_id])
            error_m = found[0].position_m - truth
            errors_mm.append(1000.0 * float(np.linalg.norm(error_m)))
            if found[0].covariance is not None:
                covariance = np.asarray(found[0].covariance)[3:, 3:]
                nees.append(float(error_m @ np.linalg.solve(covariance, error_m)))
    finally:
        camera.close()
    errors = np.array(errors_mm)
    return {
        "factor": condition.factor,
        "value": condition.value,
        "seed": seed,
        "frames": len(OFFSETS_M),
        "detected": len(errors),
        "detection_rate": len(errors) / len(OFFSETS_M),
        "position_error_mean_mm": float(errors.mean()) if len(errors) else float("nan"),
        "position_error_max_mm": float(errors.max()) if len(errors) else float("nan"),
        "position_nees_mean": float(np.mean(nees)) if nees else float("nan"),
    }


def run(seeds: int) -> list[dict[str, Any]]:
    """Every condition over seeds ``0 .. seeds - 1``."""
    return [measure(c, seed) for c in conditions() for seed in range(seeds)]


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    """The rows as CSV, written atomically."""
    with atomic_file(path) as tmp, tmp.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: f"{v:.6g}" if isinstance(v, float) else v for k, v in row.items()})


def main(argv: list[str]) -> int:
    """Command line (module docstring); exit 2 with one line on bad arguments."""
    args = list(argv)
    seeds = 5
    if "--seeds" in args:
        at = args.index("--seeds")
        try:
            seeds = int(args[at + 1])
        except (IndexError, ValueError):
            print("tag_stability: error: --seeds takes a positive integer", file=sys.stderr)
            return 2
        del args[at : at + 2]
    if len(args) != 1 or seeds < 1:
        print(
            "usage: python -m orchard_sim.harness.tag_stability OUT.csv [--seeds N]",
            file=sys.stderr,
        )
        return 2
    out = Path(args[0])
    if not out.parent.is_dir():
        print(f"tag_stability: error: {out.parent}: no such folder", file=sys.stderr)
        return 2
    write_csv(run(seeds), out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
