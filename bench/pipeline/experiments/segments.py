"""The ``segments`` experiment: the suite's per-segment scores on one frame, plus true vs measured
heights at the two highest objects' tops.

Writes ``segments.csv`` (columns :data:`bench.metrics.score.SCORE_COLUMNS`),
``segments_heights.csv`` (columns :data:`HEIGHT_COLUMNS`) and ``segments.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.metrics import score
from bench.pipeline.experiments.cells import lines_of, markdown_table, scene_name, top_heights
from bench.pipeline.frames.frame import Frame
from bench.pipeline.isolation.runner import ExtractorRunner
from bench.pipeline.jobs.suite import extract_and_time

__all__ = ["HEIGHT_COLUMNS", "OBJECT_HEIGHT_MM", "TOP_HALF_WINDOW", "find_objects", "segments_experiment"]

HEIGHT_COLUMNS = ("extractor", "feature", "col", "true_height_mm", "measured_height_mm", "error_mm")
#: A column belongs to an object when its true height exceeds this, mm.
OBJECT_HEIGHT_MM = 5.0
#: Half-width of the column window averaged around an object's top, columns.
TOP_HALF_WINDOW = 2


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
    top = top_heights(frame)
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
    top = top_heights(frame)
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
            lines = lines_of(outcome)
            scores += score.score_line(
                frame.truth,
                lines,
                frame.calibration,
                scene=scene_name(frame),
                extractor=name,
                status=outcome.status,
                ms_per_frame=ms,
            )
            heights += _height_rows(frame, name, lines, features)
    return {"segments": scores, "segments_heights": heights}


def segments_markdown(frame: Frame, tables: Mapping[str, list[dict]]) -> str:
    heights = tables["segments_heights"]
    features = sorted({(r["feature"], r["col"]) for r in heights}, key=lambda f: (f[1], f[0]))
    where = ", ".join(f"{f} at column {c}" for f, c in features if not f.endswith(f"_pm{TOP_HALF_WINDOW}"))
    return (
        f"# Segments: {scene_name(frame)}\n\n"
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
        + markdown_table(heights, HEIGHT_COLUMNS, {"col": 0})
    )
