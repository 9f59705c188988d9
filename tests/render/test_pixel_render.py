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


def test_the_core_holds_the_laser_light_and_a_windowed_frame_is_the_band_render_in_the_mean(frame_inputs):
    """The laser core (traced at the scene's spp) holds all but 1e-4 of the band render's laser
    light; the tiered frame traces laser and ambient over the whole band, and over a few seeds its
    laser and ambient agree with the band render's in total and line position."""
    loaded, band, table = frame_inputs
    row0, row1 = band
    core = pixel_render.laser_window(
        table, band, loaded.camera.width, render.LASER_CORE_ROWS, render.LASER_CORE_COLS
    )
    assert 0.05 < core.mean() < 0.4
    seeds = range(3)
    band_laser, band_ambient = (
        np.mean(images, axis=0)[row0:row1]
        for images in zip(
            *(render.render_radiance(loaded, seed=s, band=band, background_spp=0)[:2] for s in seeds),
            strict=True,
        )
    )
    assert band_laser[~core].sum() < 2e-4 * band_laser.sum()
    frames = [render.render_windowed(loaded, table, band, seed=50 + s) for s in seeds]
    laser = np.mean([f[0] for f in frames], axis=0)
    ambient = np.mean([f[1] for f in frames], axis=0)
    assert laser.shape == ambient.shape == core.shape and frames[0][2] > 0
    assert (laser[~core] > 0).any()  # the tail is traced, not cut
    assert laser.sum() == pytest.approx(band_laser.sum(), rel=0.01)
    assert ambient.sum() == pytest.approx(band_ambient.sum(), rel=0.01)
    rows = np.arange(row0, row1)[:, None]
    lit = band_laser.max(axis=0) > 0.05 * band_laser.max()
    centroid = lambda img: (img * rows).sum(axis=0)[lit] / img.sum(axis=0)[lit]  # noqa: E731
    assert np.median(np.abs(centroid(laser) - centroid(band_laser))) < 0.02


def test_split_pixels_have_the_same_mean_and_less_ambient_noise(frame_inputs):
    """``render_pixels_split`` against ``render_pixels`` on the same pixels: the same expectation
    (laser and ambient sums over seeds), and at 2 camera samples its 8 stratified ambient
    directions per sample leave less ambient error (against a 64-spp reference) than 2 or 8 plain
    samples. A stratified sampler's rounded count (2 x 5 -> 12 for multijitter) keeps the mean."""
    import mitsuba as mi

    loaded, band, table = frame_inputs
    integrator = loaded.scene.integrator()
    rows, cols = np.nonzero(np.ones((band[1] - band[0], 160), dtype=bool))
    rows, cols = rows + band[0], cols + 240
    reference = pixel_render.render_pixels(loaded, rows, cols, spp=64, seed=1, integrator=integrator)

    def error(render_fn):
        runs = [render_fn(seed) for seed in range(10, 13)]
        laser = np.mean([r[0] for r in runs], axis=0)
        ambient = np.mean([r[1] for r in runs], axis=0)
        rms = np.sqrt(np.mean([(r[1] - reference[1]) ** 2 for r in runs]))
        return laser, ambient, rms

    plain2 = error(
        lambda s: pixel_render.render_pixels(loaded, rows, cols, spp=2, seed=s, integrator=integrator)
    )
    plain8 = error(
        lambda s: pixel_render.render_pixels(loaded, rows, cols, spp=8, seed=s, integrator=integrator)
    )
    split = error(
        lambda s: pixel_render.render_pixels_split(
            loaded, rows, cols, spp=2, ambient_per_sample=8, seed=s, integrator=integrator
        )
    )
    rounded = error(
        lambda s: pixel_render.render_pixels_split(
            loaded, rows, cols, spp=2, ambient_per_sample=5, seed=s, integrator=integrator
        )
    )
    for laser, ambient, _ in (split, rounded):
        assert laser.sum() == pytest.approx(reference[0].sum(), rel=0.02)
        assert ambient.sum() == pytest.approx(reference[1].sum(), rel=0.01)
    assert split[2] < 0.8 * plain8[2] < 0.8 * plain2[2]
    deeper = mi.load_dict({"type": "laser_split", "max_depth": 2})
    with pytest.raises(ValueError, match="max_depth 2"):
        pixel_render.render_pixels_split(
            loaded, rows, cols, spp=2, ambient_per_sample=2, seed=0, integrator=deeper
        )


def test_lineless_columns_are_those_without_a_lit_seen_crossing():
    table = types.SimpleNamespace(
        cols=np.array([0, 1, 1, 2, 3, 4]),
        state=np.array(["valid", "laser_shadow", "edge", "camera_occluded", "no_target", "laser_shadow"]),
    )
    assert pixel_render.lineless_columns(table, 6).tolist() == [False, False, True, True, True, True]


def test_every_pass_of_a_windowed_frame_is_the_chosen_integrator(frame_inputs):
    """A scan whose probe dropped the scene's bounces renders the core and the rest of the band
    with that integrator, never with the scene's own: here one without ambient light."""
    import mitsuba as mi

    loaded, band, table = frame_inputs
    chosen = mi.load_dict({"type": "laser_split", "max_depth": 1, "ambient": False})
    assert render.can_render_windowed(loaded, chosen)
    laser, ambient, _ = render.render_windowed(loaded, table, band, seed=3, integrator=chosen)
    assert laser.max() > 0 and not ambient.any()
    assert render.render_signature(16) == "tiered:6x3:1x8:2x8@10:unlit"


def test_a_windowed_frame_says_once_when_its_kernels_are_launched_and_the_far_tier_is_unlit(frame_inputs):
    """``on_launched`` is called once, after every tier is launched (a scan's writer thread starts
    then); the far tier, beyond LASER_MARGIN_PX of every crossing, holds no laser light."""
    loaded, band, table = frame_inputs
    calls = []
    laser, ambient, _ = render.render_windowed(
        loaded, table, band, seed=4, on_launched=lambda: calls.append(len(calls))
    )
    assert calls == [0]
    near = pixel_render.laser_window(table, band, loaded.camera.width, render.LASER_MARGIN_PX)
    far = ~near & ~pixel_render.lineless_columns(table, loaded.camera.width)[None, :]
    assert far.any() and not laser[far].any() and ambient[far].any()


def test_the_laser_core_alone_is_the_windowed_frames_core(frame_inputs):
    """The render-noise estimate traces the core alone: the same light a windowed frame of that
    seed has there, and every pixel over a fifth of the frame's brightest (the pixels
    ``point_sigma.render_noise`` reads) lies in it."""
    loaded, band, table = frame_inputs
    laser, _, _ = render.render_windowed(loaded, table, band, seed=9)
    core = render.render_laser_core(loaded, table, band, seed=9)
    inside = render.laser_core(loaded, table, band)
    assert core.shape == (inside.sum(),)
    assert np.array_equal(core, laser[inside])
    assert (laser > 0.2 * laser.max())[~inside].sum() == 0 and core.max() == laser.max()
