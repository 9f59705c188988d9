"""What the one-frame experiments share: re-exposure helpers, the sweep-engine plumbing of their
cells, and their Markdown pieces.

The frame's geometry stays fixed: an experiment's new frames are re-exposures of its laser and
ambient radiance maps (:func:`bench.model.sensor.apply_electrons`), never re-renders. Each
re-exposure with every extractor on it is one *cell* of the sweep engine
(:func:`bench.pipeline.sweep.engine.run_cells`), so the cells run in this process or on a Dask
cluster alike. Extractors run through :class:`bench.pipeline.isolation.runner.ExtractorRunner`, so
third-party plugins stay crash-isolated; every extractor sees the same frames.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench import markdown
from bench.model import sensor
from bench.pipeline.frames.frame import Frame
from bench.pipeline.isolation.runner import ExtractorRunner

#: Seeds of the re-exposures start here (clear of the small seeds frames are rendered with).
FIRST_SEED = 1000
#: Seed of the frozen speckle pattern.
SPECKLE_SEED = 7


# ------------------------------------------------------------------------ cells of the sweep engine


def lines_of(outcome) -> np.ndarray | None:
    """The (W,) float64 rows of an ``ok`` outcome, else None (counts as no detection)."""
    return np.asarray(outcome.result.rows, dtype=np.float64) if outcome.status == "ok" else None


def extract_all(runner, names: Sequence[str], image: np.ndarray, level: float) -> tuple[dict, dict]:
    """Statuses and (W,) rows (None unless ok) of every extractor on one re-exposure."""
    status, rows = {}, {}
    for name in names:
        outcome = runner.run(name, image, saturation_level=level)
        status[name], rows[name] = outcome.status, lines_of(outcome)
    return status, rows


def cell_runner(shared: Mapping):
    """The runner of a cell: the in-process one in ``shared``, else this worker's own."""
    from bench.pipeline.sweep.cell import worker_runner

    return shared.get("runner") or worker_runner(shared["names"])


def run_sweep_cells(tasks: list[dict], cell, shared: dict, client) -> dict[str, dict]:
    """Run experiment cells on the sweep engine; results by key.

    In-process the cells share one runner, closed at the end. A cell the engine reports failed
    (its Dask worker kept dying) counts as ``crashed`` for every extractor.
    """
    from bench.pipeline.sweep.engine import run_cells

    if client is None:
        with ExtractorRunner(shared["names"]) as runner:
            results = run_cells(tasks, cell, shared={**shared, "runner": runner})
    else:
        results = run_cells(tasks, cell, client=client, shared=shared)
    out = {}
    for r in results:
        if not isinstance(r.get("status"), dict):
            r = {
                **r,
                "status": dict.fromkeys(shared["names"], "crashed"),
                "rows": dict.fromkeys(shared["names"]),
            }
            r["read_peaks"] = np.full(len(shared.get("cols", ())), np.nan)
        out[r["key"]] = r
    return out


def count_failure(failures: dict, name: str, status: str) -> None:
    """Tally a non-ok call: ``failures[name][status] += 1``."""
    if status != "ok":
        failures.setdefault(name, {})
        failures[name][status] = failures[name].get(status, 0) + 1


# ----------------------------------------------------------------------------------- re-exposure


def speckle_exposure(
    frame: Frame, laser_e: np.ndarray, frozen: bool = True
) -> tuple[np.ndarray, sensor.SensorSettings]:
    """Laser electrons with one fixed speckle realisation applied, and settings without speckle.

    With ``frozen=False`` both come back unchanged, so every re-exposure draws its own speckle
    (a moving surface).

    Returns
    -------
    laser_e : (H, W) float64
        Speckled mean laser electrons (mean over the pattern unchanged).
    settings : SensorSettings
        ``frame.settings`` with ``speckle_contrast = 0`` so re-exposures add only shot/read noise.
    """
    settings = frame.settings
    if not frozen:
        return laser_e, settings
    c = settings.speckle_contrast
    if c > 0:
        rng = np.random.default_rng(SPECKLE_SEED)
        pattern = sensor.speckle_pattern(laser_e.shape, sensor.speckle_grain_px(settings), rng)
        laser_e = laser_e * (1.0 - c + c * pattern)
    return laser_e, dataclasses.replace(settings, speckle_contrast=0.0)


def top_heights(frame: Frame) -> np.ndarray:
    """Per column the highest valid true height, (W,) float64 mm; NaN where no valid crossing."""
    _, heights = frame.truth.valid_crossings()
    has = np.isfinite(heights).any(axis=1)
    top = np.full(heights.shape[0], np.nan)
    top[has] = np.nanmax(heights[has], axis=1)
    return top


# -------------------------------------------------------------------------------------- Markdown


def scene_name(frame: Frame) -> str:
    return str(frame.meta.get("scene", "scene"))


def _fmt(value: Any, digits: int = 3) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, int | np.integer):
        return str(int(value))
    v = float(value)
    return "" if math.isnan(v) else f"{v:.{digits}f}"


def markdown_table(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str], digits: Mapping[str, int]
) -> str:
    """GitHub Markdown table; floats to ``digits[col]`` decimals (3 by default), NaN blank."""
    numeric = [j for j, k in enumerate(columns) if k not in ("extractor", "feature")]
    cells = ([_fmt(r[k], digits.get(k, 3)) for k in columns] for r in rows)
    return markdown.table(columns, cells, numeric=numeric)


def failures_note(failures: Mapping[str, Mapping[str, int]]) -> str:
    """One line per extractor with non-ok calls (their rows count as no detection)."""
    if not failures:
        return ""
    parts = [
        f"{name}: " + ", ".join(f"{n} {status}" for status, n in sorted(st.items()))
        for name, st in failures.items()
    ]
    return "\nCalls that did not return a line (counted as no detection): " + "; ".join(parts) + ".\n"
