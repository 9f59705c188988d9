"""One scene's section of the comparison report: its score table, camera view, cross-sections,
per-column error, reconstructed profile, per-segment bars and (without ``perf.json``) the
time/error Pareto plot from ``scores.csv``.

Every curve is drawn from the files ``laserbench run`` wrote (``frame.png``, ``truth.csv``,
``calibration.json``, ``scores.csv``, ``rows.csv``); missing data stays missing, never interpolated.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from bench import markdown
from bench.metrics.derived import column_errors, true_top_heights
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable
from bench.reporting import figures
from bench.reporting.document import Document, Table, make_figure
from bench.reporting.results import ColumnLine, SceneResults
from bench.reporting.sections.score_table import score_table

__all__ = [
    "PEAK_RADIUS_PX",
    "SECTION_HALF_WINDOW",
    "UNCLIPPED_SHARE",
    "inlier_pareto_series",
    "pick_sections",
    "profile_data",
    "scene_section",
]

#: Rows shown either side of the true row in the cross-sections, px.
SECTION_HALF_WINDOW = 15
#: Rows either side of the true row searched for a column's peak, px.
PEAK_RADIUS_PX = 3
#: A "full Gaussian" column peaks below this share of full scale.
UNCLIPPED_SHARE = 0.9


def profile_data(
    truth: TruthTable, calibration: Calibration, lines: Mapping[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """The single-frame profile: true and measured heights per column, gaps as NaN.

    Parameters
    ----------
    truth : TruthTable
    calibration : Calibration
        Image -> laser plane; measured height = ``calibration.height_mm(col, row)``.
    lines : dict of name -> (W,) float64 rows
        NaN where an extractor reports no line.

    Returns
    -------
    dict
        ``col`` (W,) float64 column index; ``truth`` (W,) mm; one (W,) mm array per line. Every
        NaN of the inputs stays NaN: nothing is interpolated across a gap.
    """
    cols = np.arange(truth.width, dtype=np.float64)
    out = {"col": cols, "truth": true_top_heights(truth)}
    for name, rows in lines.items():
        r = np.asarray(rows, dtype=np.float64)
        out[name] = np.where(
            np.isfinite(r), np.asarray(calibration.height_mm(cols, r), dtype=np.float64), np.nan
        )
    return out


def pick_sections(image: np.ndarray, truth: TruthTable, full_scale: float) -> dict[str, int | None]:
    """Columns for the two cross-sections.

    ``normal``: among normal columns with one valid crossing, the one with the highest peak still
    below ``UNCLIPPED_SHARE`` of full scale (a tall, complete Gaussian). ``saturated``: among
    saturated columns with one valid crossing, the one with the most clipped pixels near the
    true row (the widest plateau). None when the scene has no such column.

    Returns
    -------
    dict with keys ``normal`` and ``saturated`` -> column index or None
    """
    img = np.asarray(image, dtype=np.float64)
    h = img.shape[0]
    true_rows, _ = truth.valid_crossings()
    single = np.isfinite(true_rows).sum(axis=1) == 1
    centre = np.rint(np.nan_to_num(true_rows[:, 0], nan=-1e9))
    segments = truth.column_segments()
    cols = np.arange(truth.width)

    def window(radius: int) -> tuple[np.ndarray, np.ndarray]:
        rows = centre[:, None] + np.arange(-radius, radius + 1)
        inside = (rows >= 0) & (rows < h)
        values = np.where(inside, img[np.where(inside, rows, 0).astype(np.intp), cols[:, None]], -np.inf)
        return values, inside

    peaks = window(PEAK_RADIUS_PX)[0].max(axis=1)
    values, inside = window(SECTION_HALF_WINDOW)
    clipped = ((values >= full_scale) & inside).sum(axis=1)
    out: dict[str, int | None] = {"normal": None, "saturated": None}
    normal = single & (segments == "normal")
    if normal.any():
        tall = normal & (peaks < UNCLIPPED_SHARE * full_scale)
        pool = tall if tall.any() else normal
        out["normal"] = int(np.argmax(np.where(pool, peaks, -np.inf)))
    saturated = single & (segments == "saturated")
    if saturated.any():
        # Most clipped pixels first, then the higher peak.
        rank = np.where(saturated, clipped * (full_scale + 1.0) + peaks, -np.inf)
        out["saturated"] = int(np.argmax(rank))
    return out


def _segment_table(scene: SceneResults) -> Table:
    masks = scene.truth.segment_masks()
    spans = {name: figures.segment_spans(scene.truth.column_segments(), name) for name in masks}
    cells = [
        [
            name,
            str(int(masks[name].sum())),
            ", ".join(f"{a + 0.5:.0f}-{b - 0.5:.0f}" for a, b in spans[name]) or "none",
        ]
        for name in masks
    ]
    return Table(["segment", "columns", "column runs"], cells, numeric={1})


def _status_reasons(doc: Document, scene: SceneResults) -> None:
    """Why each extractor that is not ``ok`` is not (from ``scores.json``'s outcomes)."""
    outcomes = scene.provenance.get("outcomes") or {}
    bad = [(n, o) for n, o in outcomes.items() if isinstance(o, dict) and o.get("status") != "ok"]
    if bad:
        doc.text("Extractors that did not finish, with the reason (signal, exception, limit hit):")
        doc.table(
            Table(
                ["extractor", "status", "reason"],
                [[n, str(o.get("status")), str(o.get("message") or "")] for n, o in bad],
            )
        )


def scene_section(
    doc: Document, scene: SceneResults, lines: Mapping[str, ColumnLine], pareto_here: bool
) -> None:
    name = scene.name
    truth = scene.truth
    segments = truth.column_segments()
    spans = {s: figures.segment_spans(segments, s) for s in ("saturated", "shadowed")}
    fs = scene.full_scale
    doc.heading(2, f"Scene {markdown.name(name)}")
    doc.heading(3, "Scores per segment")
    doc.text(
        "Per-segment scores from `scores.csv` (errors: extracted row minus the nearest valid true crossing). "
        "The best value of each column within a segment is highlighted: lowest for errors, time and "
        "false detections, smallest magnitude for biases, highest valid rate. `≈` marks a best mean "
        "|error| that a paired bootstrap over the columns does not tell apart from the runner-up's "
        "(95 % interval of the difference holds 0; scores.json `comparisons`)."
    )
    doc.table(score_table(scene.scores, scene.provenance))
    doc.table(_segment_table(scene))
    _status_reasons(doc, scene)

    doc.heading(3, "Camera view")
    doc.figure_row(
        make_figure(
            f"{name}-camera{'-inverted' if inv else ''}",
            f"{name}: frame{' (inverted)' if inv else ''}",
            figures.camera_view(scene.image, spans, full_scale=fs, inverted=inv, title=f"{name}: frame.png"),
            "Saturated columns tinted orange, shadowed (laser shadow or camera occlusion) grey.",
        )
        for inv in (False, True)
    )

    doc.heading(3, "Cross-sections")
    picks = pick_sections(scene.image, truth, fs)
    true_rows, _ = truth.valid_crossings()
    items = []
    for kind, col in picks.items():
        if col is None:
            doc.note(
                f"No {kind} column with a single valid crossing in {markdown.name(name)}: "
                "that cross-section is left out."
            )
            continue
        tr = true_rows[col][np.isfinite(true_rows[col])]
        centre = int(round(float(tr[0])))
        items.append(
            make_figure(
                f"{name}-section-{kind}",
                f"{name}: {kind} column {col}",
                figures.cross_section(
                    scene.image[:, col],
                    true_rows=tr.tolist(),
                    full_scale=fs,
                    window=(centre - SECTION_HALF_WINDOW, centre + SECTION_HALF_WINDOW + 1),
                    title=f"{name}: {kind} column {col} (true row {tr[0]:.2f})",
                ),
            )
        )
    doc.figure_row(items)

    ok = {n: ln.rows for n, ln in lines.items() if ln.status == "ok"}
    failed = [f"{n} ({ln.status}: {ln.message})" for n, ln in lines.items() if ln.status != "ok"]
    if failed:
        doc.note("Left out of the per-column figures (no line on the re-run): " + "; ".join(failed) + ".")
    cols = np.arange(truth.width, dtype=np.float64)
    doc.heading(3, "Per-column error")
    if ok:
        errors = {n: column_errors(truth, r) for n, r in ok.items()}
        finite = np.concatenate([np.abs(e[np.isfinite(e)]) for e in errors.values()] + [np.zeros(1)])
        lim = max(float(np.percentile(finite, 99.5)) * 1.15, 0.1)
        doc.figure_row(
            [
                make_figure(
                    f"{name}-column-error",
                    f"{name}: per-column error",
                    figures.line_plot(
                        {n: (cols, e) for n, e in errors.items()},
                        xlabel="column (px)",
                        ylabel="extracted - true row (px)",
                        title=f"{name}: error per column (gaps: no line or no valid truth)",
                        spans=spans,
                        ylim=(-lim, lim),
                        facet_cols=3,
                    ),
                )
            ]
        )
        doc.heading(3, "Reconstructed profile")
        prof = profile_data(truth, scene.calibration, ok)
        doc.figure_row(
            [
                make_figure(
                    f"{name}-profile",
                    f"{name}: single-frame profile",
                    figures.line_plot(
                        {n: (cols, prof[n]) for n in ok},
                        xlabel="column (px)",
                        ylabel="height (mm)",
                        title=f"{name}: heights via calibration.json against the truth (gaps left blank)",
                        reference=("truth", cols, prof["truth"]),
                        spans=spans,
                    ),
                    "Missing data stays missing: shadowed or undetected columns break the line.",
                )
            ]
        )
    else:
        doc.note(
            f"No extractor produced a line on {markdown.name(name)}'s frame.png: per-column figures left out."
        )

    names = scene.extractors
    by = {(r["extractor"], r["segment"]): r for r in scene.scores}
    doc.heading(3, "Error and detection by segment")

    def metric(n: str, segment: str, key: str) -> float:
        return by.get((n, segment), {}).get(key, math.nan)

    doc.figure_row(
        [
            make_figure(
                f"{name}-segment-rms",
                f"{name}: rms error by segment",
                figures.grouped_bars(
                    names,
                    {s: [metric(n, s, "rms_px") for n in names] for s in ("normal", "saturated")},
                    ylabel="rms error (px)",
                    title=f"{name}: rms error by segment (scores.csv)",
                ),
            ),
            make_figure(
                f"{name}-segment-detection",
                f"{name}: detection by segment",
                figures.grouped_bars(
                    names,
                    {
                        "valid rate, normal": [metric(n, "normal", "valid_rate") for n in names],
                        "valid rate, saturated": [metric(n, "saturated", "valid_rate") for n in names],
                        "false detections, shadowed": [
                            metric(n, "shadowed", "false_detect_rate") for n in names
                        ],
                    },
                    ylabel="share of the segment's columns",
                    title=f"{name}: columns reported, by segment (scores.csv)",
                ),
                "Valid rate: truth-valid columns with a line; false detections: shadowed columns with one.",
            ),
        ]
    )
    if pareto_here:
        doc.heading(3, "Time against error")
        doc.note(
            "No perf/perf.json (from `laserbench perf`): Pareto plot from the main job's timings "
            "(`ms_per_frame`) and inlier rms errors (gross errors left out, their rate in the labels); "
            "no Cramér-Rao line."
        )
        doc.figure_row([make_figure(f"{name}-pareto", f"{name}: time against error", _scores_pareto(scene))])


def inlier_pareto_series(ranking: Mapping[str, list[dict]]) -> dict[str, list[tuple[str, float, float]]]:
    """Points of :func:`bench.reporting.figures.pareto` from
    :func:`bench.metrics.robust_stats.pareto_ranking` per segment: ``"<segment> columns"`` ->
    (label with the gross-error rate, ms per frame, inlier rms px)."""
    return {
        f"{segment} columns": [
            (f"{p['extractor']} ({100 * p['gross_rate']:.1f} % gross)", p["ms_per_frame"], p["inlier_rms_px"])
            for p in points
        ]
        for segment, points in ranking.items()
    }


def _scores_pareto(scene: SceneResults):
    from bench.metrics.robust_stats import pareto_ranking

    ranking = {segment: pareto_ranking(scene.scores, segment) for segment in ("normal", "saturated")}
    return figures.pareto(
        inlier_pareto_series(ranking),
        ylabel="inlier rms error (px)",
        title=f"{scene.name}: time against inlier rms error (scores.csv)",
    )
