"""``cog_window``: the textbook chapter's centre of gravity (window on the first maximum sample)."""

from __future__ import annotations

import numpy as np

from bench.model.line_frames import gaussian_line, phases
from extractors import registry

SAT = 255.0


def test_cog_window_is_a_registered_builtin():
    assert "cog_window" in registry.available()
    ext = registry.load("cog_window")
    assert ext.name == "cog_window" and ext.trusted


def test_unclipped_line_gives_exactly_cogs_rows():
    """Without a plateau the first maximum is the maximum: the two CoGs are the same estimator."""
    centre = phases(41, 30.0)
    image = gaussian_line(centre, 2.0, amplitude=180.0, background=20.0)
    rng = np.random.default_rng(5)
    noisy = np.clip(np.rint(image + rng.normal(0, 2.0, image.shape)), 0, 255).astype(np.uint8)
    a = registry.load("cog_window").extract(noisy)
    b = registry.load("cog").extract(noisy)
    np.testing.assert_array_equal(a.rows, b.rows)


def test_clipped_plateau_pulls_the_window_centroid_up():
    """On a clipped line the window sits on the top end of the tied maxima: every column reads
    too high (smaller row), by a fraction of the plateau; ``cog`` centres on the plateau instead."""
    centre = phases(41, 50.0)
    image = np.minimum(gaussian_line(centre, 2.0, height=100, amplitude=760.0, background=30.0), SAT)
    image = np.rint(image).astype(np.uint8)
    window = registry.load("cog_window").extract(image, saturation_level=SAT)
    centred = registry.load("cog").extract(image, saturation_level=SAT)
    err_window = window.rows - centre
    err_centred = centred.rows - centre
    assert window.saturated.all()
    assert np.all(err_window < -0.1)  # one direction, every column
    assert np.abs(err_window).mean() > 5 * np.abs(err_centred).mean()
    assert np.abs(err_centred).max() < 0.1
