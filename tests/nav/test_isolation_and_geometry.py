"""The nav stack stands alone, and its rotation helpers agree with SciPy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nav_stack.geometry import (
    enu_to_geodetic,
    geodetic_to_enu,
    matrix_to_quat,
    polyline_arc_length,
    project_on_polyline,
    quat_from_euler,
    quat_from_rotvec,
    quat_multiply,
    quat_to_matrix,
    quat_yaw_rad,
    wrap_angle,
    yaw_of,
)


def test_nav_stack_imports_neither_mujoco_nor_orchard_sim() -> None:
    code = (
        "import pkgutil, importlib, sys, nav_stack\n"
        "for m in pkgutil.walk_packages(nav_stack.__path__, 'nav_stack.'):\n"
        "    importlib.import_module(m.name)\n"
        "bad = sorted(n for n in sys.modules if n.split('.')[0] in ('mujoco', 'orchard_sim'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def _scipy_quat(q_wxyz: np.ndarray) -> Rotation:
    return Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rotation_helpers_match_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-1.2, 1.2, 3)
    q = quat_from_euler(roll, pitch, yaw)
    ref = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    np.testing.assert_allclose(quat_to_matrix(q), ref.as_matrix(), atol=1e-12)
    assert yaw_of(q) == pytest.approx(yaw, abs=1e-12)
    v = rng.normal(size=3)
    np.testing.assert_allclose(
        quat_to_matrix(quat_from_rotvec(v)), Rotation.from_rotvec(v).as_matrix(), atol=1e-12
    )
    p = quat_from_euler(*rng.uniform(-1, 1, 3))
    np.testing.assert_allclose(
        quat_to_matrix(quat_multiply(q, p)),
        (_scipy_quat(q) * _scipy_quat(p)).as_matrix(),
        atol=1e-12,
    )
    assert float(wrap_angle(3 * np.pi)) == pytest.approx(-np.pi)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_matrix_to_quat_inverts_quat_to_matrix(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q) * np.sign(q[0])
    np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rotation_helpers_take_stacks_and_match_one_at_a_time(seed: int) -> None:
    rng = np.random.default_rng(seed)
    quats = rng.normal(size=(5, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    matrices = quat_to_matrix(quats)
    assert matrices.shape == (5, 3, 3)
    for q, m in zip(quats, matrices, strict=True):
        np.testing.assert_array_equal(m, quat_to_matrix(q))
        np.testing.assert_allclose(m, _scipy_quat(q).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(quat_yaw_rad(quats), [yaw_of(q) for q in quats], rtol=0, atol=0)


def test_geodetic_round_trip_to_a_millimetre_over_a_kilometre() -> None:
    origin = (-36.0, 145.0, 100.0)
    enu = np.array([[0.0, 0.0, 0.0], [812.5, -633.25, 12.0], [-5.0, 3.0, -1.0]])
    geodetic = enu_to_geodetic(enu, origin)
    assert geodetic.shape == (3, 3)
    np.testing.assert_allclose(geodetic[0], origin, atol=1e-9)
    back = geodetic_to_enu(geodetic[:, 0], geodetic[:, 1], geodetic[:, 2], origin)
    np.testing.assert_allclose(back, enu, atol=1e-3)
    one = geodetic_to_enu(*geodetic[1], origin)
    assert one.shape == (3,)
    np.testing.assert_allclose(one, enu[1], atol=1e-3)


def _brute_force_projection(points: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, ab = line[:-1], np.diff(line, axis=0)
    t = np.einsum("nsk,sk->ns", points[:, None] - a[None], ab) / np.einsum("sk,sk->s", ab, ab)
    closest = a[None] + np.clip(t, 0, 1)[..., None] * ab[None]
    d = np.linalg.norm(points[:, None] - closest, axis=2)
    best = np.argmin(d, axis=1)
    return closest[np.arange(len(points)), best], d.min(axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_polyline_projection_matches_brute_force_near_a_curving_line(seed: int) -> None:
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(0.0, 40.0, 60))
    line = np.column_stack([s, 3.0 * np.sin(s / 8.0)])  # a curving row, uneven vertices
    points = line[rng.integers(0, 60, 300)] + rng.normal(scale=1.0, size=(300, 2))
    points = np.vstack([points, [[-3.0, 0.5], [45.0, -1.0]]])  # before the start, past the end
    projection = project_on_polyline(points, line)
    closest, distance = _brute_force_projection(points, line)
    np.testing.assert_allclose(projection.closest_xy_m, closest, atol=1e-12)
    np.testing.assert_allclose(projection.distance_m, distance, atol=1e-12)
    # Arc length, lateral offset and tangent are those of the closest point.
    arc = polyline_arc_length(line)
    along = np.interp(projection.arc_length_m, arc, line[:, 0])
    np.testing.assert_allclose(along, closest[:, 0], atol=1e-9)
    offset = points - projection.closest_xy_m
    left = np.column_stack([-projection.tangent[:, 1], projection.tangent[:, 0]])
    inside = (projection.fraction > 0) & (projection.fraction < 1)
    np.testing.assert_allclose(
        np.einsum("nk,nk->n", offset, left)[inside], projection.lateral_m[inside], atol=1e-9
    )
    assert projection.fraction[-2] < 0 and projection.segment[-2] == 0
    assert projection.fraction[-1] > 1 and projection.segment[-1] == len(line) - 2
