"""The speed probe runs and reports sane numbers (no timing assertions: CI machines vary)."""

from __future__ import annotations

import numpy as np
import pytest

from bench.harness import extractor_speed as speed
from bench.model import line_frames
from extractors import registry


def test_measure_table():
    rows = speed.measure(["cog", "max"], repeats=3)
    assert [r["name"] for r in rows] == ["cog", "max"]
    for r in rows:
        assert r["ms"] > 0 and r["pass_ms"] > 0
        assert r["ratio"] == pytest.approx(r["ms"] / r["pass_ms"])
        assert r["valid_columns"] == speed.WIDTH  # the synthetic line is in every column
    assert rows[0]["target"] == 2.0 and rows[1]["target"] is None
    text = speed.format_table(rows)
    assert "memory pass" in text and "cog" in text
    with pytest.raises(ValueError, match="repeats"):
        speed.measure(["cog"], repeats=0)


def test_synthetic_frame_is_recovered():
    frame = speed.synthetic_frame()
    assert frame.shape == (speed.HEIGHT, speed.WIDTH) and frame.dtype == np.uint8
    truth = line_frames.speed_centres()
    rows = registry.load("gaussian").extract(frame).rows
    # Noise 3 counts on a 190-count line: the fit scatters by ~0.02 px.
    assert np.abs(rows - truth).max() < 0.1
