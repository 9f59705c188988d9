"""Finds no line anywhere: NaN in every column (valid output)."""

import numpy as np


def extract(image):
    return np.full(image.shape[1], np.nan)
