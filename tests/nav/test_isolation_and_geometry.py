"""The nav stack stands alone, and its rotation helpers agree with SciPy."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nav_stack.geometry import (
    quat_from_euler,
    quat_from_rotvec,
    quat_multiply,
    quat_to_matrix,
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
    from nav_stack.localization.ndt_localizer import matrix_to_quat

    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q = q / np.linalg.norm(q) * np.sign(q[0])
    np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-12)
