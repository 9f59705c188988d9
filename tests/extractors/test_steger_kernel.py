"""The compiled estimate of ``steger`` against its numpy form: same columns, rows within 1e-9 px."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model import line_frames
from extractors import kernels, registry

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")


def assert_same(image, monkeypatch, **params):
    fast = registry.load("steger").extract(image, **params)
    with monkeypatch.context() as m:
        m.setattr(kernels, "HAVE_NUMBA", False)
        slow = registry.load("steger").extract(image, **params)
    np.testing.assert_array_equal(np.isnan(fast.rows), np.isnan(slow.rows))
    np.testing.assert_allclose(fast.rows, slow.rows, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.width, slow.width, rtol=1e-9, atol=1e-9)
    return fast


def test_random_lines_and_parameters(monkeypatch):
    rng = np.random.default_rng(11)
    found = 0
    for t in range(40):
        h, w = int(rng.integers(8, 80)), int(rng.integers(2, 60))
        centre = rng.uniform(-2, h + 2) + np.cumsum(rng.normal(0, 0.7, w))
        img = line_frames.gaussian_line(
            centre,
            rng.uniform(0.4, 5),
            height=h,
            amplitude=rng.uniform(5, 300),
            background=rng.uniform(0, 40),
        )
        img = img + rng.normal(0, rng.uniform(0, 4), img.shape)
        if t % 2:
            img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        params = dict(sigma=float(rng.choice([0.3, 0.8, 1.5, 3.0])), hessian_check=bool(t % 3))
        res = assert_same(img, monkeypatch, **params)
        found += int(np.isfinite(res.rows).sum())
    assert found > 0  # the comparison covered line points, not only rejected columns


def test_speed_frames(monkeypatch):
    frame = line_frames.speed_frame()
    assert np.isfinite(assert_same(frame, monkeypatch).rows).sum() > 600
    assert_same(frame.astype(np.uint16) * 16, monkeypatch, saturation_level=4095)
