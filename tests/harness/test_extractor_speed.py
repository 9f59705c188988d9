"""The speed probe times what it claims: a workload of known duration comes out at that duration,
inside an independent stopwatch, and the real extractors find the synthetic line."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

from bench.harness import extractor_speed as speed
from bench.model import line_frames
from extractors import registry


class _Sleeper:
    """An extractor that takes a known time per frame and finds no line."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def extract(self, frame, **_):
        time.sleep(self.seconds)
        return SimpleNamespace(rows=np.full(frame.shape[1], np.nan))


def test_measure_reports_a_known_workload(monkeypatch):
    naps = {"short": 0.004, "long": 0.012}
    monkeypatch.setattr(speed.registry, "load", lambda name: _Sleeper(naps[name]))
    repeats = 5
    t0 = time.perf_counter()
    short, long = speed.measure(["short", "long"], repeats=repeats)
    stopwatch = time.perf_counter() - t0
    # sleep() never returns early; the slack is for a loaded 2-core machine.
    assert 4.0 <= short["ms"] < 4.0 + 40.0
    assert 12.0 <= long["ms"] < 12.0 + 40.0
    assert long["ms"] - short["ms"] > 4.0
    # At least 3 of the 5 timed calls of each took its median or longer, and all of them ran
    # inside the outer stopwatch.
    assert 3 * (short["ms"] + long["ms"]) / 1e3 <= stopwatch
    assert short["valid_columns"] == 0 and short["target"] is None
    # The memory pass over a 640 x 480 uint8 frame is far below a millisecond sleep.
    assert 0 < short["pass_ms"] < 4.0 and short["ratio"] > 1.0


def test_measure_table_on_real_extractors():
    rows = speed.measure(["cog", "max"], repeats=2)
    assert [r["name"] for r in rows] == ["cog", "max"]
    assert all(r["valid_columns"] == speed.WIDTH for r in rows)  # the synthetic line is in every column
    assert rows[0]["target"] == 1.5 and rows[1]["target"] is None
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
