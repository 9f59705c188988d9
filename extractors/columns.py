"""Shared column machinery of the built-in extractors.

Every built-in works the same way per image column:

1. validate the frame, resolve the search ROI and the saturation level;
2. pick the column's integer peak row with a multi-peak policy (:mod:`extractors.peaks`);
3. gather a narrow *band* of rows around that peak (fancy indexing, no full-frame float copy);
4. estimate the local background from the rows just beyond the line half-width and reject
   columns whose peak does not exceed ``background + threshold``;
5. run the extractor's own subpixel estimator on the band (:meth:`ColumnExtractor.estimate`);
6. put the result back in image rows and NaN anything outside [-0.5, H - 0.5].

Only steps 5 differ between extractors, so the hot path stays O(band) instead of O(frame).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from extractors import kernels, peaks
from extractors.base import (
    Extractor,
    ExtractorInputError,
    LineResult,
    Parameter,
    check_image,
    check_roi,
)

#: Rows beyond the line half-width (each side) whose mean is the local background.
BACKGROUND_ROWS = 4
#: Rows sampled to estimate the noise sigma when ``threshold`` is None.
NOISE_SAMPLE_ROWS = 8
#: Auto threshold = this many noise sigmas (pure-noise columns peak at about 3.5 sigma).
NOISE_SIGMAS = 6.0
#: Floor of the auto threshold for integer images (counts): quantisation hides sigma < ~0.5.
INTEGER_MIN_THRESHOLD = 3.0

COMMON_PARAMETERS = (
    Parameter(
        "threshold",
        None,
        "minimum peak height above the local background (counts); columns not exceeding it are NaN; "
        f"None: {NOISE_SIGMAS:g} x noise sigma (from horizontal pixel differences), "
        f"at least {INTEGER_MIN_THRESHOLD:g} counts for integer images",
    ),
    Parameter(
        "half_width",
        6,
        "line half-width (px): estimator window around the integer peak; background rows start beyond it",
    ),
    Parameter("policy", "brightest", f"multi-peak policy, one of {', '.join(peaks.POLICIES)}"),
    Parameter(
        "min_separation",
        None,
        "minimum distance between candidate peaks in a column (px); None: half_width",
    ),
)


def resolve_saturation(dtype: np.dtype, saturation_level: float | None) -> float:
    """Saturation level in counts: explicit value, dtype max for integers, +inf for float."""
    if saturation_level is not None:
        level = float(saturation_level)
        if not np.isfinite(level) and level != np.inf:
            raise ExtractorInputError(f"saturation_level must be a number, got {saturation_level!r}")
        return level
    if np.issubdtype(dtype, np.integer):
        return float(np.iinfo(dtype).max)
    return np.inf


def estimate_noise_sigma(sub: np.ndarray) -> float:
    """Robust noise sigma (counts) from horizontal differences on a few evenly spaced rows.

    Horizontal differences are blind to the line's width (the line is roughly horizontal) and
    the median makes the few columns where the line crosses a sampled row irrelevant.
    """
    h, w = sub.shape
    if w < 2:
        return 0.0
    step = max(h // NOISE_SAMPLE_ROWS, 1)
    median = kernels.diff_median(sub, step, NOISE_SAMPLE_ROWS)  # counting, compiled: same value
    if median is not None:
        return median / (0.6745 * np.sqrt(2.0))
    # int16 holds any uint8 difference exactly and halves the traffic of float64 for uint8 frames.
    work = np.int32 if sub.dtype == np.uint16 else (np.int16 if sub.dtype == np.uint8 else np.float64)
    sample = sub[::step][:NOISE_SAMPLE_ROWS].astype(work)
    diffs = np.abs(sample[:, 1:] - sample[:, :-1]).ravel()
    half = diffs.size // 2
    median = float(np.partition(diffs, half)[half])
    # MAD of a difference of two iid samples: sigma * sqrt(2) * 0.6745.
    return median / (0.6745 * np.sqrt(2.0))


def resolve_threshold(sub: np.ndarray, threshold: float | None) -> float:
    """Peak-strength threshold in counts (see ``COMMON_PARAMETERS``)."""
    if threshold is not None:
        value = float(threshold)
        if not np.isfinite(value) or value < 0:
            raise ExtractorInputError(f"threshold must be a finite number >= 0, got {threshold!r}")
        return value
    auto = NOISE_SIGMAS * estimate_noise_sigma(sub)
    if np.issubdtype(sub.dtype, np.integer):
        auto = max(auto, INTEGER_MIN_THRESHOLD)
    return auto


@dataclasses.dataclass
class Band:
    """Image samples on a band of rows around each column's integer peak.

    Attributes
    ----------
    values : (K, W) float64
        ``values[k, c]`` = pixel at ROI row ``centre[c] + offsets[k]``, column ``c``; 0 where invalid.
    valid : (K, W) bool
        False where the row falls outside the search ROI.
    offsets : (K,) intp
        Row offsets ``-reach .. reach`` (px).
    centre : (W,) intp
        Integer peak row per column, in ROI rows.
    plateau_mid : (W,) float64
        Midpoint of the run of samples equal to the peak value (ROI rows); = centre unless clipped.
    background : (W,) float64
        Local background (counts).
    peak_value : (W,) float64
        Raw sample value at ``centre`` (counts).
    saturation : float
        Saturation level (counts), +inf when none.
    threshold : float
        Peak-strength threshold actually used (counts).
    """

    values: np.ndarray
    valid: np.ndarray
    offsets: np.ndarray
    centre: np.ndarray
    plateau_mid: np.ndarray
    background: np.ndarray
    peak_value: np.ndarray
    saturation: float
    threshold: float

    @property
    def reach(self) -> int:
        return int(self.offsets[-1])

    def window(self, half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(values, valid, offsets)`` restricted to offsets ``-half .. half``."""
        half = min(int(half), self.reach)
        sl = slice(self.reach - half, self.reach + half + 1)
        return self.values[sl], self.valid[sl], self.offsets[sl]


