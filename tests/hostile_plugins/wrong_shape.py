"""Plugins whose output breaks the contract."""

import numpy as np

from extractors.base import Extractor, LineResult


def extract(image):
    return np.zeros(image.shape[1] - 1)


class BadLineResultExtractor(Extractor):
    name = "bad_lineresult"

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        width = image.shape[1]
        return LineResult(
            rows=np.zeros(width), peak=np.zeros(width + 2), width=None, saturated=np.zeros(width, bool)
        )


class NoneExtractor(Extractor):
    name = "returns_none"

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        return None
