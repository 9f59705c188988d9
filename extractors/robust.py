"""``robust``: smoothing, peak candidates, segment linking and outlier rejection, then centre of gravity."""

from __future__ import annotations

from typing import Any

import numpy as np

from extractors import kernels, peaks
from extractors.base import ExtractorInputError, Parameter
from extractors.cog import CentreOfGravity
from extractors.columns import COMMON_PARAMETERS, Band


class RobustStripe(CentreOfGravity):
    """Robust stripe extraction in the spirit of Usamentiaga, Molleda and Garcia (2012).

    Steps (the structure follows the paper; the concrete linking rule and parameters are ours):

    1. smooth every column with a Gaussian of std ``sigma`` (px) to suppress speckle and noise;
    2. detect candidate peaks on the smoothed image (local maxima above background + threshold,
       at least ``min_separation`` px apart);
    3. link candidates across columns into segments (row jump <= ``max_jump`` px, up to
       ``max_gap`` skipped columns) and reject segments shorter than ``min_segment`` columns as
       outliers (glints, speckle, reflections);
    4. per column keep the candidate of the longest surviving segment (the ``continuity`` policy);
       ``policy`` other than ``continuity`` picks among the surviving candidates instead;
    5. subpixel centre: background-subtracted centre of gravity of the *raw* samples over
       ``+-half_width``, ``r = p + sum_k k w_k / sum_k w_k`` (see :class:`CentreOfGravity`).

    Parameters
    ----------
    threshold, half_width, policy, min_separation
        See :data:`extractors.columns.COMMON_PARAMETERS` (default policy here: ``continuity``).
    sigma : float
        Smoothing std along the column (px); 0 disables.
    max_jump : int
        Largest row change (px) between linked candidates of neighbouring columns.
    max_gap : int
        Columns a segment may skip.
    min_segment : int
        Shorter segments (columns) are rejected.

    Returns
    -------
    LineResult
        ``rows`` : (W,) float64 px; ``width`` : second-moment sigma (px); NaN where no line or the
        column's only candidates lie on rejected segments.

    References
    ----------
    Usamentiaga, R., Molleda, J. and Garcia, D. F. (2012), "Fast and robust laser stripe extraction
    for 3D reconstruction in industrial environments", Machine Vision and Applications 23(1),
    179-196 -- peak detection on the smoothed profile, segment linking/splitting and removal of
    short segments; the centre-of-gravity equation above is the classical one (Fisher & Naidu 1996).
    """

    name = "robust"
    description = "Usamentiaga et al. 2012: smoothing, peaks, segment linking with outlier rejection, COG"
    reference = "Usamentiaga, Molleda, Garcia 2012, Fast and robust laser stripe extraction, MVA 23"
    parameters = tuple(
        Parameter("policy", "continuity", p.doc) if p.name == "policy" else p for p in COMMON_PARAMETERS
    ) + (
        Parameter("sigma", 1.0, "Gaussian smoothing std along the column (px); 0 disables"),
        Parameter("max_jump", 3, "largest row change between linked candidates of adjacent columns (px)"),
        Parameter("max_gap", 2, "columns a segment may skip"),
        Parameter("min_segment", 10, "segments shorter than this many columns are rejected"),
    )

    def check_params(self, params: dict[str, Any]) -> None:
        super().check_params(params)
        if float(params["sigma"]) < 0:
            raise ExtractorInputError(f"robust: sigma must be >= 0, got {params['sigma']!r}")
        for key in ("max_jump", "max_gap", "min_segment"):
            v = params[key]
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise ExtractorInputError(f"robust: {key} must be an integer >= 0, got {v!r}")

    def peak_source(self, sub: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        # With numba, :meth:`select` smooths only the rows it needs, from the raw frame.
        if kernels.HAVE_NUMBA:
            return sub
        return self.smooth(sub, params)

    @staticmethod
    def smooth(sub: np.ndarray, params: dict[str, Any]) -> np.ndarray:
        """(H, W) float64 column-wise Gaussian smoothing (std ``sigma`` px, edge rows repeated)."""
        from scipy import ndimage  # lazy: ~0.45 s to import, not needed on every path

        sigma = float(params["sigma"])
        if sigma == 0:
            return sub
        return ndimage.gaussian_filter1d(sub.astype(np.float64), sigma, axis=0, mode="nearest")

    def select(
        self, src: np.ndarray, threshold: float, params: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        if kernels.HAVE_NUMBA:  # one compiled pass on the raw frame; same rows as select_numpy (tested)
            from extractors import robust_kernel

            return robust_kernel.robust_select(
                src,
                float(params["sigma"]),
                threshold,
                params["min_separation"] or params["half_width"],
                params["max_jump"],
                params["max_gap"],
                params["min_segment"],
                params["policy"],
            )
        return self.select_numpy(src, threshold, params)

    def select_numpy(
        self, src: np.ndarray, threshold: float, params: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Steps 2-4 with numpy and scipy on the smoothed frame ``src`` (:meth:`smooth`)."""
        sep = params["min_separation"] or params["half_width"]
        cand = peaks.candidate_mask(src, threshold, sep)
        length = peaks.link_segments(cand, params["max_jump"], params["max_gap"])
        cand &= length >= params["min_segment"]
        length = np.where(cand, length, 0)
        policy = params["policy"]
        found = cand.any(axis=0)
        if policy == "continuity":
            rows, found = peaks.choose_by_segment(src, cand, length)
        elif policy == "first":
            rows = cand.argmax(axis=0)
        elif policy == "last":
            rows = src.shape[0] - 1 - cand[::-1].argmax(axis=0)
        else:
            rows = np.where(cand, src, -np.inf).argmax(axis=0)
        return np.where(found, rows, 0).astype(np.intp), found

    def estimate(self, band: Band, params: dict[str, Any]) -> dict[str, np.ndarray]:
        return super().estimate(band, params)
