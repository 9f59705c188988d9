"""The ``exposure`` experiment: errors vs an exposure scale factor from under-exposed to heavily
saturated, and the factor at which the brightest surface just does not clip.

The sweep freezes the speckle pattern by default (one realisation, drawn once per experiment)
because speckle is set by the static surface and laser, not by the read-out
(``frozen_speckle=False``: a moving surface). Writes ``exposure.csv`` (columns
:data:`EXPOSURE_COLUMNS`) and ``exposure.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.model import sensor
from bench.pipeline.experiments.cells import (
    FIRST_SEED,
    cell_runner,
    count_failure,
    extract_all,
    failures_note,
    markdown_table,
    run_sweep_cells,
    scene_name,
    speckle_exposure,
)
from bench.pipeline.frames.frame import Frame

__all__ = ["EXPOSURE_COLUMNS", "exposure_cell", "exposure_experiment", "exposure_summary"]

EXPOSURE_COLUMNS = (
    "extractor",
    "exposure_factor",
    "peak_counts",
    "saturated_fraction",
    "mean_abs_px",
    "bias_px",
    "rms_px",
    "valid_rate",
)


#: Rows around a true crossing searched for its noise-free peak (as ``truth.mark_saturated``), px.
PEAK_RADIUS_PX = 3
#: "Not clipping": saturated share of the normal columns at most this.
CLIP_TOLERANCE = 0.01
#: Best exposure per extractor is searched among factors reporting at least this share of columns.
MIN_VALID_RATE_FOR_BEST = 0.9


def exposure_cell(task: Mapping, shared: Mapping) -> dict:
    """One exposure cell: the frame re-exposed at ``task["factor"]`` with ``task["seed"]``."""
    f, settings = task["factor"], shared["settings"]
    image = sensor.apply_electrons(
        f * shared["speckled_e"], f * shared["ambient_e"], settings, seed=task["seed"]
    )
    level = float(sensor.full_scale(settings))
    status, rows = extract_all(cell_runner(shared), shared["names"], image, level)
    return {"key": task["key"], "status": status, "rows": rows}


def _crossing_peaks(frame: Frame, expected: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Noise-free peak near the valid true crossings of some columns.

    Parameters
    ----------
    expected : (H, W) float64
        Noise-free counts.
    cols : (N,) int
        Columns, each with at least one valid crossing.

    Returns
    -------
    (N,) float64 counts: max of ``expected`` within ``PEAK_RADIUS_PX`` rows of any valid crossing.
    """
    true_rows, _ = frame.truth.valid_crossings()
    centres = np.rint(true_rows[cols])  # (N, K), NaN padded
    offsets = np.arange(-PEAK_RADIUS_PX, PEAK_RADIUS_PX + 1)
    rows = centres[:, :, None] + offsets  # (N, K, 2R+1)
    inside = np.isfinite(rows) & (rows >= 0) & (rows < expected.shape[0])
    safe = np.where(inside, rows, 0).astype(np.intp)
    values = np.where(inside, expected[safe, cols[:, None, None]], -np.inf)
    return values.reshape(len(cols), -1).max(axis=1)


def _row_errors(frame: Frame, line_rows: np.ndarray) -> np.ndarray:
    """Extracted row minus the nearest valid true crossing, (W,) float64 px; NaN if either is missing."""
    true_rows, _ = frame.truth.valid_crossings()
    diff = line_rows[:, None] - true_rows
    dist = np.where(np.isnan(diff), np.inf, np.abs(diff))
    pick = np.argmin(dist, axis=1)
    return diff[np.arange(diff.shape[0]), pick]


def _speckle_text(tables: Mapping[str, Any]) -> str:
    if tables.get("_frozen_speckle", True):
        return "one frozen speckle pattern (a static target: only shot and read noise change per seed)"
    return "a fresh speckle pattern with each seed's shot and read noise (a moving surface)"


