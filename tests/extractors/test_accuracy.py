"""Noise-free accuracy on analytic Gaussian lines at subpixel phases, sigma 0.5-6 px.

Images are pixel-integrated (see ``lines.py``): that is what the renderer and a sensor produce, and it
is the harder case for log-parabola estimators (the log of an integrated Gaussian is not exactly
quadratic). Point-sampled images are used where an estimator is exact in that model.

Bounds are the measured worst case over 41 phases, rounded up, per extractor and sigma:

=============  ==========================================================================
extractor      what holds (max |error| px, window half-width >= 4 sigma + 1)
=============  ==========================================================================
cog, robust    <= 0.01 at every sigma (truncation and aliasing < 0.003)
gaussian       <= 0.01 at every sigma; exact (1e-6) point-sampled for sigma >= 0.75
plateau_center <= 0.01 (unclipped: 3-point Gaussian); exact point-sampled
steger         <= 0.01 for sigma >= 0.75; 0.03 at 0.5 (the sampled line is aliased)
fir_peak       <= 0.01 for sigma >= 1.5; 0.015 below (linear zero crossing of a curved derivative)
blais_rioux    <= 0.01 for sigma >= 2; 0.02 below
parabola       biased: 0.15 / 0.08 / 0.05 / 0.025 / 0.015 / 0.01 at sigma 0.5 / 0.75 / 1 / 1.5 / 2 / >=3
max            integer: <= 0.5
=============  ==========================================================================
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line, phases
from extractors import registry

SIGMAS = (0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)


def bound(name: str, sigma: float) -> float:
    if name in ("cog", "robust", "gaussian", "plateau_center"):
        return 0.01
    if name == "steger":
        return 0.01 if sigma >= 0.75 else 0.03
    if name == "fir_peak":
        return 0.01 if sigma >= 1.5 else 0.015
    if name == "blais_rioux":
        return 0.01 if sigma >= 2 else 0.02
    if name == "parabola":
        table = {0.5: 0.15, 0.75: 0.08, 1.0: 0.05, 1.5: 0.025, 2.0: 0.015}
        return table.get(sigma, 0.01)
    if name == "max":
        return 0.5
    raise KeyError(name)


def run(name: str, image: np.ndarray, sigma: float, **kw) -> np.ndarray:
    hw = int(np.ceil(4 * sigma)) + 1
    return registry.load(name).extract(image, half_width=hw, **kw).rows


@pytest.mark.parametrize("sigma", SIGMAS)
@pytest.mark.parametrize(
    "name",
    ["cog", "robust", "gaussian", "plateau_center", "steger", "fir_peak", "blais_rioux", "parabola", "max"],
)
def test_bias_bound_pixel_integrated(name, sigma):
    centre = phases(41, 40.0)
    image = gaussian_line(centre, sigma, height=100, background=25.0)
    rows = run(name, image, sigma)
    assert np.isfinite(rows).all()
    err = np.abs(rows - centre)
    assert err.max() <= bound(name, sigma), f"{name} sigma={sigma}: max error {err.max():.4f}"


def test_parabola_bias_is_real():
    """The looser parabola bound is not slack: its bias at sigma 1 exceeds 0.03 px."""
    centre = phases(41, 40.0)
    rows = run("parabola", gaussian_line(centre, 1.0, height=100), 1.0)
    assert np.abs(rows - centre).max() > 0.03


@pytest.mark.parametrize("name", ["gaussian", "plateau_center"])
@pytest.mark.parametrize("sigma", [0.75, 1.0, 2.0, 6.0])
def test_log_parabola_exact_point_sampled(name, sigma):
    centre = phases(21, 40.0)
    image = gaussian_line(centre, sigma, height=100, pixel_integrated=False)
    rows = run(name, image, sigma)
    np.testing.assert_allclose(rows, centre, atol=1e-6)


def test_gaussian_width_and_peak():
    centre = phases(11, 40.0)
    image = gaussian_line(centre, 2.5, height=100, amplitude=180.0, background=10.0, pixel_integrated=False)
    res = registry.load("gaussian").extract(image, half_width=11)
    np.testing.assert_allclose(res.width, 2.5, atol=1e-4)
    np.testing.assert_allclose(res.peak, 190.0, atol=1e-2)


def test_steger_width_estimate():
    centre = phases(11, 40.0)
    image = gaussian_line(centre, 3.0, height=100, background=20.0, pixel_integrated=False)
    # Background rows must lie beyond the line (half_width ~ 4 sigma) for an unbiased width.
    res = registry.load("steger").extract(image, half_width=13)
    np.testing.assert_allclose(res.width, 3.0, atol=1e-3)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_integer_and_float_inputs_agree(dtype):
    centre = phases(21, 40.0)
    scale = 250.0 if dtype == np.uint8 else 60000.0
    image = gaussian_line(centre, 2.0, height=100, amplitude=scale - 20, background=10.0)
    if np.issubdtype(dtype, np.integer):
        image = np.rint(image)
    image = image.astype(dtype)
    rows = registry.load("gaussian").extract(image, half_width=9).rows
    # uint8 quantisation (0.5 count of ~240) costs a few thousandths of a pixel.
    assert np.abs(rows - centre).max() < (0.02 if dtype == np.uint8 else 0.002)


def test_tilted_line_steger_column_rows():
    """A straight tilted line: the per-column crossing is what Steger returns (Hessian check passes)."""
    w, h = 80, 100
    cols = np.arange(w)
    slope = 0.3
    centre = 30.0 + slope * cols + 0.123
    r = np.arange(h)[:, None]
    # Perpendicular Gaussian of sigma 1.5 px: along the column its sigma is 1.5 / cos(theta).
    dist = (r - centre[None, :]) / np.sqrt(1 + slope**2)
    image = 200.0 * np.exp(-0.5 * (dist / 1.5) ** 2)
    res = registry.load("steger").extract(image)
    inner = slice(5, w - 5)
    np.testing.assert_allclose(res.rows[inner], centre[inner], atol=2e-3)
    np.testing.assert_allclose(res.width[inner], 1.5 * np.sqrt(1 + slope**2), atol=2e-2)
