"""Behave on the small probe frame, misbehave on real (wide) frames."""

import ctypes

from tests.hostile_plugins import BIG_WIDTH
from tests.hostile_plugins.good import centroid_rows


def crash_on_big(image):
    if image.shape[1] > BIG_WIDTH:
        ctypes.string_at(0)
    return centroid_rows(image)


def spin_on_big(image):
    while image.shape[1] > BIG_WIDTH:
        pass
    return centroid_rows(image)
