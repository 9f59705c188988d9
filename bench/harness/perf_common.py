"""Shared pieces of the performance harness: its parameters (quick and full runs), section names,
constants, and the figure helpers that keep every timing's spread (min / median / max)."""

from __future__ import annotations

import dataclasses
import math
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

SECTIONS = ("throughput", "pareto", "crlb", "render", "scan", "main_job", "growth", "sweep")
#: Extractors whose cost growth is measured (the ones with speed targets).
GROWTH_EXTRACTORS = ("cog", "gaussian", "steger")
#: Extractor used by the scan measurement.
SCAN_EXTRACTOR = "cog"
#: Peak threshold of the scans, counts above background: the naive path searches whole columns,
#: where the extractor's noise-based default reads ambient-lit shadow edges as lines.
SCAN_THRESHOLD = 25.0
#: Best extractor's target efficiency (RMS / CRLB) on the shot-and-read-noise-only flat segment.
CRLB_TARGET = 1.5
#: Re-exposure seeds start here (clear of the small seeds frames are rendered with).
FIRST_SEED = 5000
#: Rows each side of the true crossing used to fit the line model of a flat column, px.
FIT_HALF_WINDOW = 10
#: Relative change below which a deterministic figure counts as unchanged.
DETERMINISTIC_TOLERANCE = 1e-9


@dataclasses.dataclass(frozen=True)
class PerfParams:
    """How much work each measurement does (all recorded in ``perf.json``).

    Attributes
    ----------
    repeats : int
        Timed calls per extractor and dtype (after one warm-up).
    floor_repeats : int
        Timed memory passes before each extractor's timing.
    crlb_seeds : int
        Re-exposures per scene for the efficiency (speckle off; as many again with speckle on).
    crlb_columns : int
        Flat columns per scene.
    spps : tuple of int
        Render convergence sample counts.
    reference_spp : int
        Reference render of the convergence study.
    mc_seeds : tuple of int
        Monte Carlo seeds per spp.
    noise_seeds : int
        Sensor-noise seeds of the convergence study's noise floor.
    render_repeats : int
        Timed renders each of the full frame and the band.
    scan_frames : int
        Frames of the timed scans (band and naive).
    growth_repeats : int
        Timed calls per size of the cost-growth study.
    widths, heights : tuple of int
        Synthetic frame sizes of the cost-growth study, px.
    """

    repeats: int
    floor_repeats: int
    crlb_seeds: int
    crlb_columns: int
    spps: tuple[int, ...]
    reference_spp: int
    mc_seeds: tuple[int, ...]
    noise_seeds: int
    render_repeats: int
    scan_frames: int
    growth_repeats: int
    widths: tuple[int, ...] = (160, 320, 640, 1280, 2560)
    heights: tuple[int, ...] = (120, 240, 480, 960, 1920)


QUICK = PerfParams(
    repeats=15,
    floor_repeats=60,
    crlb_seeds=40,
    crlb_columns=100,
    spps=(1, 4, 16),
    reference_spp=64,
    mc_seeds=(2, 3),
    noise_seeds=8,
    render_repeats=3,
    scan_frames=20,
    growth_repeats=9,
)
FULL = PerfParams(
    repeats=50,
    floor_repeats=200,
    crlb_seeds=200,
    crlb_columns=200,
    spps=(1, 2, 4, 8, 16, 36, 64),  # multijitter rounds 32 up to 35
    reference_spp=256,
    mc_seeds=(2, 3, 4),
    noise_seeds=20,
    render_repeats=7,
    scan_frames=200,
    growth_repeats=15,
)


# ------------------------------------------------------------------------------------- figures


def _figure(values, unit: str, kind: str = "time") -> dict[str, Any]:
    """A figure with its spread: median, min, max and count of the finite samples.

    ``kind``: ``time`` (varies run to run) or ``error``/``ratio``/``count`` of fixed seeds
    (deterministic for the same code and machine).
    """
    v = [float(x) for x in np.atleast_1d(np.asarray(values, dtype=np.float64)) if math.isfinite(x)]
    if not v:
        return {"value": None, "min": None, "max": None, "n": 0, "unit": unit, "kind": kind}
    return {
        "value": float(statistics.median(v)),
        "min": min(v),
        "max": max(v),
        "n": len(v),
        "unit": unit,
        "kind": kind,
    }


def _ratio_figure(num: Sequence[float], den: Sequence[float], unit: str = "x") -> dict[str, Any]:
    """Ratio of two timed samples: median over median, spread from the extremes of each."""
    num, den = [float(x) for x in num], [float(x) for x in den]
    med = statistics.median(num) / statistics.median(den)
    return {
        "value": med,
        "min": min(num) / max(den),
        "max": max(num) / min(den),
        "n": min(len(num), len(den)),
        "unit": unit,
        "kind": "time",
    }


def _num(x) -> float | None:
    """JSON-friendly float (None for NaN/inf/None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _slope(sizes: Sequence[float], seconds: Sequence[float]) -> float | None:
    """Least-squares slope of log(time) on log(size)."""
    x, y = np.asarray(sizes, dtype=np.float64), np.asarray(seconds, dtype=np.float64)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])
