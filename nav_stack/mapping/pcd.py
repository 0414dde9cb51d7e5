"""Point clouds as PCD files (v0.7, binary float32 x y z), with a JSON metadata file beside."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from nav_stack.atomic_io import atomic_file


class PcdError(ValueError):
    """A PCD file that cannot be read; the message names the file and the field."""


def write_pcd(path: str | Path, points_m: np.ndarray) -> None:
    """Write (N, 3) points as a binary PCD (atomically)."""
    path = Path(path)
    pts = np.ascontiguousarray(np.asarray(points_m, dtype=np.float32).reshape(-1, 3))
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA binary\n"
    )
    with atomic_file(path) as tmp, tmp.open("wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(pts.tobytes())


def read_pcd(path: str | Path) -> np.ndarray:
    """Read x, y, z of a PCD file (ascii or binary, float fields x y z first).

    Raises:
        PcdError: Naming the file and what is wrong.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise PcdError(f"{path}: cannot read: {error.strerror}") from None
    fields: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            raise PcdError(f"{path}: no DATA line in the header")
        line = raw[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        fields[key.upper()] = values
        if key.upper() == "DATA":
            break
    names = fields.get("FIELDS", [])
    if names[:3] != ["x", "y", "z"]:
        raise PcdError(f"{path}: FIELDS = {' '.join(names)!r}: must start with x y z")
    try:
        n = int(fields["POINTS"][0])
    except (KeyError, ValueError, IndexError):
        raise PcdError(f"{path}: POINTS missing or not a number") from None
    if n <= 0:
        raise PcdError(f"{path}: POINTS = {n}: a map needs points")
    data = (fields.get("DATA") or ["?"])[0]
    if data == "ascii":
        try:
            table = np.loadtxt(raw[offset:].decode("ascii").splitlines(), ndmin=2)
        except (UnicodeDecodeError, ValueError) as error:
            reason = " ".join(str(error).split())[:120]
            raise PcdError(f"{path}: the ascii points do not parse: {reason}") from None
        points = table[:n, :3].astype(float)
    elif data == "binary":
        try:
            sizes = [int(s) for s in fields.get("SIZE", [])]
        except ValueError:
            raise PcdError(f"{path}: SIZE = {fields['SIZE']!r}: not numbers") from None
        if any(t != "F" for t in fields.get("TYPE", [])[:3]) or sizes[:3] != [4, 4, 4]:
            raise PcdError(f"{path}: x y z must be float32 (TYPE F, SIZE 4)")
        stride = sum(sizes)
        if len(raw) - offset < n * stride:
            raise PcdError(
                f"{path}: POINTS = {n} needs {n * stride} bytes of data, the file has "
                f"{len(raw) - offset}"
            )
        body = np.frombuffer(raw, dtype=np.uint8, count=n * stride, offset=offset)
        points = body.reshape(n, stride)[:, :12].copy().view(np.float32).astype(float)
    else:
        raise PcdError(f"{path}: DATA = {data!r}: only ascii and binary are read")
    if len(points) < n or points.shape[1] < 3:
        raise PcdError(f"{path}: POINTS = {n} but the data has {len(points)} of x y z")
    # A cloud that is not dense (PCL's is_dense false) marks missing points with NaN: dropped,
    # as pcl::removeNaNFromPointCloud does.
    points = points[np.all(np.isfinite(points), axis=1)]
    if not len(points):
        raise PcdError(f"{path}: no point is finite (all NaN or infinity)")
    return points


def write_metadata(path: str | Path, metadata: dict[str, Any]) -> None:
    """Write a map's metadata as JSON (atomically)."""
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(metadata, indent=2, sort_keys=True) + "\n")