def exposure_experiment(
    frame: Frame,
    names: Sequence[str],
    *,
    factors: Sequence[float] | None = None,
    n_seeds: int = 2,
    frozen_speckle: bool = True,
    client=None,
) -> dict[str, list[dict[str, Any]]]:
    """Errors of every extractor vs an exposure scale factor on laser and ambient light alike.

    Parameters
    ----------
    factors : sequence of float or None
        Exposure scale factors (> 0); None: 13 log-spaced from 0.1 to 10 (1 included: the frame as rendered).
    n_seeds : int
        Exposures per factor (>= 1), seeds ``FIRST_SEED + i``; errors are pooled over them.
    frozen_speckle : bool
        True: one speckle pattern for every factor and seed; False: fresh speckle per exposure.
    client : distributed.Client or None
        Run the (factor, seed) cells on this Dask cluster; None: in this process (sweep engine).

    Returns
    -------
    dict
        ``exposure``: one row per (factor, extractor), :data:`EXPOSURE_COLUMNS`. ``peak_counts``:
        median over the frame's ``normal`` columns of the noise-free peak near the true crossing,
        counts; ``saturated_fraction``: share of those columns whose peak reaches full scale (the
        rule of ``truth.mark_saturated``); error metrics (px) and ``valid_rate`` over all
        truth-valid columns (``normal`` and ``saturated``), pooled over seeds.
    """
    if factors is None:
        factors = np.geomspace(0.1, 10.0, 13)
    factors = [float(f) for f in factors]
    if not factors or not all(math.isfinite(f) and f > 0 for f in factors):
        raise ValueError(f"exposure: factors must be non-empty and all > 0, got {factors!r}")
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise ValueError(f"exposure: n_seeds must be an int >= 1, got {n_seeds!r}")
    masks = frame.truth.segment_masks()
    normal = np.nonzero(masks["normal"])[0]
    valid = masks["normal"] | masks["saturated"]
    if normal.size == 0:
        raise ValueError(f"exposure: scene {scene_name(frame)!r} has no normal (valid, unsaturated) columns")
    laser_e, ambient_e = sensor.mean_electrons(frame.laser, frame.ambient, frame.settings)
    # Noise-free levels (peak targets, saturation) come from the speckle-free mean, as in the truth.
    speckled_e, settings = speckle_exposure(frame, laser_e, frozen_speckle)
    fs = float(sensor.full_scale(settings))

    # One sweep cell per (factor, seed): a re-exposure and every extractor on it.
    tasks = [
        {"key": f"exposure-{k}-{i}", "factor": f, "seed": FIRST_SEED + i}
        for k, f in enumerate(factors)
        for i in range(n_seeds)
    ]
    shared = {"names": list(names), "speckled_e": speckled_e, "ambient_e": ambient_e, "settings": settings}
    results = run_sweep_cells(tasks, exposure_cell, shared, client)

    out, failures = [], {}
    for k, f in enumerate(factors):
        expected = sensor.expected_counts_from_electrons(f * laser_e, f * ambient_e, settings)
        peaks = _crossing_peaks(frame, expected, normal)
        errors = {name: [] for name in names}
        for i in range(n_seeds):
            cell = results[f"exposure-{k}-{i}"]
            for name in names:
                count_failure(failures, name, cell["status"][name])
                rows = cell["rows"][name]
                err = np.full(valid.sum(), np.nan) if rows is None else _row_errors(frame, rows)[valid]
                errors[name].append(err)
        for name in names:
            err = np.concatenate(errors[name])
            hit = err[np.isfinite(err)]
            out.append(
                {
                    "extractor": name,
                    "exposure_factor": f,
                    "peak_counts": float(np.median(peaks)),
                    "saturated_fraction": float(np.mean(peaks >= fs - 0.5)),
                    "mean_abs_px": float(np.abs(hit).mean()) if hit.size else math.nan,
                    "bias_px": float(hit.mean()) if hit.size else math.nan,
                    "rms_px": float(np.sqrt(np.mean(hit * hit))) if hit.size else math.nan,
                    "valid_rate": float(hit.size / err.size),
                }
            )
    return {"exposure": out, "_failures": failures, "_frozen_speckle": bool(frozen_speckle)}


def exposure_summary(rows: Sequence[Mapping[str, Any]]) -> tuple[float | None, dict[str, float | None]]:
    """The "brightest surface just not clipping" factor and the best factor per extractor.

    Returns
    -------
    just_not_clipping : float or None
        Largest factor whose saturated fraction of normal columns is at most ``CLIP_TOLERANCE``.
    best : dict of str -> float or None
        Per extractor the factor of least ``mean_abs_px`` among those with ``valid_rate`` >=
        ``MIN_VALID_RATE_FOR_BEST`` (all factors if none qualifies); None if it never reports.
    """
    unclipped = [r["exposure_factor"] for r in rows if r["saturated_fraction"] <= CLIP_TOLERANCE]
    just = max(unclipped) if unclipped else None
    best = {}
    for name in dict.fromkeys(r["extractor"] for r in rows):
        mine = [r for r in rows if r["extractor"] == name and math.isfinite(r["mean_abs_px"])]
        good = [r for r in mine if r["valid_rate"] >= MIN_VALID_RATE_FOR_BEST] or mine
        best[name] = min(good, key=lambda r: r["mean_abs_px"])["exposure_factor"] if good else None
    return just, best


def exposure_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
    rows = tables["exposure"]
    just, best = exposure_summary(rows)
    by_factor = {r["exposure_factor"]: r["peak_counts"] for r in rows}
    just_text = (
        f"**{just:.3g}×** (median peak {by_factor[just]:.0f} counts)"
        if just is not None
        else "none (the normal columns clip at every factor)"
    )
    best_lines = "\n".join(
        f"- {name}: {'never reports a line' if f is None else f'{f:.3g}× ({by_factor[f]:.0f} counts)'}"
        for name, f in best.items()
    )
    return (
        f"# Exposure sweep: {scene_name(frame)}\n\n"
        "Laser and ambient radiance were scaled together by `exposure_factor` (as a longer or shorter "
        f"exposure would) and re-exposed (geometry fixed, {_speckle_text(tables)}). "
        "`peak_counts` is the median over the frame's normal-segment columns of the noise-free peak within "
        f"±{PEAK_RADIUS_PX} rows of the true crossing; `saturated_fraction` the share of those columns whose "
        "peak reaches full scale. Errors (extracted row minus nearest valid true crossing, px) and "
        "`valid_rate` are over all truth-valid columns, saturated ones included, pooled over the seeds, so "
        "clipping effects show.\n\n"
        + markdown_table(rows, EXPOSURE_COLUMNS, {"exposure_factor": 3, "peak_counts": 1})
        + f"\nBrightest surface just not clipping (saturated share of normal columns <= "
        f"{100 * CLIP_TOLERANCE:g} %): {just_text}.\n\n"
        f"Best factor per extractor (least mean |error| among factors with valid_rate >= "
        f"{100 * MIN_VALID_RATE_FOR_BEST:g} %):\n\n{best_lines}\n"
        + failures_note(tables.get("_failures", {}))
    )
