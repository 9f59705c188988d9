"""The compiled peak selection of ``robust`` against its numpy form: the same rows, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model import line_frames
from extractors import kernels, registry
from extractors.columns import resolve_threshold

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")

POLICIES = ("continuity", "first", "last", "brightest")


def both(image, **params):
    """``(compiled, numpy)`` results of robust's select on ``image``, each ``(rows, found)``."""
    ext = registry.load("robust")
    p = ext.resolve_params(params)
    ext.check_params(p)
    threshold = resolve_threshold(image, p["threshold"])
    return ext.select(image, threshold, p), ext.select_numpy(ext.smooth(image, p), threshold, p)


def random_frame(rng, t):
    h, w = int(rng.integers(1, 90)), int(rng.integers(1, 70))
    if t % 3 == 0:
        return rng.integers(0, 255, (h, w)).astype(np.uint8)
    if t % 3 == 1:
        return (rng.random((h, w)) * 100 - 50).astype(np.float32)
    centre = np.full(w, rng.uniform(0, h)) + np.cumsum(rng.normal(0, 0.5, w))
    img = line_frames.gaussian_line(
        centre, rng.uniform(0.3, 5), height=h, amplitude=rng.uniform(5, 300), background=rng.uniform(0, 50)
    )
    img = img + rng.normal(0, rng.uniform(0, 5), img.shape)
    img[rng.integers(0, h, 5), rng.integers(0, w, 5)] = 255.0  # glints
    return np.clip(np.rint(img), 0, 255).astype(np.uint8) if t % 2 else img


def assert_same(fast, slow):
    np.testing.assert_array_equal(fast[0], slow[0])
    np.testing.assert_array_equal(fast[1], slow[1])


def test_random_frames_and_parameters():
    rng = np.random.default_rng(7)
    for t in range(120):
        params = dict(
            sigma=float(rng.choice([0.0, 0.5, 1.0, 2.5, 3.3])),
            max_jump=int(rng.integers(0, 6)),
            max_gap=int(rng.integers(0, 5)),
            min_segment=int(rng.integers(0, 15)),
            policy=POLICIES[t % 4],
            min_separation=[None, 1, 2, 4][t % 4],
            threshold=[None, 0.0, 5.0][t % 3],
        )
        assert_same(*both(random_frame(rng, t), **params))


@pytest.mark.parametrize("policy", POLICIES)
def test_speed_frame(policy):
    frame = line_frames.speed_frame()
    assert_same(*both(frame, policy=policy))
    assert_same(*both(frame.astype(np.uint16) * 16, policy=policy))


def test_score_scale_from_rows_the_search_skips():
    # A flat bright column has no candidate, but the smoothed frame's maximum (the scale of the
    # continuity score) lies there: the kernel must smooth that column in full to find it.
    img = line_frames.gaussian_line(np.full(40, 20.3), 2.0, height=48, amplitude=100.0, background=1.0)
    img[:, 7] = 250.0
    fast, slow = both(img)
    assert_same(fast, slow)
    assert fast[1].sum() == 39


def test_flat_and_tiny_frames():
    for img in (np.full((64, 16), 30, np.uint8), np.zeros((1, 5), np.uint8), np.full((3, 1), 7.0)):
        assert_same(*both(img))
