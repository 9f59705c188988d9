"""Well-behaved plugins: per-column intensity centroid above half the column peak."""

from __future__ import annotations

import numpy as np

from extractors.base import Extractor, LineResult, Parameter


def centroid_rows(image: np.ndarray) -> np.ndarray:
    """Per-column centroid of the samples above half the column maximum; (W,) float64 rows."""
    img = np.asarray(image, dtype=np.float64)
    background = img.min(axis=0)
    signal = img - background
    peak = signal.max(axis=0)
    weights = np.where(signal >= 0.5 * peak, signal, 0.0)
    total = weights.sum(axis=0)
    rows = np.arange(img.shape[0], dtype=np.float64) @ weights
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, rows / total, np.nan)


class CentroidExtractor(Extractor):
    name = "good"
    description = "Half-maximum centroid (test fixture)"
    reference = ""
    parameters = (Parameter("shout", False, "print a line to stdout (tests log capture)"),)

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        params = self.resolve_params(params)
        if params["shout"]:
            print("good plugin says hello")
        return LineResult.from_rows(centroid_rows(image), image)
