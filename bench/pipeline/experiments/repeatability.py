"""The ``repeatability`` experiment: std of the extracted row over sensor-noise seeds on flat belt
columns, at two peak levels, with the speckle redrawn per seed (``fresh``, the textbook chapter's
protocol) and frozen.

Writes ``repeatability.csv`` (columns :data:`REPEATABILITY_COLUMNS`) and ``repeatability.md``.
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
    top_heights,
)
from bench.pipeline.frames.frame import Frame

__all__ = [
    "REPEATABILITY_COLUMNS",
    "SPECKLE_MODES",
    "SPECKLE_NOTE",
    "flat_columns",
    "repeatability_cell",
    "repeatability_experiment",
]

REPEATABILITY_COLUMNS = (
    "extractor",
    "speckle",
    "peak",
    "std_px",
    "std_mm",
    "n_columns",
    "n_seeds",
    "detect_rate",
    "measured_peak",
)

#: Flat (belt) columns: true height below this, mm.
FLAT_HEIGHT_MM = 0.5
#: Flat columns also need flat neighbours this far on each side (2-D filters see them), columns.
FLAT_NEIGHBOURS = 3
#: Speckle protocols of the repeatability experiment: ``fresh`` redraws the pattern with every seed
#: (the textbook chapter's protocol; a part moved by more than the speckle correlation length
#: between profiles), ``frozen`` keeps one pattern (a stationary part under a stationary laser).
SPECKLE_MODES = ("fresh", "frozen")

#: Which speckle mode to quote when (repeatability.md and the report).
SPECKLE_NOTE = (
    "`speckle` = `fresh`: the multiplicative speckle is redrawn with every seed, as in the textbook "
    "chapter's protocol, where it is part of the random noise; `frozen`: one speckle pattern for all "
    "seeds, only shot and read noise vary. Quote `frozen` for a stationary part under a stationary "
    "laser (the speckle is then a fixed, repeatable error that averaging frames does not remove) and "
    "`fresh` for a scan that moves the part by more than the speckle correlation length (about the "
    "grain size on the sensor) between profiles: every profile then sees a new pattern, and the "
    "speckle adds to the jitter."
)


def repeatability_cell(task: Mapping, shared: Mapping) -> dict:
    """One repeatability cell: speckle mode ``task["mode"]``, laser scaled by ``task["scale"]``,
    noise seed ``task["seed"]``; rows and read peaks on the flat columns only."""
    speckled_e, settings = shared["exposures"][task["mode"]]
    cols = shared["cols"]
    image = sensor.apply_electrons(
        task["scale"] * speckled_e, shared["ambient_e"], settings, seed=task["seed"]
    )
    level = float(sensor.full_scale(settings))
    status, rows = extract_all(cell_runner(shared), shared["names"], image, level)
    return {
        "key": task["key"],
        "status": status,
        "rows": {n: (None if r is None else r[cols]) for n, r in rows.items()},
        "read_peaks": image[:, cols].max(axis=0),
    }


def flat_columns(frame: Frame, n_columns: int) -> np.ndarray:
    """Up to ``n_columns`` flat belt columns spread evenly across the image.

    A candidate is in the ``normal`` segment (valid, unsaturated) with exactly one crossing of
    true height below ``FLAT_HEIGHT_MM``, and its ``FLAT_NEIGHBOURS`` neighbours on each side
    qualify too (filters across columns then see flat belt only).

    Returns
    -------
    (N,) int64 sorted column indices, N <= n_columns.
    """
    truth = frame.truth
    top = top_heights(frame)
    n_cross = np.bincount(truth.cols, minlength=truth.width)
    ok = (
        truth.segment_masks()["normal"]
        & (n_cross == 1)
        & (np.abs(np.nan_to_num(top, nan=np.inf)) < FLAT_HEIGHT_MM)
    )
    # Erode: every column of the window must qualify (edges of the image count as not flat).
    padded = np.concatenate(([False] * FLAT_NEIGHBOURS, ok, [False] * FLAT_NEIGHBOURS)).astype(np.int64)
    window = 2 * FLAT_NEIGHBOURS + 1
    sums = np.convolve(padded, np.ones(window, dtype=np.int64), mode="valid")
    candidates = np.nonzero(sums == window)[0]
    if candidates.size <= n_columns:
        return candidates.astype(np.int64)
    pick = np.unique(np.round(np.linspace(0, candidates.size - 1, n_columns)).astype(np.int64))
    return candidates[pick].astype(np.int64)


def _laser_scale_for_peak(
    laser_e: np.ndarray, ambient_e: np.ndarray, settings: sensor.SensorSettings, target: float
) -> float:
    """Factor on the laser electrons that puts the median noise-free column peak at ``target`` counts.

    Parameters
    ----------
    laser_e, ambient_e : (H, N) float64
        Mean electrons of the chosen columns.

    Raises
    ------
    ValueError
        ``target`` outside (background peak, full scale).
    """
    fs = float(sensor.full_scale(settings))

    def median_peak(scale: float) -> float:
        counts = sensor.expected_counts_from_electrons(scale * laser_e, ambient_e, settings)
        return float(np.median(counts.max(axis=0)))

    floor = median_peak(0.0)
    if not floor < target < fs - 0.5:
        raise ValueError(
            f"repeatability: peaks must lie between the background peak ({floor:.1f} counts) and full scale "
            f"({fs:g} counts), got {target!r}"
        )
    if median_peak(1.0) <= floor:
        raise ValueError("repeatability: the flat columns carry no laser light")
    lo, hi = 0.0, 1.0
    while median_peak(hi) < target:  # monotone in the scale; doubling reaches the target quickly
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if median_peak(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def repeatability_experiment(
    frame: Frame,
    names: Sequence[str],
    *,
    n_seeds: int = 50,
    n_columns: int = 100,
    peaks: Sequence[float] = (220.0, 100.0),
    speckle: Sequence[str] = SPECKLE_MODES,
    client=None,
) -> dict[str, list[dict[str, Any]]]:
    """Std of the extracted row over sensor-noise seeds on flat columns, per speckle mode and peak.

    For each target peak the laser electrons are scaled so the median noise-free peak (counts as
    read: background included) over the flat columns equals the target; ``n_seeds`` frames are
    exposed with seeds ``FIRST_SEED + i`` and every extractor runs on each. The seeds are the same
    for both speckle modes, so the modes differ only by the speckle.

    Parameters
    ----------
    n_seeds : int
        Exposures per peak (>= 2).
    n_columns : int
        Flat columns to use (>= 1); fewer if the scene has fewer.
    peaks : sequence of float
        Target median noise-free peaks, counts.
    speckle : sequence of str
        Modes of :data:`SPECKLE_MODES`: ``fresh`` (speckle redrawn per seed with the shot and read
        noise) and/or ``frozen`` (one pattern for all seeds: only shot and read noise vary).
    client : distributed.Client or None
        Run the (speckle mode, peak, seed) cells on this Dask cluster; None: in this process.
        Either way the cells go through the sweep engine (:func:`bench.pipeline.sweep.engine.run_cells`).

    Returns
    -------
    dict
        ``repeatability``: one row per (speckle, peak, extractor), :data:`REPEATABILITY_COLUMNS`.
        ``std_px``: per-column sample std (ddof 1) of the extracted row over the seeds that detect a
        line (columns with fewer than 2 detections skipped), averaged over the columns, px.
        ``std_mm``: the same for the heights ``calibration.height_mm(col, row)``, mm.
        ``detect_rate``: share of (seed, column) pairs with a line. ``measured_peak``: median over
        columns and seeds of the column's maximum count as read, counts.
    """
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 2:
        raise ValueError(f"repeatability: n_seeds must be an int >= 2, got {n_seeds!r}")
    if isinstance(n_columns, bool) or not isinstance(n_columns, int) or n_columns < 1:
        raise ValueError(f"repeatability: n_columns must be an int >= 1, got {n_columns!r}")
    peaks = [float(p) for p in peaks]
    if not peaks:
        raise ValueError("repeatability: peaks is empty")
    modes = [speckle] if isinstance(speckle, str) else list(speckle)
    if not modes or any(m not in SPECKLE_MODES for m in modes):
        raise ValueError(f"repeatability: speckle must be among {', '.join(SPECKLE_MODES)}, got {speckle!r}")
    cols = flat_columns(frame, n_columns)
    if cols.size == 0:
        raise ValueError(f"repeatability: scene {scene_name(frame)!r} has no flat, unsaturated belt columns")
    laser_e, ambient_e = sensor.mean_electrons(frame.laser, frame.ambient, frame.settings)
    colsf = cols.astype(np.float64)

    modes = list(dict.fromkeys(modes))
    # Noise-free levels (peak targets, saturation) come from the speckle-free mean, as in the truth.
    exposures = {mode: speckle_exposure(frame, laser_e, mode == "frozen") for mode in modes}
    scales = {
        (mode, p): _laser_scale_for_peak(laser_e[:, cols], ambient_e[:, cols], exposures[mode][1], target)
        for mode in modes
        for p, target in enumerate(peaks)
    }
    # One sweep cell per (speckle mode, peak, seed): a re-exposure and every extractor on it.
    tasks = [
        {
            "key": f"repeatability-{mode}-{p}-{i}",
            "mode": mode,
            "scale": scales[(mode, p)],
            "seed": FIRST_SEED + i,
        }
        for mode in modes
        for p in range(len(peaks))
        for i in range(n_seeds)
    ]
    shared = {"names": list(names), "exposures": exposures, "ambient_e": ambient_e, "cols": cols}
    results = run_sweep_cells(tasks, repeatability_cell, shared, client)

    out, failures = [], {}
    for mode in modes:
        for p, target in enumerate(peaks):
            lines = {name: np.full((n_seeds, cols.size), np.nan) for name in names}
            read_peaks = np.empty((n_seeds, cols.size))
            for i in range(n_seeds):
                cell = results[f"repeatability-{mode}-{p}-{i}"]
                read_peaks[i] = cell["read_peaks"]
                for name in names:
                    count_failure(failures, name, cell["status"][name])
                    if cell["rows"][name] is not None:
                        lines[name][i] = cell["rows"][name]
            for name in names:
                rows = lines[name]
                heights = np.asarray(frame.calibration.height_mm(colsf[None, :], rows), dtype=np.float64)
                enough = np.isfinite(rows).sum(axis=0) >= 2
                std_px = np.nanstd(rows[:, enough], axis=0, ddof=1)
                std_mm = np.nanstd(heights[:, enough], axis=0, ddof=1)
                out.append(
                    {
                        "extractor": name,
                        "speckle": mode,
                        "peak": target,
                        "std_px": float(std_px.mean()) if enough.any() else math.nan,
                        "std_mm": float(std_mm.mean()) if enough.any() else math.nan,
                        "n_columns": int(cols.size),
                        "n_seeds": int(n_seeds),
                        "detect_rate": float(np.isfinite(rows).mean()),
                        "measured_peak": float(np.median(read_peaks)),
                    }
                )
    return {"repeatability": out, "_failures": failures}


def repeatability_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
    rows = tables["repeatability"]
    n_cols = rows[0]["n_columns"] if rows else 0
    n_seeds = rows[0]["n_seeds"] if rows else 0
    return (
        f"# Repeatability: {scene_name(frame)}\n\n"
        f"On {n_cols} flat belt columns spread across the image (valid, unsaturated, true height below "
        f"{FLAT_HEIGHT_MM:g} mm, flat neighbours within ±{FLAT_NEIGHBOURS} columns) the frame's radiance was "
        f"re-exposed with {n_seeds} sensor-noise seeds, geometry fixed. "
        "For each `peak` the laser radiance was scaled so that the median "
        "noise-free peak over those columns, background included (counts as read), equals the target. "
        "`std_px` is the per-column sample standard deviation of the extracted row over the seeds, averaged "
        "over the columns; `std_mm` is the same for the heights from the calibration "
        "(`calibration.height_mm(col, row)` per seed, not `std_px` times a sensitivity). `detect_rate` is "
        "the share of (seed, column) pairs with a line; `measured_peak` the median of the column maxima "
        "as read, to compare with the noise-free target.\n\n"
        + SPECKLE_NOTE
        + "\n\n"
        + markdown_table(
            rows, REPEATABILITY_COLUMNS, {"peak": 0, "std_px": 4, "std_mm": 4, "measured_peak": 1}
        )
        + failures_note(tables.get("_failures", {}))
    )
