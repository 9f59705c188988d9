"""Where a scan's measurements lie in millimetres: calibrated points in one world frame.

**The frame.** Every metric output of a scan is in the scene's world frame (x along the laser
line, y the scan direction, z up, belt top z = 0, mm) *with the scan motion undone*: in frame k
the objects are shifted by ``s_k = start + k * step`` mm along +y, so a point measured on the
laser plane at world y is reported at ``y - s_k``. The cloud and the rectified range image then
overlay the scene's meshes where the scene file places them.

**A point.** Column ``c`` and subpixel row ``r`` map through the frame's calibration to
``(x, z)`` on the laser plane; the plane's equation gives its world y. Perspective makes mm per
pixel change with height, so x belongs to the point, never to the column.

numpy only.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bench.metrics.rectify import Grid, finest_spacing, span_grid

#: What the objects do between frames (the scan direction), as recorded in range.json.
DIRECTION = "+y"


@dataclasses.dataclass(frozen=True)
class ScanMotion:
    """The objects' shift along +y: ``start_mm + k * step_mm`` in frame k of ``frames``."""

    start_mm: float
    step_mm: float
    frames: int

    def __post_init__(self):
        for name in ("start_mm", "step_mm"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"ScanMotion: {name} must be finite, got {getattr(self, name)!r}")
        end = self.start_mm + (self.frames - 1) * self.step_mm
        if not math.isfinite(end) or abs(end) > 1e9:
            raise ValueError(
                f"ScanMotion: a travel of {self.frames} frames x {self.step_mm:g} mm from "
                f"{self.start_mm:g} mm is not a scan (ends at {end:g} mm)"
            )

    @property
    def shifts(self) -> np.ndarray:
        """(frames,) float64 shift of each frame, mm."""
        return self.start_mm + self.step_mm * np.arange(self.frames)

    def record(self) -> dict:
        """The motion as written into range.json and scan_scores.json."""
        return {
            "start_mm": self.start_mm,
            "step_mm": self.step_mm,
            "frames": self.frames,
            "direction": DIRECTION,
            "frame": "scene world frame, scan motion undone (y = y_measured - start - k * step)",
        }


@dataclasses.dataclass(frozen=True)
class LaserPlane:
    """The laser plane ``n . p = d`` in world mm (``normal`` need not be unit length)."""

    normal: tuple[float, float, float]
    offset: float

    @classmethod
    def from_pose(cls, to_world: np.ndarray) -> LaserPlane:
        """The plane of a ``laser_sheet`` pose: its local y axis is the sheet's normal."""
        m = np.asarray(to_world, dtype=np.float64)
        n, o = m[:3, 1], m[:3, 3]
        if abs(n[1]) < 1e-9:
            raise ValueError("LaserPlane: a sheet parallel to the scan direction measures no profile")
        return cls(tuple(float(v) for v in n), float(n @ o))

    def y_of(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """World y of plane points at (x, z), mm."""
        nx, ny, nz = self.normal
        return (self.offset - nx * np.asarray(x, float) - nz * np.asarray(z, float)) / ny


def plane_points(calibration, plane: LaserPlane, cols, rows) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World (x, y, z) mm of image points (cols, rows px) on the laser plane; NaN stays NaN."""
    x, z = calibration.to_plane(cols, rows)
    return np.asarray(x, float), plane.y_of(x, z), np.asarray(z, float)


def scan_points(
    calibration, plane: LaserPlane, rows: np.ndarray, motion: ScanMotion, keep: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """A scan's measured points in the world frame, motion undone.

    Parameters
    ----------
    calibration : object with ``to_plane(cols, rows) -> (x_mm, z_mm)``
    plane : LaserPlane
    rows : (F, W) float, subpixel rows (px), NaN where no line
    motion : ScanMotion
    keep : (F, W) bool, optional
        Pixels to report (default: every finite row).

    Returns
    -------
    dict of (N,) arrays in (frame, column) order: ``x_mm``, ``y_mm``, ``z_mm`` (float64), ``frame``,
    ``col`` (int64). Points whose coordinates are not finite are left out.
    """
    rows = np.asarray(rows, dtype=np.float64)
    f, w = rows.shape
    mask = np.isfinite(rows) if keep is None else (np.asarray(keep, bool) & np.isfinite(rows))
    frame, col = np.nonzero(mask)
    x, y, z = plane_points(calibration, plane, col.astype(np.float64), rows[frame, col])
    y = y - motion.shifts[frame]
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    return {"x_mm": x[ok], "y_mm": y[ok], "z_mm": z[ok], "frame": frame[ok], "col": col[ok]}


def measuring_grid(
    calibration,
    plane: LaserPlane,
    *,
    width: int,
    band_rows: tuple[float, float],
    motion: ScanMotion,
    x_spacing_mm: float | None = None,
) -> Grid:
    """The rectified grid of a scan: uniform in x over the field of view, one row per step in y.

    The x span is what the sensor's columns cover between the first and last row of the measuring
    range (``band_rows``, px); the spacing is ``x_spacing_mm`` or, by default, the finest mm per
    pixel over that range (no measured point is lost to a coarser cell). The y span is the plane's
    y over the same image region, minus every frame's shift; rows are ``motion.step_mm`` apart.
    """
    r0, r1 = (float(r) for r in band_rows)
    cols = np.arange(width, dtype=np.float64)
    xs, ys = [], []
    for row in (r0, r1):
        x, y, _ = plane_points(calibration, plane, cols, np.full(width, row))
        xs.append(x)
        ys.append(y)
    xs, ys = np.array(xs), np.array(ys)
    if not (np.isfinite(xs).all() and np.isfinite(ys).all()):
        raise ValueError("measuring_grid: the calibration maps part of the measuring range to no point")
    dx = finest_spacing(xs) if x_spacing_mm is None else float(x_spacing_mm)
    if not (math.isfinite(dx) and dx > 0):
        raise ValueError(
            f"measuring_grid: the x spacing must be a positive number of mm, got {x_spacing_mm!r}"
        )
    shifts = motion.shifts
    y_lo, y_hi = float(ys.min() - shifts.max()), float(ys.max() - shifts.min())
    # A vertical sheet has one y for the whole image: its rows fall exactly on the frames.
    return span_grid((float(xs.min()), float(xs.max())), (y_lo, y_hi), dx, abs(motion.step_mm))
