"""Experiments on one frame: per-segment scores with feature heights, repeatability, exposure sweep.

Each experiment writes ``<name>.csv`` and ``<name>.md`` (a Markdown table with a paragraph on what
was measured and how) into an output folder, every file atomically through :mod:`bench.fileio`:

``segments``
    The suite's per-segment score table (``segments.csv``, columns :data:`bench.metrics.score.SCORE_COLUMNS`)
    plus true vs measured heights at the two highest objects' tops (``segments_heights.csv``,
    columns :data:`HEIGHT_COLUMNS`).
``repeatability``
    Std of the extracted row over sensor-noise seeds on flat belt columns, at two peak levels, with
    the speckle redrawn per seed (``fresh``, the textbook chapter's protocol) and frozen (columns
    :data:`REPEATABILITY_COLUMNS`).
``exposure``
    Errors vs an exposure scale factor from under-exposed to heavily saturated (columns
    :data:`EXPOSURE_COLUMNS`).

The frame's geometry stays fixed: new frames are re-exposures of its laser and ambient radiance
maps (:func:`bench.model.sensor.apply_electrons`), never re-renders. The exposure sweep freezes the
speckle pattern by default (one realisation, drawn once per experiment) because speckle is set by
the static surface and laser, not by the read-out (``frozen_speckle=False``: a moving surface);
repeatability runs both modes (``speckle``).
Extractors run through :class:`bench.pipeline.isolation.runner.ExtractorRunner` so third-party plugins stay
crash-isolated; every extractor sees the same frames.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio, markdown
from bench.metrics import score
from bench.model import sensor
from bench.pipeline.frames.frame import Frame
from bench.pipeline.isolation.runner import ExtractorRunner
from bench.pipeline.jobs.suite import extract_and_time

__all__ = [
    "EXPERIMENTS",
    "EXPOSURE_COLUMNS",
    "HEIGHT_COLUMNS",
    "REPEATABILITY_COLUMNS",
    "exposure_experiment",
    "exposure_summary",
    "find_objects",
    "flat_columns",
    "repeatability_experiment",
    "run_experiment",
    "run_experiment_tables",
    "segments_experiment",
]

EXPERIMENTS = ("segments", "repeatability", "exposure")

HEIGHT_COLUMNS = ("extractor", "feature", "col", "true_height_mm", "measured_height_mm", "error_mm")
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

#: A column belongs to an object when its true height exceeds this, mm.
OBJECT_HEIGHT_MM = 5.0
#: Half-width of the column window averaged around an object's top, columns.
TOP_HALF_WINDOW = 2
#: Flat (belt) columns: true height below this, mm.
FLAT_HEIGHT_MM = 0.5
#: Flat columns also need flat neighbours this far on each side (2-D filters see them), columns.
FLAT_NEIGHBOURS = 3
#: Rows around a true crossing searched for its noise-free peak (as ``truth.mark_saturated``), px.
PEAK_RADIUS_PX = 3
#: "Not clipping": saturated share of the normal columns at most this.
CLIP_TOLERANCE = 0.01
#: Best exposure per extractor is searched among factors reporting at least this share of columns.
MIN_VALID_RATE_FOR_BEST = 0.9
#: Seeds of the re-exposures start here (clear of the small seeds frames are rendered with).
FIRST_SEED = 1000
#: Seed of the frozen speckle pattern.
SPECKLE_SEED = 7
#: Speckle protocols of the repeatability experiment: ``fresh`` redraws the pattern with every seed
#: (the textbook chapter's protocol; a part moved by more than the speckle correlation length
#: between profiles), ``frozen`` keeps one pattern (a stationary part under a stationary laser).
SPECKLE_MODES = ("fresh", "frozen")


# ------------------------------------------------------------------------ cells of the sweep engine


def _extract_all(runner, names: Sequence[str], image: np.ndarray, level: float) -> tuple[dict, dict]:
    """Statuses and (W,) rows (None unless ok) of every extractor on one re-exposure."""
    status, rows = {}, {}
    for name in names:
        outcome = runner.run(name, image, saturation_level=level)
        status[name], rows[name] = outcome.status, _lines_of(outcome)
    return status, rows


def _cell_runner(shared: Mapping):
    from bench.pipeline.sweep.cell import worker_runner

    return shared.get("runner") or worker_runner(shared["names"])


def exposure_cell(task: Mapping, shared: Mapping) -> dict:
    """One exposure cell: the frame re-exposed at ``task["factor"]`` with ``task["seed"]``."""
    f, settings = task["factor"], shared["settings"]
    image = sensor.apply_electrons(
        f * shared["speckled_e"], f * shared["ambient_e"], settings, seed=task["seed"]
    )
    level = float(sensor.full_scale(settings))
    status, rows = _extract_all(_cell_runner(shared), shared["names"], image, level)
    return {"key": task["key"], "status": status, "rows": rows}


def repeatability_cell(task: Mapping, shared: Mapping) -> dict:
    """One repeatability cell: speckle mode ``task["mode"]``, laser scaled by ``task["scale"]``,
    noise seed ``task["seed"]``; rows and read peaks on the flat columns only."""
    speckled_e, settings = shared["exposures"][task["mode"]]
    cols = shared["cols"]
    image = sensor.apply_electrons(
        task["scale"] * speckled_e, shared["ambient_e"], settings, seed=task["seed"]
    )
    level = float(sensor.full_scale(settings))
    status, rows = _extract_all(_cell_runner(shared), shared["names"], image, level)
    return {
        "key": task["key"],
        "status": status,
        "rows": {n: (None if r is None else r[cols]) for n, r in rows.items()},
        "read_peaks": image[:, cols].max(axis=0),
    }


def _run_sweep_cells(tasks: list[dict], cell, shared: dict, client) -> dict[str, dict]:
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


# ------------------------------------------------------------------------------------ helpers


def _scene_name(frame: Frame) -> str:
    return str(frame.meta.get("scene", "scene"))


def _electrons(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
    """Mean laser and ambient electrons per pixel, (H, W) float64 each."""
    k = sensor.electrons_per_radiance(frame.settings)
    laser = np.asarray(frame.laser, dtype=np.float64) * k
    ambient = np.broadcast_to(np.asarray(frame.ambient, dtype=np.float64) * k, laser.shape)
    return laser, ambient


def _frozen_speckle(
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


def _top_heights(frame: Frame) -> np.ndarray:
    """Per column the highest valid true height, (W,) float64 mm; NaN where no valid crossing."""
    _, heights = frame.truth.valid_crossings()
    has = np.isfinite(heights).any(axis=1)
    top = np.full(heights.shape[0], np.nan)
    top[has] = np.nanmax(heights[has], axis=1)
    return top


def _lines_of(outcome) -> np.ndarray | None:
    return np.asarray(outcome.result.rows, dtype=np.float64) if outcome.status == "ok" else None


def _fmt(value: Any, digits: int = 3) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, int | np.integer):
        return str(int(value))
    v = float(value)
    return "" if math.isnan(v) else f"{v:.{digits}f}"


def _markdown_table(
    rows: Sequence[Mapping[str, Any]], columns: Sequence[str], digits: Mapping[str, int]
) -> str:
    """GitHub Markdown table; floats to ``digits[col]`` decimals (3 by default), NaN blank."""
    numeric = [j for j, k in enumerate(columns) if k not in ("extractor", "feature")]
    cells = ([_fmt(r[k], digits.get(k, 3)) for k in columns] for r in rows)
    return markdown.table(columns, cells, numeric=numeric)


def _failures_note(failures: Mapping[str, Mapping[str, int]]) -> str:
    """One line per extractor with non-ok calls (their rows count as no detection)."""
    if not failures:
        return ""
    parts = [
        f"{name}: " + ", ".join(f"{n} {status}" for status, n in sorted(st.items()))
        for name, st in failures.items()
    ]
    return "\nCalls that did not return a line (counted as no detection): " + "; ".join(parts) + ".\n"


def _speckle_text(tables: Mapping[str, Any]) -> str:
    if tables.get("_frozen_speckle", True):
        return "one frozen speckle pattern (a static target: only shot and read noise change per seed)"
    return "a fresh speckle pattern with each seed's shot and read noise (a moving surface)"


def _count_failure(failures: dict, name: str, status: str) -> None:
    if status != "ok":
        failures.setdefault(name, {})
        failures[name][status] = failures[name].get(status, 0) + 1


# ----------------------------------------------------------------------------------- segments


def find_objects(frame: Frame, threshold_mm: float = OBJECT_HEIGHT_MM) -> list[tuple[int, int, int]]:
    """Objects standing on the belt, highest first.

    An object is a run of columns whose valid true height exceeds ``threshold_mm``; columns with no
    valid crossing (shadow, occlusion) do not split a run, only a valid column at or below the
    threshold does, so a shadow across a slope leaves one object.

    Returns
    -------
    list of (first_col, last_col, top_col)
        Inclusive column range and the column of the highest true height, sorted by that height,
        descending.
    """
    top = _top_heights(frame)
    low = np.isfinite(top) & (top <= threshold_mm)
    high = np.isfinite(top) & (top > threshold_mm)
    # Runs between low columns; keep those holding at least one high column.
    run_id = np.cumsum(low)
    objects = []
    for rid in np.unique(run_id[high]):
        members = np.nonzero(high & (run_id == rid))[0]
        peak = members[np.argmax(top[members])]
        objects.append((int(members[0]), int(members[-1]), int(peak)))
    objects.sort(key=lambda o: -top[o[2]])
    return objects


def _height_rows(frame: Frame, name: str, line_rows: np.ndarray | None, features) -> list[dict[str, Any]]:
    top = _top_heights(frame)
    width = frame.truth.width
    cols = np.arange(width, dtype=np.float64)
    rows = np.full(width, np.nan) if line_rows is None else line_rows
    measured = np.asarray(frame.calibration.height_mm(cols, rows), dtype=np.float64)
    out = []
    for feature, col in features:
        lo, hi = max(col - TOP_HALF_WINDOW, 0), min(col + TOP_HALF_WINDOW + 1, width)
        for label, sl in ((feature, slice(col, col + 1)), (f"{feature}_pm{TOP_HALF_WINDOW}", slice(lo, hi))):
            true_h, meas_h = top[sl], measured[sl]
            both = np.isfinite(true_h) & np.isfinite(meas_h)
            t = float(np.nanmean(true_h)) if np.isfinite(true_h).any() else math.nan
            m = float(np.mean(meas_h[both])) if both.any() else math.nan
            # Error over the same columns on both sides, so a missed column does not bias it.
            e = float(np.mean(meas_h[both] - true_h[both])) if both.any() else math.nan
            out.append(
                {
                    "extractor": name,
                    "feature": label,
                    "col": int(col),
                    "true_height_mm": t,
                    "measured_height_mm": m,
                    "error_mm": e,
                }
            )
    return out


def segments_experiment(frame: Frame, names: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    """Per-segment scores of every extractor on the frame, and heights at the objects' tops.

    The highest object is reported as ``prism_apex``, the second as ``bump_top`` (the textbook and
    profile-target scenes' prism and bump); each also as the mean over ``±TOP_HALF_WINDOW`` columns
    (``..._pm2``).

    Returns
    -------
    dict
        ``segments``: score rows (:data:`bench.metrics.score.SCORE_COLUMNS`); ``segments_heights``: rows
        of :data:`HEIGHT_COLUMNS`.
    """
    objects = find_objects(frame)
    features = list(zip(("prism_apex", "bump_top"), (o[2] for o in objects), strict=False))
    scores, heights = [], []
    with ExtractorRunner(list(names)) as runner:
        for name in names:
            outcome, ms = extract_and_time(runner, name, frame)
            lines = _lines_of(outcome)
            scores += score.score_line(
                frame.truth,
                lines,
                frame.calibration,
                scene=_scene_name(frame),
                extractor=name,
                status=outcome.status,
                ms_per_frame=ms,
            )
            heights += _height_rows(frame, name, lines, features)
    return {"segments": scores, "segments_heights": heights}


def _segments_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
    heights = tables["segments_heights"]
    features = sorted({(r["feature"], r["col"]) for r in heights}, key=lambda f: (f[1], f[0]))
    where = ", ".join(f"{f} at column {c}" for f, c in features if not f.endswith(f"_pm{TOP_HALF_WINDOW}"))
    return (
        f"# Segments: {_scene_name(frame)}\n\n"
        "Each extractor ran once on the rendered frame (timing: median of repeated calls). Errors are "
        "the extracted row minus the nearest valid true crossing of the column, in px, and the matching "
        "height error through the frame's calibration, in mm, split into the ground truth's segments: "
        "`normal` (valid, unsaturated), `saturated` (the noise-free peak reaches full scale) and "
        "`shadowed` (no valid crossing; only the false-detection rate applies).\n\n"
        + score.scores_markdown(tables["segments"])
        + "\n## Heights at the object tops\n\n"
        f"Objects are runs of columns whose true height exceeds {OBJECT_HEIGHT_MM:g} mm (shadowed columns do "
        "not split a run); the highest is the prism, the second the bump, and each top is the column "
        f"of the largest true height in its run ({where or 'none found'}). Measured height = "
        "`calibration.height_mm(col, extracted row)`; `_pm2` rows average the columns within "
        f"±{TOP_HALF_WINDOW} of the top (columns without a detection are left out on both sides).\n\n"
        + _markdown_table(heights, HEIGHT_COLUMNS, {"col": 0})
    )


# ------------------------------------------------------------------------------ repeatability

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
    top = _top_heights(frame)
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
        raise ValueError(f"repeatability: scene {_scene_name(frame)!r} has no flat, unsaturated belt columns")
    laser_e, ambient_e = _electrons(frame)
    colsf = cols.astype(np.float64)

    modes = list(dict.fromkeys(modes))
    # Noise-free levels (peak targets, saturation) come from the speckle-free mean, as in the truth.
    exposures = {mode: _frozen_speckle(frame, laser_e, mode == "frozen") for mode in modes}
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
    results = _run_sweep_cells(tasks, repeatability_cell, shared, client)

    out, failures = [], {}
    for mode in modes:
        for p, target in enumerate(peaks):
            lines = {name: np.full((n_seeds, cols.size), np.nan) for name in names}
            read_peaks = np.empty((n_seeds, cols.size))
            for i in range(n_seeds):
                cell = results[f"repeatability-{mode}-{p}-{i}"]
                read_peaks[i] = cell["read_peaks"]
                for name in names:
                    _count_failure(failures, name, cell["status"][name])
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


def _repeatability_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
    rows = tables["repeatability"]
    n_cols = rows[0]["n_columns"] if rows else 0
    n_seeds = rows[0]["n_seeds"] if rows else 0
    return (
        f"# Repeatability: {_scene_name(frame)}\n\n"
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
        + _markdown_table(
            rows, REPEATABILITY_COLUMNS, {"peak": 0, "std_px": 4, "std_mm": 4, "measured_peak": 1}
        )
        + _failures_note(tables.get("_failures", {}))
    )


# ----------------------------------------------------------------------------------- exposure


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
        raise ValueError(f"exposure: scene {_scene_name(frame)!r} has no normal (valid, unsaturated) columns")
    laser_e, ambient_e = _electrons(frame)
    # Noise-free levels (peak targets, saturation) come from the speckle-free mean, as in the truth.
    speckled_e, settings = _frozen_speckle(frame, laser_e, frozen_speckle)
    fs = float(sensor.full_scale(settings))

    # One sweep cell per (factor, seed): a re-exposure and every extractor on it.
    tasks = [
        {"key": f"exposure-{k}-{i}", "factor": f, "seed": FIRST_SEED + i}
        for k, f in enumerate(factors)
        for i in range(n_seeds)
    ]
    shared = {"names": list(names), "speckled_e": speckled_e, "ambient_e": ambient_e, "settings": settings}
    results = _run_sweep_cells(tasks, exposure_cell, shared, client)

    out, failures = [], {}
    for k, f in enumerate(factors):
        expected = sensor.expected_counts_from_electrons(f * laser_e, f * ambient_e, settings)
        peaks = _crossing_peaks(frame, expected, normal)
        errors = {name: [] for name in names}
        for i in range(n_seeds):
            cell = results[f"exposure-{k}-{i}"]
            for name in names:
                _count_failure(failures, name, cell["status"][name])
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


def _exposure_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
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
        f"# Exposure sweep: {_scene_name(frame)}\n\n"
        "Laser and ambient radiance were scaled together by `exposure_factor` (as a longer or shorter "
        f"exposure would) and re-exposed (geometry fixed, {_speckle_text(tables)}). "
        "`peak_counts` is the median over the frame's normal-segment columns of the noise-free peak within "
        f"±{PEAK_RADIUS_PX} rows of the true crossing; `saturated_fraction` the share of those columns whose "
        "peak reaches full scale. Errors (extracted row minus nearest valid true crossing, px) and "
        "`valid_rate` are over all truth-valid columns, saturated ones included, pooled over the seeds, so "
        "clipping effects show.\n\n"
        + _markdown_table(rows, EXPOSURE_COLUMNS, {"exposure_factor": 3, "peak_counts": 1})
        + f"\nBrightest surface just not clipping (saturated share of normal columns <= "
        f"{100 * CLIP_TOLERANCE:g} %): {just_text}.\n\n"
        f"Best factor per extractor (least mean |error| among factors with valid_rate >= "
        f"{100 * MIN_VALID_RATE_FOR_BEST:g} %):\n\n{best_lines}\n"
        + _failures_note(tables.get("_failures", {}))
    )


# -------------------------------------------------------------------------------------- entry


_RUNNERS: dict[str, Callable[..., dict]] = {
    "segments": segments_experiment,
    "repeatability": repeatability_experiment,
    "exposure": exposure_experiment,
}
_MARKDOWN: dict[str, Callable[[Frame, Mapping], str]] = {
    "segments": _segments_markdown,
    "repeatability": _repeatability_markdown,
    "exposure": _exposure_markdown,
}
_COLUMNS = {
    "segments": score.SCORE_COLUMNS,
    "segments_heights": HEIGHT_COLUMNS,
    "repeatability": REPEATABILITY_COLUMNS,
    "exposure": EXPOSURE_COLUMNS,
}


def run_experiment_tables(
    name: str, frame: Frame, names: Sequence[str], out_dir: str | Path, **options
) -> dict[str, list[dict[str, Any]]]:
    """Run experiment ``name`` and write its files; returns every table by file stem.

    ``segments`` gives ``segments`` and ``segments_heights``; the others one table named like the
    experiment. ``options`` go to the experiment function (e.g. ``n_seeds``, ``n_columns``).
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    if not isinstance(frame, Frame):
        raise ValueError(
            f"run_experiment: frame must be a bench.pipeline.frames.frame.Frame, got {type(frame).__name__}"
        )
    names = list(names) if not isinstance(names, str) else [names]
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"run_experiment: names must be a non-empty list of extractor names, got {names!r}")
    names = list(dict.fromkeys(names))
    func = _RUNNERS[name]
    accepted = [p for p in inspect.signature(func).parameters if p not in ("frame", "names")]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ValueError(
            f"experiment {name!r}: unknown option(s) {unknown}; accepted: {', '.join(accepted) or 'none'}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tables = func(frame, names, **options)
    for stem, rows in tables.items():
        if stem.startswith("_"):
            continue
        fileio.write_csv_rows(
            out / f"{stem}.csv", _COLUMNS[stem], [{k: r[k] for k in _COLUMNS[stem]} for r in rows]
        )
    fileio.write_text(out / f"{name}.md", _MARKDOWN[name](frame, tables))
    return {stem: rows for stem, rows in tables.items() if not stem.startswith("_")}


def run_experiment(
    name: str, frame: Frame, names: Sequence[str], out_dir: str | Path, **options
) -> list[dict[str, Any]]:
    """Run experiment ``name`` (one of :data:`EXPERIMENTS`) on ``frame``; write its files; return its rows.

    Parameters
    ----------
    name : str
        ``segments``, ``repeatability`` or ``exposure``.
    frame : Frame
        Rendered frame (its radiance maps are re-exposed; geometry is never re-rendered).
    names : list of str
        Extractor registry names.
    out_dir : str or Path
        Folder for ``<name>.csv`` and ``<name>.md`` (plus ``segments_heights.csv``); created if needed.
    **options
        Passed to the experiment: ``repeatability`` takes ``n_seeds`` (50), ``n_columns`` (100),
        ``peaks`` ((220, 100)), ``speckle`` (("fresh", "frozen")); ``exposure`` takes ``factors`` (13
        log-spaced from 0.1 to 10), ``n_seeds`` (2), ``frozen_speckle`` (True).

    Returns
    -------
    list of dict
        The rows of ``<name>.csv`` (for ``segments`` the score rows; the height rows are in
        :func:`run_experiment_tables`'s result and ``segments_heights.csv``).

    Raises
    ------
    ValueError
        Unknown experiment (the message lists :data:`EXPERIMENTS`), bad arguments or options.
    """
    return run_experiment_tables(name, frame, names, out_dir, **options)[name]