def gather_rows(sub: np.ndarray, centre: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Samples ``sub[centre[c] + offsets[k], c]`` as (K, W) float64 plus the in-ROI mask."""
    h, w = sub.shape
    idx = centre[None, :] + offsets[:, None]
    valid = (idx >= 0) & (idx < h)
    np.clip(idx, 0, h - 1, out=idx)
    if sub.flags.c_contiguous:
        # One flat take beats 2-D advanced indexing by about 2x here.
        flat = idx * w + np.arange(w)[None, :]
        values = sub.reshape(-1).take(flat).astype(np.float64)
    else:
        values = sub[idx, np.arange(w)[None, :]].astype(np.float64)
    values[~valid] = 0.0
    return values, valid


def local_background(
    values: np.ndarray, valid: np.ndarray, reach: int, half_width: int, rows: int = BACKGROUND_ROWS
) -> np.ndarray:
    """Per-column background: the lower of the means of the rows just beyond each side of the line.

    Taking the lower side keeps a neighbouring glint or the far tail of a wide line on one side
    from lifting the estimate; a side without valid rows (ROI edge) is ignored.
    """
    k0 = reach - half_width - rows
    lo_sl = slice(max(k0, 0), max(reach - half_width, 0))
    hi_sl = slice(reach + half_width + 1, reach + half_width + 1 + rows)
    means = []
    for sl in (lo_sl, hi_sl):
        n = valid[sl].sum(axis=0)
        s = values[sl].sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            means.append(np.where(n > 0, s / np.maximum(n, 1), np.inf))
    bg = np.minimum(means[0], means[1])
    # No background row at all (ROI barely wider than the line): fall back to the band minimum.
    missing = ~np.isfinite(bg)
    if missing.any():
        masked = np.where(valid, values, np.inf)
        bg[missing] = masked[:, missing].min(axis=0)
    return bg


#: Rows around the column's raw maximum searched for the line's sub-pixel centre by the
#: zero-crossing and Newton extractors: on a broad, noisy line the brightest sample can sit a few
#: rows off the smoothed profile's peak (sigma 4 px at SNR ~20: 2-3 rows).
PEAK_SEARCH_PX = 3


def peak_search_px(band: Band) -> np.ndarray:
    """(W,) rows the sub-pixel search may move from each column's maximum: ``PEAK_SEARCH_PX``,
    but 1 on a clipped peak (a flat plateau has no derivative to follow: its extent is the
    clip-aware extractors' business, and these keep rejecting it)."""
    return np.where(band.peak_value >= band.saturation, 1.0, float(PEAK_SEARCH_PX))


def drop_incomplete(d: np.ndarray, band: Band, shifts: np.ndarray, half: int) -> np.ndarray:
    """``d`` (S, W) with NaN where the operator of half-width ``half`` (rows), centred at offset
    ``shifts[j]`` from the maximum, would read rows outside the search region."""
    out = np.array(d, dtype=np.float64)
    for j, s in enumerate(shifts):
        rows = slice(band.reach + s - half, band.reach + s + half + 1)
        out[j] = np.where(band.valid[rows].all(axis=0), out[j], np.nan)
    return out


def nearest_falling_crossing(d: np.ndarray, shifts: np.ndarray, search_px) -> np.ndarray:
    """Sub-pixel position of the falling zero crossing nearest the raw maximum.

    Parameters
    ----------
    d : (S, W) float
        A derivative-like operator sampled at row offsets ``shifts`` from each column's maximum;
        NaN where the operator's window leaves the search region.
    shifts : (S,) int
        Consecutive row offsets (px).
    search_px : (W,) or scalar float
        Largest accepted distance from the maximum (px).

    Returns
    -------
    (W,) float64
        Offset (px) of the crossing ``d(s) >= 0 > d(s + 1)`` nearest 0, interpolated linearly
        between the two samples; NaN where none lies within ``search_px``.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        at = np.asarray(shifts, dtype=np.float64)[:-1, None] + d[:-1] / (d[:-1] - d[1:])
    crossing = (d[:-1] >= 0) & (d[1:] < 0) & (np.abs(at) <= search_px)
    distance = np.where(crossing, np.abs(at), np.inf)
    nearest = distance.argmin(axis=0)
    cols = np.arange(d.shape[1])
    return np.where(np.isfinite(distance[nearest, cols]), at[nearest, cols], np.nan)


def plateau_runs(sub: np.ndarray, centre: np.ndarray, peak_value: np.ndarray, max_run: int) -> np.ndarray:
    """Length of the run of samples equal to the peak value starting at ``centre`` (1 if none)."""
    h = sub.shape[0]
    run = np.ones(centre.shape, dtype=np.intp)
    nxt = np.minimum(centre + 1, h - 1)
    cols = np.nonzero((sub[nxt, np.arange(sub.shape[1])] == peak_value) & (nxt > centre))[0]
    if cols.size == 0:
        return run
    offs = np.arange(max_run)
    idx = centre[cols][None, :] + offs[:, None]
    inside = idx < h
    vals = sub[np.minimum(idx, h - 1), cols[None, :]]
    same = (vals == peak_value[cols][None, :]) & inside
    run[cols] = np.cumprod(same, axis=0).sum(axis=0)
    return run


class ColumnExtractor(Extractor):
    """Base of the built-ins: policy peak, band gather, background and threshold, then :meth:`estimate`."""

    trusted = True
    parameters = COMMON_PARAMETERS
    #: Longest clipped plateau (px) the plateau midpoint search follows.
    max_plateau = 64
    #: Move the integer peak of a clipped column to the middle of its run of equal maxima; False
    #: keeps the first maximum (the textbook's window, see :mod:`extractors.cog_window`).
    centre_on_plateau = True

    def reach(self, params: dict[str, Any]) -> int:
        """Rows each side of the integer peak that :meth:`estimate` needs (px)."""
        return int(params["half_width"])

    def peak_source(self, sub: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        """Image in which the integer peak is searched (smoothing extractors override)."""
        return sub

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        """Subpixel estimate on the band.

        Returns
        -------
        dict with ``offset`` : (W,) float64, subpixel row relative to ``band.centre`` (px), NaN
        where the estimator fails; optional ``width`` (px), ``peak`` (counts), ``saturated`` (bool).
        """
        raise NotImplementedError

    def check_params(self, params: dict[str, Any]) -> None:
        """Validate extractor-specific parameters (subclasses extend)."""
        threshold = params["threshold"]
        if threshold is not None and (
            isinstance(threshold, bool)
            or not isinstance(threshold, (int, float, np.integer, np.floating))
            or not np.isfinite(threshold)
            or threshold < 0
        ):
            raise ExtractorInputError(
                f"{self.name}: threshold must be None or a finite number >= 0 (counts), got {threshold!r}"
            )
        hw = params["half_width"]
        if not isinstance(hw, (int, np.integer)) or isinstance(hw, bool) or hw < 1:
            raise ExtractorInputError(f"{self.name}: half_width must be an integer >= 1, got {hw!r}")
        if params["policy"] not in peaks.POLICIES:
            raise ExtractorInputError(
                f"{self.name}: policy must be one of {', '.join(peaks.POLICIES)}, got {params['policy']!r}"
            )
        sep = params["min_separation"]
        if sep is not None and (not isinstance(sep, (int, np.integer)) or sep < 1):
            raise ExtractorInputError(f"{self.name}: min_separation must be an integer >= 1, got {sep!r}")

    def select(
        self, src: np.ndarray, threshold: float, params: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Integer peak rows (ROI rows) and a found mask, per the multi-peak policy."""
        sep = params["min_separation"] or params["half_width"]
        return peaks.select_peaks(src, params["policy"], threshold=threshold, min_separation=sep)

    def extract(
        self,
        image: np.ndarray,
        *,
        roi: tuple[int, int] | None = None,
        saturation_level: float | None = None,
        **params: Any,
    ) -> LineResult:
        img = check_image(image)
        p = self.resolve_params(params)
        self.check_params(p)
        height = img.shape[0]
        lo, hi = check_roi(roi, height)
        sat = resolve_saturation(img.dtype, saturation_level)
        sub = img[lo:hi]
        threshold = resolve_threshold(sub, p["threshold"])

        src = self.peak_source(sub, p)
        centre, found = self.select(src, threshold, p)
        # Clipped plateau: move the integer peak to the middle of the run of equal maxima.
        peak_value, plateau_mid, centre = kernels.peak_plateau(
            sub, centre, self.max_plateau, self.centre_on_plateau
        )

        hw = int(p["half_width"])
        reach = max(self.reach(p), hw + BACKGROUND_ROWS)
        offsets = np.arange(-reach, reach + 1)
        values, valid, background = kernels.gather_band(sub, centre, reach, hw, BACKGROUND_ROWS)
        band = Band(values, valid, offsets, centre, plateau_mid, background, peak_value, sat, threshold)

        out = self.estimate(band, p)
        saturated = out.get("saturated")
        if saturated is None:
            win, win_valid, _ = band.window(hw)
            saturated = ((win >= sat) & win_valid).any(axis=0)
        rows, peak, line_width, saturated = kernels.finish_columns(
            found,
            peak_value,
            background,
            threshold,
            lo,
            centre,
            out["offset"],
            height,
            out.get("peak", peak_value),
            out.get("width"),
            saturated,
        )
        return LineResult(rows=rows, peak=peak, width=line_width, saturated=saturated)
