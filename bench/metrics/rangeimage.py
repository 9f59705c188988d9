"""Range images: one extracted height profile per frame, stacked along the scan direction.

A scan renders F frames while the belt carries the target along y; each frame yields one profile
of W heights (one per image column). Stacking gives an (F, W) range image: row ``r`` is frame ``r``
(scan direction y), column ``c`` is image column ``c`` (laser-line direction x).

Storage follows the usual industrial convention: unsigned 16-bit raw counts with a per-axis
resolution (mm per count) and offset (mm)::

    height_mm = raw * resolution_z + offset_z        (raw != 0)
    x_mm      = col * resolution_x + offset_x
    y_mm      = row * resolution_y + offset_y

**Raw 0 means invalid** (no measurement): its height is NaN, never ``offset_z``. Nothing here
interpolates; an invalid pixel stays invalid through every conversion and file format.

Files
-----
``range.png`` + ``range.json``
    Raw counts as a 16-bit grayscale PNG; the sidecar JSON holds ``resolution_x``,
    ``resolution_y``, ``resolution_z``, ``offset_x``, ``offset_y``, ``offset_z`` at top level plus
    any extra metadata (frames, step, extractor, scene hash, ...). Exact round trip.
``*.exr``
    float32 heights in one channel ``height``, NaN where invalid. Bit-exact round trip.
``*.ply``
    The point cloud (x, y, z) in mm, float32, row-major (frame, column) order.

A scan's profiles become one through :func:`scan_range_image` (``laserbench scan`` and
``laserbench extract`` both); scores against the truth are :mod:`bench.metrics.range_scores`.
This module never imports Mitsuba.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio

__all__ = [
    "GEOMETRY_KEYS",
    "RAW_INVALID",
    "RAW_MAX",
    "SCAN_OFFSET_Z_MM",
    "SCAN_RESOLUTION_Z_MM",
    "RangeImage",
    "check_heights",
    "read_heights_exr",
    "representable",
    "scan_range_image",
]

RAW_INVALID = 0
RAW_MAX = 65535
#: The six keys of ``range.json`` that define the raw -> mm mapping.
GEOMETRY_KEYS = ("resolution_x", "resolution_y", "resolution_z", "offset_x", "offset_y", "offset_z")
EXR_CHANNEL = "height"


def _finite_number(value: Any) -> bool:
    return (
        isinstance(value, int | float | np.integer | np.floating)
        and not isinstance(value, bool | np.bool_)
        and math.isfinite(float(value))
    )


def check_heights(heights: Any, what: str, name: str = "heights_mm") -> np.ndarray:
    """(F, W) float64 heights; NaN allowed (invalid), inf and non-float input rejected."""
    arr = np.asarray(heights)
    if arr.ndim != 2 or arr.size == 0:
        raise ValueError(
            f"{what}: {name} must be a non-empty 2-D (frames, cols) array, got shape {arr.shape}"
        )
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{what}: {name} must hold numbers (mm), got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if np.isinf(arr).any():
        raise ValueError(f"{what}: {name} has infinite values; mark invalid pixels with NaN")
    return arr


class RangeImage:
    """Quantised range image: uint16 raw counts plus per-axis resolution and offset.

    Parameters
    ----------
    raw : (F, W) uint16 counts
        One row per frame (scan direction y), one column per image column (x). 0 = invalid.
        Any integer array with values in 0..65535 is accepted and converted.
    resolution_x, resolution_y : float
        mm per column / per frame (finite, non-zero; negative when the axis runs backwards).
    resolution_z : float
        mm per raw count (finite, > 0).
    offset_x, offset_y, offset_z : float
        mm at column 0 / frame 0 / raw 0 (finite).
    meta : dict, optional
        Extra metadata carried into ``range.json`` (keys other than :data:`GEOMETRY_KEYS`).
    """

    def __init__(
        self,
        raw: np.ndarray,
        *,
        resolution_x: float,
        resolution_y: float,
        resolution_z: float,
        offset_x: float = 0.0,
        offset_y: float = 0.0,
        offset_z: float = 0.0,
        meta: dict | None = None,
    ):
        arr = np.asarray(raw)
        if arr.ndim != 2 or arr.size == 0:
            raise ValueError(f"RangeImage: raw must be a non-empty 2-D (frames, cols) array, got {arr.shape}")
        if arr.dtype != np.uint16:
            if not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"RangeImage: raw must be uint16 counts, got dtype {arr.dtype}")
            if arr.min() < 0 or arr.max() > RAW_MAX:
                raise ValueError(f"RangeImage: raw values must lie in 0..{RAW_MAX}")
        self._raw = arr.astype(np.uint16, copy=True)
        self._raw.flags.writeable = False  # the geometry below is only valid for these counts
        geometry = {
            "resolution_x": resolution_x,
            "resolution_y": resolution_y,
            "resolution_z": resolution_z,
            "offset_x": offset_x,
            "offset_y": offset_y,
            "offset_z": offset_z,
        }
        for name, value in geometry.items():
            if not _finite_number(value):
                raise ValueError(f"RangeImage: {name} must be a finite number, got {value!r}")
        for name in ("resolution_x", "resolution_y"):
            if geometry[name] == 0:
                raise ValueError(f"RangeImage: {name} must be non-zero, got {geometry[name]!r}")
        if geometry["resolution_z"] <= 0:
            raise ValueError(f"RangeImage: resolution_z must be > 0, got {resolution_z!r}")
        self.resolution_x = float(resolution_x)
        self.resolution_y = float(resolution_y)
        self.resolution_z = float(resolution_z)
        self.offset_x = float(offset_x)
        self.offset_y = float(offset_y)
        self.offset_z = float(offset_z)
        meta = dict(meta or {})
        clash = sorted(set(meta) & set(GEOMETRY_KEYS))
        if clash:
            raise ValueError(f"RangeImage: meta must not redefine {clash}; pass them as arguments")
        self.meta = meta

    # ------------------------------------------------------------------------------------ build

    @classmethod
    def from_heights(
        cls,
        heights_mm: np.ndarray,
        *,
        resolution_z: float,
        offset_z: float | None = None,
        resolution_x: float,
        offset_x: float,
        resolution_y: float,
        offset_y: float,
        meta: dict | None = None,
    ) -> RangeImage:
        """Quantise float heights into raw counts (round to nearest, ties to even).

        Parameters
        ----------
        heights_mm : (F, W) float, mm
            NaN where invalid (becomes raw 0). Infinite values are rejected.
        resolution_z : float
            mm per count (> 0).
        offset_z : float or None
            mm at raw 0. None: ``min(valid heights) - resolution_z``, so the lowest valid height
            is raw 1 exactly and the grid is anchored there (0.0 when nothing is valid).
        resolution_x, offset_x, resolution_y, offset_y : float
            Column / frame geometry, see the class docstring.
        meta : dict, optional
            Extra metadata.

        Raises
        ------
        ValueError
            When a valid height falls outside raw 1..65535 for the given ``resolution_z`` and
            ``offset_z`` (no silent clipping: a clipped height would be a wrong measurement).
        """
        what = "RangeImage.from_heights"
        heights = check_heights(heights_mm, what)
        if not _finite_number(resolution_z) or resolution_z <= 0:
            raise ValueError(f"{what}: resolution_z must be a finite number > 0, got {resolution_z!r}")
        valid = ~np.isnan(heights)
        if offset_z is None:
            offset_z = float(heights[valid].min()) - float(resolution_z) if valid.any() else 0.0
        elif not _finite_number(offset_z):
            raise ValueError(f"{what}: offset_z must be a finite number or None, got {offset_z!r}")
        scaled = np.rint((heights[valid] - float(offset_z)) / float(resolution_z))
        raw = np.zeros(heights.shape, dtype=np.uint16)
        if scaled.size:
            lo, hi = float(scaled.min()), float(scaled.max())
            if lo < 1 or hi > RAW_MAX:
                span = (float(heights[valid].min()), float(heights[valid].max()))
                raise ValueError(
                    f"{what}: heights_mm span {span[0]:.6g}..{span[1]:.6g} mm needs raw {lo:.0f}..{hi:.0f}, "
                    f"outside 1..{RAW_MAX} for resolution_z={resolution_z!r} offset_z={offset_z!r}"
                )
            raw[valid] = scaled.astype(np.uint16)
        return cls(
            raw,
            resolution_x=resolution_x,
            resolution_y=resolution_y,
            resolution_z=resolution_z,
            offset_x=offset_x,
            offset_y=offset_y,
            offset_z=offset_z,
            meta=meta,
        )

    # ---------------------------------------------------------------------------------- access

    @property
    def raw(self) -> np.ndarray:
        """(F, W) uint16 raw counts, read-only; 0 = invalid."""
        return self._raw

    @property
    def shape(self) -> tuple[int, int]:
        """(frames, cols)."""
        return self._raw.shape

    @property
    def valid(self) -> np.ndarray:
        """(F, W) bool, True where raw != 0."""
        return self._raw != RAW_INVALID

    @property
    def heights_mm(self) -> np.ndarray:
        """(F, W) float64 heights, mm: ``raw * resolution_z + offset_z``; NaN where raw == 0."""
        h = self._raw.astype(np.float64) * self.resolution_z + self.offset_z
        h[~self.valid] = np.nan
        return h

    @property
    def x_mm(self) -> np.ndarray:
        """(W,) float64 x of each column, mm: ``col * resolution_x + offset_x``."""
        return np.arange(self.shape[1], dtype=np.float64) * self.resolution_x + self.offset_x

    @property
    def y_mm(self) -> np.ndarray:
        """(F,) float64 y of each frame, mm: ``row * resolution_y + offset_y``."""
        return np.arange(self.shape[0], dtype=np.float64) * self.resolution_y + self.offset_y

    def geometry(self) -> dict[str, float]:
        """The six :data:`GEOMETRY_KEYS` as floats."""
        return {key: getattr(self, key) for key in GEOMETRY_KEYS}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RangeImage):
            return NotImplemented
        return (
            self.geometry() == other.geometry()
            and self.meta == other.meta
            and np.array_equal(self._raw, other._raw)
        )

    __hash__ = None  # mutable meta

    def __repr__(self) -> str:
        f, w = self.shape
        return (
            f"RangeImage({f}x{w}, valid {int(self.valid.sum())}, "
            f"res_z {self.resolution_z:g} mm, offset_z {self.offset_z:g} mm)"
        )

    # -------------------------------------------------------------------------------------- PNG

    @staticmethod
    def _sidecar(path_png: str | os.PathLike, path_json: str | os.PathLike | None) -> Path:
        return Path(path_json) if path_json is not None else Path(path_png).with_suffix(".json")

    def write_png(
        self,
        path_png: str | os.PathLike,
        path_json: str | os.PathLike | None = None,
        extra: dict | None = None,
    ) -> tuple[Path, Path]:
        """Write ``range.png`` (16-bit raw counts) and its JSON sidecar.

        Parameters
        ----------
        path_png : str or PathLike
            The PNG; its directory must exist.
        path_json : str or PathLike, optional
            The sidecar; default: ``path_png`` with suffix ``.json``.
        extra : dict, optional
            Metadata merged over :attr:`meta` (JSON-serialisable; must not use a geometry key).

        Returns
        -------
        (Path, Path)
            The PNG and JSON paths.
        """
        extra = dict(extra or {})
        clash = sorted(set(extra) & set(GEOMETRY_KEYS))
        if clash:
            raise ValueError(f"RangeImage.write_png: extra must not redefine {clash}")
        sidecar = self._sidecar(path_png, path_json)
        document = {**self.geometry(), **self.meta, **extra}
        # Sidecar first: a reader that finds the PNG always finds matching geometry.
        fileio.write_json(sidecar, document)
        png = fileio.write_png(path_png, self._raw)
        return png, sidecar

    @classmethod
    def read_png(cls, path_png: str | os.PathLike, path_json: str | os.PathLike | None = None) -> RangeImage:
        """Read a range image written by :meth:`write_png`; non-geometry JSON keys go to ``meta``."""
        sidecar = cls._sidecar(path_png, path_json)
        raw = fileio.read_png(path_png)
        if raw.dtype != np.uint16:
            raise ValueError(f"RangeImage.read_png: {path_png} is not a 16-bit PNG")
        try:
            document = json.loads(Path(sidecar).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileNotFoundError(f"RangeImage.read_png: sidecar {str(sidecar)!r} not found") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"RangeImage.read_png: {sidecar} is not valid JSON ({exc.msg})") from None
        if not isinstance(document, dict):
            raise ValueError(f"RangeImage.read_png: {sidecar} must hold a JSON object")
        missing = [key for key in GEOMETRY_KEYS if key not in document]
        if missing:
            raise ValueError(f"RangeImage.read_png: {sidecar} lacks {missing}")
        geometry = {key: document.pop(key) for key in GEOMETRY_KEYS}
        return cls(raw, **geometry, meta=document)

    # -------------------------------------------------------------------------------------- EXR

    def write_exr(self, path: str | os.PathLike) -> Path:
        """Write the physical heights as float32 channel ``height`` (NaN where invalid)."""
        return fileio.write_exr(path, {EXR_CHANNEL: self.heights_mm.astype(np.float32)})

    @staticmethod
    def heights_to_exr(path: str | os.PathLike, heights: np.ndarray) -> Path:
        """Write float heights that were never quantised (e.g. ``truth_range.exr``).

        Parameters
        ----------
        path : str or PathLike
        heights : (F, W) float32 or float64, mm
            NaN where invalid. float32 is stored bit-exactly; float64 is rounded to float32.
        """
        arr = check_heights(heights, "RangeImage.heights_to_exr", "heights")
        if np.asarray(heights).dtype == np.float32:
            arr = np.asarray(heights)  # keep the caller's exact bits (NaN payloads included)
        return fileio.write_exr(path, {EXR_CHANNEL: arr.astype(np.float32, copy=False)})

    # -------------------------------------------------------------------------------------- PLY

    def points_mm(self, *, invalid: str = "drop") -> np.ndarray:
        """(N, 3) float64 points (x, y, z) in mm, row-major (frame, column) order.

        ``invalid="drop"`` keeps the valid points (N = valid count); ``"nan"`` keeps the whole
        grid (N = F * W, point ``r * W + c`` is pixel (r, c)) with NaN x, y, z where invalid.
        """
        if invalid not in ("drop", "nan"):
            raise ValueError(f"RangeImage: invalid must be 'drop' or 'nan', got {invalid!r}")
        f, w = self.shape
        z = self.heights_mm
        x = np.broadcast_to(self.x_mm[None, :], (f, w))
        y = np.broadcast_to(self.y_mm[:, None], (f, w))
        points = np.stack([x, y, z], axis=-1).reshape(-1, 3)
        keep = self.valid.reshape(-1)
        if invalid == "drop":
            return points[keep]
        points[~keep] = np.nan
        return points

    def write_ply(self, path: str | os.PathLike, *, invalid: str = "drop") -> Path:
        """Write the point cloud as binary PLY (float32 x, y, z in mm) via trimesh.

        Parameters
        ----------
        path : str or PathLike
        invalid : {"drop", "nan"}
            See :meth:`points_mm`; ``"nan"`` gives an organised cloud of F * W vertices.
        """
        import trimesh  # local: trimesh is slow to import and only the PLY path needs it

        points = self.points_mm(invalid=invalid)
        if len(points) == 0:  # trimesh cannot export an empty cloud: the same header, no vertex
            data = _EMPTY_PLY
        else:
            data = trimesh.PointCloud(points).export(file_type="ply")
        return fileio._write_bytes_atomic(path, data)


#: A valid binary PLY with no vertex (x, y, z float32, as trimesh writes them): a scan in which
#: nothing was measured still has a cloud file, an empty one.
_EMPTY_PLY = (
    b"ply\nformat binary_little_endian 1.0\nelement vertex 0\n"
    b"property float x\nproperty float y\nproperty float z\nend_header\n"
)


def read_heights_exr(path: str | os.PathLike) -> np.ndarray:
    """(F, W) float32 heights, mm, NaN where invalid, from a file of :meth:`RangeImage.write_exr`."""
    channels = fileio.read_exr(path)
    if EXR_CHANNEL not in channels:
        raise ValueError(f"read_heights_exr: {path} has no {EXR_CHANNEL!r} channel (has {sorted(channels)})")
    return channels[EXR_CHANNEL]


# ---------------------------------------------------------------------------- a scan's range image

#: The z axis of the bench's scan range images: 1/64 mm per count from -64 mm, so heights from
#: -63.98 to +959.98 mm are stored (``laserbench scan`` and ``laserbench extract`` alike).
SCAN_RESOLUTION_Z_MM = 1.0 / 64.0
SCAN_OFFSET_Z_MM = -64.0


def representable(
    heights_mm: np.ndarray, resolution_z: float = SCAN_RESOLUTION_Z_MM, offset_z: float = SCAN_OFFSET_Z_MM
) -> np.ndarray:
    """Where a height fits the 16-bit z axis: finite and within raw 1..RAW_MAX counts, bool of the
    input's shape. A height outside is out of the measuring range: invalid, as a real sensor
    reports it, never clipped to a fabricated value."""
    h = np.asarray(heights_mm, dtype=np.float64)
    lo, hi = offset_z + resolution_z, offset_z + RAW_MAX * resolution_z
    return np.isfinite(h) & (h >= lo) & (h <= hi)


def scan_range_image(
    heights_mm: np.ndarray,
    calibration,
    *,
    step_mm: float,
    row: float,
    resolution_z: float = SCAN_RESOLUTION_Z_MM,
    offset_z: float = SCAN_OFFSET_Z_MM,
    offset_y: float = 0.0,
) -> tuple[RangeImage, np.ndarray, np.ndarray]:
    """A scan's profiles as a range image on the sensor's column grid.

    Parameters
    ----------
    heights_mm : (F, W) float, mm
        One profile per frame (row), one height per image column; NaN where no line.
    calibration : bench.model.calibration.Calibration
        Its ``to_plane(col, row)`` gives the belt-plane x of a column (mm).
    step_mm : float
        The y resolution, mm per frame (negative when y falls from frame to frame, as the
        world y of a scan's profiles does while the objects move along +y).
    offset_y : float
        y of frame 0, mm.
    row : float
        Image row whose plane x positions define the column grid: column ``c`` sits at
        ``to_plane(c, row).x``, spaced evenly from column 0 to column W - 1 (1 mm for W = 1).
    resolution_z, offset_z : float
        The z axis (default: the bench's scan convention).

    Returns
    -------
    image : RangeImage
    heights : (F, W) float64 mm
        A copy of ``heights_mm`` with the out-of-range heights set to NaN (what ``image`` holds,
        before quantisation).
    out_of_range : (F, W) bool
        Finite heights the z axis cannot hold (:func:`representable`); invalid in ``image``.
    """
    heights = np.array(heights_mm, dtype=np.float64)
    out_of_range = np.isfinite(heights) & ~representable(heights, resolution_z, offset_z)
    heights[out_of_range] = np.nan
    w = heights.shape[1]
    x0, _ = calibration.to_plane(0.0, row)
    x1, _ = calibration.to_plane(w - 1.0, row)
    image = RangeImage.from_heights(
        heights,
        resolution_z=resolution_z,
        offset_z=offset_z,
        resolution_x=float((x1 - x0) / (w - 1)) if w > 1 else 1.0,
        offset_x=float(x0),
        resolution_y=float(step_mm),
        offset_y=float(offset_y),
    )
    return image, heights, out_of_range
