"""Clipped (saturated) lines: a symmetric line clipped at any level stays symmetric, but its top
samples carry no position; the clip-aware estimators use only the flanks."""

from __future__ import annotations

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line, phases
from extractors import registry

SAT = 255.0


def clipped(sigma: float, amplitude: float, integrated: bool = True) -> tuple[np.ndarray, np.ndarray]:
    centre = phases(41, 50.0)
    image = gaussian_line(
        centre, sigma, height=100, amplitude=amplitude, background=20.0, pixel_integrated=integrated
    )
    return np.minimum(image, SAT), centre


def window(sigma: float, amplitude: float) -> int:
    # Fit window must reach past the plateau (half-width sigma sqrt(2 ln(A / clip))) into the flanks.
    return int(np.ceil(4 * sigma + sigma * np.sqrt(2 * np.log(amplitude / (SAT - 20.0))))) + 1


@pytest.mark.parametrize("name", ["gaussian", "plateau_center"])
@pytest.mark.parametrize("sigma", [1.0, 2.0, 4.0])
@pytest.mark.parametrize("amplitude", [400.0, 1000.0, 3000.0])
def test_clip_aware_recovers_centre(name, sigma, amplitude):
    image, centre = clipped(sigma, amplitude)
    res = registry.load(name).extract(image, saturation_level=SAT, half_width=window(sigma, amplitude))
    assert res.saturated.all()
    # Measured worst case: gaussian 4e-4 px, plateau_center 1.2e-3 px; brief target 0.05 px.
    assert np.abs(res.rows - centre).max() < 0.01


def test_gaussian_recovers_unclipped_peak():
    image, _ = clipped(2.0, 1000.0, integrated=False)
    res = registry.load("gaussian").extract(image, saturation_level=SAT, half_width=window(2.0, 1000.0))
    np.testing.assert_allclose(res.peak, 1020.0, rtol=1e-6)
    np.testing.assert_allclose(res.width, 2.0, rtol=1e-6)


def test_clipping_biases_the_naive_estimators():
    """COG, Steger and parabola see a flat top whose sampled extent is asymmetric about the centre."""
    image, centre = clipped(1.0, 3000.0)
    errors = {}
    for name in ("cog", "steger", "parabola", "gaussian"):
        res = registry.load(name).extract(image, saturation_level=SAT, half_width=window(1.0, 3000.0))
        errors[name] = np.nanmax(np.abs(res.rows - centre))
    assert errors["cog"] > 0.05  # measured ~0.11 px
    assert errors["steger"] > 0.05
    assert errors["parabola"] > 0.2  # plateau midpoint only: half-pixel steps
    assert errors["gaussian"] < 0.01


def test_saturation_level_default_is_dtype_max():
    centre = phases(11, 50.0)
    image = np.minimum(gaussian_line(centre, 2.0, height=100, amplitude=600.0), 255).astype(np.uint8)
    res = registry.load("cog").extract(image)
    assert res.saturated.all()
    # Float images have no implicit saturation level.
    res = registry.load("cog").extract(image.astype(np.float64))
    assert not res.saturated.any()
    # An explicit level wins.
    assert registry.load("cog").extract(image.astype(np.float64), saturation_level=255).saturated.all()


def test_unsaturated_line_not_flagged():
    centre = phases(11, 50.0)
    image = np.rint(gaussian_line(centre, 2.0, height=100, amplitude=200.0)).astype(np.uint8)
    for name in registry.builtin_names():
        assert not registry.load(name).extract(image).saturated.any(), name
