"""Deskewing a sweep with the IMU, the trellis filter chain, PCD files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nav_stack.geometry import quat_from_euler, quat_to_matrix
from nav_stack.localization.deskew import deskew
from nav_stack.mapping.ndt_mapping import NdtMapper
from nav_stack.mapping.pcd import PcdError, read_pcd, write_pcd
from nav_stack.mapping.trellis import TrellisFilter, ground_height, row_band, trellis_map
from nav_stack.messages import Extrinsics, ImuSample, LidarScan, NavContext

MOUNT = Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
CONTEXT = NavContext((34.3, 108.07, 450.0), np.array([3e-5, 0.0, -4e-5]), MOUNT, MOUNT)


def test_deskew_undoes_a_turn_during_the_sweep() -> None:
    # A wall 5 m ahead (x = 5), scanned over 0.1 s while the robot turns at 1 rad/s and
    # drives at 1 m/s: each column is taken in the sensor frame of its own firing time.
    rate, speed, sweep = 1.0, 1.0, 0.1
    offsets = np.linspace(0.0, sweep, 200)
    y_wall = np.linspace(-2.0, 2.0, 200)
    pts = []
    for dt, y in zip(offsets, y_wall, strict=True):
        back = dt - sweep  # time relative to the end
        yaw, x0 = rate * back, speed * back  # body pose at firing, in the end frame
        c, s = np.cos(yaw), np.sin(yaw)
        rel = np.array([5.0 - x0, y])
        pts.append([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], 0.0])
    scan = LidarScan(
        0.0,
        sweep,
        np.array(pts),
        np.linalg.norm(pts, axis=1),
        np.zeros(200, dtype=int),
        np.zeros(200),
        offsets,
        Extrinsics(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])),
    )
    imu = [
        ImuSample(t, np.array([0, 0, 9.81]), np.array([0, 0, rate]), np.zeros(3))
        for t in offsets[::20]
    ]
    raw_spread = np.ptp(scan.points_m[:, 0])
    fixed = deskew(scan, imu, speed)
    assert raw_spread > 0.25  # the distortion is real: 10 cm of travel and 5.7° of turn
    np.testing.assert_allclose(fixed[:, 0], 5.0, atol=2e-3)
    np.testing.assert_allclose(fixed[:, 1], y_wall, atol=2e-3)


def _deskew_in_numpy(scan: LidarScan, rate: np.ndarray, speed_mps: float) -> np.ndarray:
    """The NumPy deskew the compiled one replaced (the reference, over (3, N) arrays)."""
    from nav_stack.geometry import skew
    from nav_stack.localization.deskew import scan_in_body

    points = scan_in_body(scan)
    dt = scan.time_offset_s - scan.sweep_duration_s
    turn = float(np.linalg.norm(rate))
    axis = rate / turn
    angle = turn * dt
    cos, sin = np.cos(angle), np.sin(angle)
    p = points.T
    rotated = (p * cos + (skew(axis) @ p) * sin + np.outer(axis, axis @ p) * (1.0 - cos)).T.copy()
    rotated[:, 0] += speed_mps * dt
    return rotated


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_deskew_is_the_numpy_it_replaced(seed: int) -> None:
    """Sweeps of all sizes, mounts and turn rates: the same points to the bit; so are the
    horizontal ranges the scans are cut at."""
    from nav_stack.localization.deskew import horizontal_range_m

    rng = np.random.default_rng(seed)
    for _ in range(10):
        n = int(rng.integers(1, 30_000))
        quat = rng.normal(size=4)
        scan = LidarScan(
            float(rng.uniform(0.0, 100.0)),
            0.1,
            (rng.normal(size=(n, 3)) * rng.uniform(1.0, 30.0)).astype(np.float32),
            np.ones(n, np.float32),
            np.zeros(n, np.uint8),
            np.zeros(n, np.float32),
            np.sort(rng.uniform(0.0, 0.1, n)).astype(np.float32),
            Extrinsics(rng.normal(size=3) * 0.3, quat / np.linalg.norm(quat)),
        )
        rate = rng.normal(size=3) * rng.choice([0.01, 0.5, 2.0])
        speed = float(rng.uniform(-1.5, 1.5))
        imu = [ImuSample(scan.stamp_s + 0.05, np.array([0, 0, 9.81]), rate, np.zeros(3))]
        fixed = deskew(scan, imu, speed)
        np.testing.assert_array_equal(fixed, _deskew_in_numpy(scan, rate, speed))
        np.testing.assert_array_equal(
            horizontal_range_m(fixed), np.linalg.norm(fixed[:, :2], axis=1)
        )


def test_trellis_filter_keeps_the_rows_and_drops_ground_and_alley_clutter() -> None:
    rng = np.random.default_rng(0)
    ground = np.column_stack(
        [rng.uniform(0, 20, 20000), rng.uniform(-3, 9, 20000), rng.normal(0.1, 0.01, 20000)]
    )
    posts = np.vstack(
        [
            np.column_stack([np.full(300, x), np.full(300, y), rng.uniform(0.1, 3.0, 300)])
            + rng.normal(0, 0.02, (300, 3))
            for x in (2.0, 11.0)
            for y in (0.0, 6.0)
        ]
    )
    alley_bush = np.column_stack(
        [rng.normal(10, 0.3, 500), rng.normal(3.0, 0.3, 500), rng.uniform(0.5, 1.5, 500)]
    )
    rows = [np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([[0.0, 6.0], [20.0, 6.0]])]
    kept = trellis_map(np.vstack([ground, posts, alley_bush]), rows, TrellisFilter())
    assert len(kept) > 0.5 * len(voxel_count(posts))
    assert np.all(np.abs(kept[:, 1] - np.round(kept[:, 1] / 6.0) * 6.0) < 0.9)  # no alley
    assert kept[:, 2].min() > 0.1 + 0.3 - 0.05  # no ground
    np.testing.assert_allclose(ground_height(posts, 2.0, ground), 0.1, atol=0.05)
    assert len(row_band(alley_bush, rows, 0.9)) == 0


@pytest.mark.parametrize(("along_deg", "across_deg"), [(0.0, 0.0), (8.0, 4.0), (15.0, -8.0)])
def test_the_trellis_filter_follows_a_sloped_block(along_deg: float, across_deg: float) -> None:
    # A 2 m cell's low percentile alone sits at its downhill edge: at 8 deg and 4 deg it let
    # as many ground points through the 0.3 m height filter as there were post points.
    rng = np.random.default_rng(0)
    grade = np.tan(np.radians([along_deg, across_deg]))

    def ground_z(xy: np.ndarray) -> np.ndarray:
        return 0.1 + xy @ grade

    xy = np.column_stack([rng.uniform(0, 20, 20000), rng.uniform(-3, 9, 20000)])
    ground = np.column_stack([xy, ground_z(xy) + rng.normal(0, 0.01, len(xy))])
    bases = np.array([[x, y] for x in (2.0, 11.0) for y in (0.0, 6.0)])
    posts = np.vstack(
        [
            np.column_stack([np.tile(b, (300, 1)), ground_z(b) + rng.uniform(0.1, 3.0, 300)])
            + rng.normal(0, 0.02, (300, 3))
            for b in bases
        ]
    )
    rows = [np.array([[0.0, 0.0], [20.0, 0.0]]), np.array([[0.0, 6.0], [20.0, 6.0]])]
    kept = trellis_map(np.vstack([ground, posts]), rows, TrellisFilter())
    height = kept[:, 2] - ground_z(kept[:, :2])
    assert np.count_nonzero(height < 0.2) == 0  # no ground let through
    assert len(kept) > 0.5 * len(voxel_count(posts))
    error = ground_height(posts, 2.0, ground) - ground_z(posts[:, :2])
    np.testing.assert_allclose(error, -0.01, atol=0.02)  # 2nd percentile of 1 cm noise


def voxel_count(points: np.ndarray) -> np.ndarray:
    from nav_stack.localization.ndt import voxel_downsample

    return voxel_downsample(points, 0.1)


def test_pcd_round_trip_and_bad_files(tmp_path: Path) -> None:
    pts = np.random.default_rng(0).normal(size=(1000, 3))
    write_pcd(tmp_path / "a.pcd", pts)
    np.testing.assert_allclose(read_pcd(tmp_path / "a.pcd"), pts, atol=1e-6)
    (tmp_path / "b.pcd").write_text(
        "VERSION 0.7\nFIELDS x y z\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n"
    )
    np.testing.assert_allclose(read_pcd(tmp_path / "b.pcd"), [[1, 2, 3], [4, 5, 6]])
    (tmp_path / "c.pcd").write_text("VERSION 0.7\nFIELDS intensity\nPOINTS 1\nDATA ascii\n1\n")
    with pytest.raises(PcdError, match="FIELDS = 'intensity'"):
        read_pcd(tmp_path / "c.pcd")
    with pytest.raises(PcdError, match="cannot read"):
        read_pcd(tmp_path / "missing.pcd")


@pytest.mark.parametrize("slope_deg", [0.0, 4.0])
def test_georeferencing_takes_the_chain_tilt_out(slope_deg: float) -> None:
    """A mapping chain tilted by 0.6 deg about x and 0.4 about y (the filter's attitude at the
    start, an uncalibrated accelerometer's) over a serpentine drive on flat or sloped ground:
    fitted to the RTK positions, the map is level with the ground again."""
    rng = np.random.default_rng(0)
    alleys = [np.column_stack([np.linspace(0, 40, 41), np.full(41, y)]) for y in (3, 9, 15)]
    xy = np.vstack([alleys[0], alleys[1][::-1], alleys[2]])
    z = xy[:, 0] * np.tan(np.radians(slope_deg))  # the block rises along the rows
    truth = np.column_stack([xy, z])
    tilt = quat_to_matrix(quat_from_euler(np.radians(0.6), np.radians(-0.4), np.radians(2.0)))
    chain = (truth - truth[0]) @ tilt.T + [5.0, -3.0, 0.2]
    mapper = NdtMapper(CONTEXT)
    mapper.poses = [(float(k), p, np.array([1.0, 0.0, 0.0, 0.0])) for k, p in enumerate(chain)]
    mapper.rtk_positions = [(k, truth[k] + rng.normal(0.0, 0.01, 3)) for k in range(len(truth))]
    rotation, translation = mapper.georeference()
    residual = np.linalg.norm(chain @ rotation.T + translation - truth, axis=1)
    # The RTK noise (1 cm) over a 40 x 12 m drive leaves a few hundredths of a degree.
    angle = np.degrees(np.arccos(np.clip((np.trace(rotation @ tilt) - 1.0) / 2.0, -1.0, 1.0)))
    assert angle < 0.05
    assert residual.max() < 0.03
