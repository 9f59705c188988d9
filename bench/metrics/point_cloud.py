"""A scan's measured points as files other tools read: binary PLY and CSV.

Every point is one measured (frame, column) of a scan, calibrated to (x, y, z) mm in the scene's
world frame with the scan motion undone (``docs/formats.md``). Both files carry the same points
in the same order (frame, then column) with the same per-point properties:

====== ======= =====================================================================
name   type    meaning
====== ======= =====================================================================
x y z  float32 mm, world frame, motion undone
frame  int32   the scan frame the point was measured in (0-based)
col    int32   the image column
peak   float32 the extractor's peak amplitude (counts above background), NaN unknown
...            optional extra float32 columns (e.g. ``sigma_mm``, predicted 1-sigma z)
====== ======= =====================================================================
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from bench import fileio

BASE_FIELDS = ("x_mm", "y_mm", "z_mm", "frame", "col", "peak")


def _columns(points: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    missing = [k for k in BASE_FIELDS if k not in points]
    if missing:
        raise ValueError(f"point cloud: missing fields {missing} (need {list(BASE_FIELDS)})")
    n = len(np.asarray(points["x_mm"]))
    out = {}
    for name, values in points.items():
        arr = np.asarray(values).ravel()
        if arr.shape != (n,):
            raise ValueError(f"point cloud: field {name!r} has {arr.size} values, x_mm has {n}")
        out[name] = arr
    for name in ("x_mm", "y_mm", "z_mm"):
        if not np.all(np.isfinite(out[name].astype(np.float64))):
            raise ValueError(
                f"point cloud: {name} must be finite for every point (drop invalid points first)"
            )
        if np.any(np.abs(out[name].astype(np.float64)) > np.finfo(np.float32).max):
            raise ValueError(f"point cloud: {name} exceeds the float32 range")
    return out


def write_ply(path: str | os.PathLike, points: Mapping[str, np.ndarray]) -> Path:
    """Write the points as binary little-endian PLY (atomically).

    ``points`` maps :data:`BASE_FIELDS` (and any extra float field) to (N,) arrays; x, y, z
    must be finite. Vertex properties: float32 x, y, z, int32 frame and col, float32 peak and
    extras, in that order.
    """
    cols = _columns(points)
    extras = [k for k in cols if k not in BASE_FIELDS]
    spec = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("frame", "<i4"), ("col", "<i4"), ("peak", "<f4")]
    spec += [(name, "<f4") for name in extras]
    data = np.zeros(len(cols["x_mm"]), dtype=spec)
    for (field, _), source in zip(
        spec, ("x_mm", "y_mm", "z_mm", "frame", "col", "peak", *extras), strict=True
    ):
        data[field] = cols[source]
    kinds = {"<f4": "float", "<i4": "int"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(data)}"]
    header += [f"property {kinds[t]} {name}" for name, t in spec]
    header += ["end_header", ""]
    return fileio._write_bytes_atomic(path, "\n".join(header).encode("ascii") + data.tobytes())


def read_ply(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The vertex properties of a file written by :func:`write_ply` ({name: (N,) array})."""
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    lines = raw[:end].decode("ascii").splitlines()
    n = int(next(line for line in lines if line.startswith("element vertex")).split()[-1])
    types = {"float": "<f4", "int": "<i4"}
    spec = [(line.split()[2], types[line.split()[1]]) for line in lines if line.startswith("property")]
    data = np.frombuffer(raw, dtype=spec, count=n, offset=end)
    return {name: data[name].copy() for name, _ in spec}


def _whole(name: str, values: np.ndarray) -> np.ndarray:
    """An integer column as ``int()`` of each value reads it (floats truncate toward zero)."""
    if values.dtype.kind in "iub":
        return values
    v = values.astype(np.float64)
    if not np.all(np.isfinite(v)):
        raise ValueError(f"point cloud: {name} must be a finite whole number for every point")
    return np.trunc(v).astype(np.int64)


def write_csv(path: str | os.PathLike, points: Mapping[str, np.ndarray]) -> Path:
    """Write the points as CSV: ``x_mm,y_mm,z_mm,frame,col,peak`` then any extra fields.

    ``frame`` and ``col`` are written as integers, every other field as a float (the shortest
    repr that reads back exactly; NaN empty), a column at a time (``fileio.write_csv_columns``).
    """
    cols = _columns(points)
    names = list(BASE_FIELDS) + [k for k in cols if k not in BASE_FIELDS]
    ints = {"frame", "col"}
    table = {k: _whole(k, cols[k]) if k in ints else cols[k].astype(np.float64) for k in names}
    return fileio.write_csv_columns(path, table)
