"""Tracing chosen pixels: the laser windows of a scan frame and their render against mi.render."""

from __future__ import annotations

import types

import numpy as np
import pytest

from bench.render import pixel_render, scene
from bench.render import radiance as render


def _table(cols, rows):
    return types.SimpleNamespace(cols=np.asarray(cols), rows=np.asarray(rows, dtype=float))


def test_laser_window_is_every_crossing_dilated_by_the_margin():
    """Brute force: a pixel is in the window when a crossing lies within the margin in rows and
    columns; NaN rows (no target) add nothing; crossings just outside the band still reach in."""
    rng = np.random.default_rng(4)
    band, width, m = (100, 140), 50, 3
    cols = rng.integers(0, width, 30)
    rows = rng.uniform(95, 145, 30)
    rows[:4] = np.nan
    mask = pixel_render.laser_window(_table(cols, rows), band, width, m)
    want = np.zeros_like(mask)
    for c, r in zip(cols, rows, strict=True):
        if np.isnan(r):
            continue
        for rr in range(band[0], band[1]):
            for cc in range(width):
                if abs(rr - round(r)) <= m and abs(cc - c) <= m:
                    want[rr - band[0], cc] = True
    assert mask.shape == (40, width)
    assert np.array_equal(mask, want)
    assert not pixel_render.laser_window(_table([3], [np.nan]), band, width, m).any()


@pytest.fixture(scope="module")
def frame_inputs(variant):
    from bench.render import truth

    loaded = scene.load(scene.resolve("profile_target"), spp=8)
    band = render.laser_band(loaded)
    table = truth.compute_truth(
        loaded.scene, loaded.camera, loaded.lasers[0], row_range=(band[0], band[1] - 1)
    )
    return loaded, band, table


def test_windows_hold_the_laser_light_and_pixels_render_as_mi_render_does(frame_inputs):
    """Against the band render (mi.render over the band, the scene's integrator): the laser light
    outside the windows is negligible, and inside them the pixel render's laser and ambient agree
    with mi.render's in the mean (Monte Carlo tolerance), pixel for pixel to within the noise."""
    import mitsuba as mi

    loaded, band, table = frame_inputs
    row0, row1 = band
    mask = pixel_render.laser_window(table, band, loaded.camera.width, render.LASER_MARGIN_PX)
    assert 0.1 < mask.mean() < 0.7  # the point: far fewer pixels than the band
    rr, cc = np.nonzero(mask)
    integrator = mi.load_dict({"type": "laser_split", "max_depth": 1})
    seeds = range(3)
    band_laser, band_ambient = zip(
        *(render.render_radiance(loaded, seed=s, band=band, background_spp=0)[:2] for s in seeds), strict=True
    )
    band_laser = np.mean(band_laser, axis=0)[row0:row1]
    band_ambient = np.mean(band_ambient, axis=0)[row0:row1]
    ours = [
        pixel_render.render_pixels(loaded, rr + row0, cc, spp=8, seed=100 + s, integrator=integrator)
        for s in seeds
    ]
    laser = np.mean([o[0] for o in ours], axis=0)
    ambient = np.mean([o[1] for o in ours], axis=0)
    total = band_laser.sum()
    assert band_laser[~mask].sum() < 1e-6 * total
    assert laser.sum() == pytest.approx(band_laser[rr, cc].sum(), rel=0.01)
    assert ambient.sum() == pytest.approx(band_ambient[rr, cc].sum(), rel=0.01)
    # Pixel for pixel: the difference of two independent means is noise, not a shifted line.
    lit = band_laser[rr, cc] > 0.05 * band_laser.max()
    centroid = lambda img: np.sum(img * rr[lit]) / np.sum(img)  # noqa: E731
    assert centroid(laser[lit]) == pytest.approx(centroid(band_laser[rr, cc][lit]), abs=0.02)


def test_a_windowed_frame_has_no_laser_light_outside_its_windows(frame_inputs):
    loaded, band, table = frame_inputs
    laser, ambient, seconds = render.render_windowed(loaded, table, band, seed=7)
    mask = pixel_render.laser_window(table, band, loaded.camera.width, render.LASER_MARGIN_PX)
    assert laser.shape == ambient.shape == mask.shape
    assert laser[~mask].max() == 0.0 and laser[mask].max() > 0
    assert (ambient > 0).mean() > 0.9  # the ambient is traced over the whole band
    assert seconds > 0


def test_both_passes_are_the_chosen_integrator_and_the_outer_one_has_no_laser(frame_inputs):
    """A scan whose probe dropped the scene's bounces renders its windows and the rest of the band
    with that shallower integrator, never with the scene's deeper one."""
    import mitsuba as mi

    loaded = frame_inputs[0]
    chosen = mi.load_dict({"type": "laser_split", "max_depth": 1, "visibility_shortcut": False})
    window, outer = render._window_integrators(loaded, chosen)
    assert window.property_values() == chosen.property_values()
    assert outer.property_values() == {**chosen.property_values(), "laser": False}
    assert render._window_integrators(loaded, chosen)[0] is window  # built once
    default = render._window_integrators(loaded)[0]
    assert default.property_values() == loaded.scene.integrator().property_values()
