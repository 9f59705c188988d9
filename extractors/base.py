"""The extractor contract: what a laser-line extraction plugin receives and returns.

A plugin finds, per image column, the subpixel row of a roughly horizontal laser line.
Row coordinates: pixel centres at integers (row 0 is the centre of the top pixel row).

Two forms are accepted (see ``docs/extractors.md``):

* a plain function ``f(image) -> rows`` with ``rows`` of shape (W,), NaN where no line;
  the registry wraps it in :class:`FunctionExtractor`;
* a subclass of :class:`Extractor` with ``name``, ``description``, ``reference``, documented
  parameters and ``extract(image, *, roi=None, saturation_level=None, **params) -> LineResult``.

This module never imports Mitsuba: extraction runs on plain numpy arrays.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from bench.errors import UserInputError


class ExtractorInputError(UserInputError):
    """Bad input to an extractor (wrong rank/dtype, NaN pixels, empty ROI, bad parameter)."""


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One documented tunable of an extractor.

    Attributes
    ----------
    name : str
        Keyword accepted by ``extract``.
    default : Any
        Value used when the caller does not pass one.
    doc : str
        One line: meaning and unit (px, counts).
    """

    name: str
    default: Any
    doc: str


@dataclasses.dataclass
class LineResult:
    """Per-column output of an extractor.

    Attributes
    ----------
    rows : (W,) float64
        Subpixel row of the line centre (pixel centres at integers); NaN where no line.
    peak : (W,) float64
        Peak value of the line in image units (counts); NaN where no line.
    width : (W,) float64 or None
        Line width estimate in px (e.g. Gaussian sigma), NaN where unknown; None if not estimated.
    saturated : (W,) bool
        True where the extractor saw clipped samples at the line.
    """

    rows: np.ndarray
    peak: np.ndarray
    width: np.ndarray | None
    saturated: np.ndarray

    @classmethod
    def from_rows(cls, rows: np.ndarray, image: np.ndarray | None = None) -> LineResult:
        """Wrap bare rows; peak is sampled from ``image`` at the nearest row when given."""
        rows = np.asarray(rows, dtype=np.float64)
        peak = np.full(rows.shape, np.nan)
        if image is not None and image.ndim == 2 and rows.shape == (image.shape[1],):
            ok = np.isfinite(rows) & (rows > -0.5) & (rows < image.shape[0] - 0.5)
            cols = np.nonzero(ok)[0]
            peak[cols] = image[np.rint(rows[cols]).astype(np.intp), cols]
        return cls(rows=rows, peak=peak, width=None, saturated=np.zeros(rows.shape, dtype=bool))

    def validate(self, width: int) -> None:
        """Raise ``ExtractorInputError`` unless every field has shape (width,)."""
        for field in ("rows", "peak", "saturated"):
            value = np.asarray(getattr(self, field))
            if value.shape != (width,):
                raise ExtractorInputError(f"LineResult.{field} has shape {value.shape}, expected ({width},)")
        if self.width is not None and np.asarray(self.width).shape != (width,):
            raise ExtractorInputError(
                f"LineResult.width has shape {np.shape(self.width)}, expected ({width},)"
            )
        if not np.issubdtype(np.asarray(self.rows).dtype, np.floating):
            raise ExtractorInputError(
                f"LineResult.rows has dtype {np.asarray(self.rows).dtype}, expected float"
            )


def check_image(image: Any) -> np.ndarray:
    """Validate an input frame: (H, W) uint8, uint16, float32 or float64, no NaN; returns it as an
    ndarray. float16 is refused here (numpy and scipy filters do not implement it: it would fail
    deep inside an extractor with NotImplementedError instead of this one-line input error)."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ExtractorInputError(f"image must be 2-D (H, W), got shape {arr.shape}")
    if arr.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise ExtractorInputError(f"image dtype must be uint8, uint16, float32 or float64, got {arr.dtype}")
    if arr.size == 0:
        raise ExtractorInputError(f"image is empty (shape {arr.shape})")
    if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
        raise ExtractorInputError("image has NaN or inf pixels")
    return arr


def check_roi(roi: tuple[int, int] | None, height: int) -> tuple[int, int]:
    """Resolve a search ROI ``(row_min, row_max)`` (half-open, image rows) against the height."""
    if roi is None:
        return 0, height
    lo, hi = (int(v) for v in roi)
    lo, hi = max(lo, 0), min(hi, height)
    if hi <= lo:
        raise ExtractorInputError(f"roi {tuple(roi)} is empty for an image of height {height}")
    return lo, hi


class Extractor:
    """Base class of the full plugin contract.

    Subclasses set the class attributes and implement :meth:`extract`. Keyword parameters of
    ``extract`` beyond ``roi`` and ``saturation_level`` must be listed in ``parameters``.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    reference: ClassVar[str] = ""
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    #: Built-ins may run in-process; anything else runs isolated in a child process.
    trusted: ClassVar[bool] = False

    def extract(
        self,
        image: np.ndarray,
        *,
        roi: tuple[int, int] | None = None,
        saturation_level: float | None = None,
        **params: Any,
    ) -> LineResult:
        raise NotImplementedError

    def resolve_params(self, params: dict[str, Any]) -> dict[str, Any]:
        """Defaults overlaid with ``params``; unknown names raise ``ExtractorInputError``."""
        known = {p.name: p.default for p in self.parameters}
        unknown = set(params) - set(known)
        if unknown:
            raise ExtractorInputError(
                f"{self.name}: unknown parameter(s) {sorted(unknown)}; known: {sorted(known)}"
            )
        known.update(params)
        return known


class FunctionExtractor(Extractor):
    """Adapter that turns a plain ``f(image) -> rows`` function into an :class:`Extractor`."""

    def __init__(self, func, name: str):
        self.func = func
        self.name = name
        doc = (func.__doc__ or "").strip()
        self.description = doc.splitlines()[0] if doc else f"plain function {func.__module__}.{func.__name__}"
        self.reference = ""

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        self.resolve_params(params)
        rows = np.asarray(self.func(image))
        if rows.shape != (np.asarray(image).shape[1],):
            raise ExtractorInputError(
                f"{self.name} returned shape {rows.shape}, expected ({image.shape[1]},)"
            )
        return LineResult.from_rows(rows.astype(np.float64, copy=False), np.asarray(image))
