"""Plugins of the fault campaign: they flood their output, fork, return rows outside the image or
try to write into the frame they were handed."""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from tests.hostile_plugins.good import centroid_rows

#: Bytes ``flood`` prints per call (the runner keeps a 20,000-character tail).
FLOOD_BYTES = 30_000_000


def flood(image):
    sys.stdout.write("x" * (FLOOD_BYTES - 4) + "END\n")
    sys.stdout.flush()
    return centroid_rows(image)


def forky(image):
    """Forks a child that sleeps 60 s; its pid goes to $LASERBENCH_TEST_MARK."""
    pid = os.fork()
    if pid == 0:
        time.sleep(60)
        os._exit(0)
    mark = os.environ.get("LASERBENCH_TEST_MARK")
    if mark:
        with open(mark, "a") as fh:
            fh.write(f"{pid}\n")
    return centroid_rows(image)


def huge(image):
    return np.full(image.shape[1], 1e12)


def infs(image):
    return np.full(image.shape[1], np.inf)


def just_above(image):
    return np.full(image.shape[1], -0.6)


def edges(image):
    """Rows exactly on the image's border, -0.5 and H - 0.5, and NaN: all inside the contract."""
    rows = np.full(image.shape[1], image.shape[0] - 0.5)
    rows[0], rows[1] = -0.5, np.nan
    return rows


def scribbler(image):
    """Turns the frame's write flag back on and overwrites it."""
    image.flags.writeable = True
    image[...] = 0
    return centroid_rows(image)
