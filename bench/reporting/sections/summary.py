"""The report's opening section: the answer first, the scenes after.

``Summary`` holds, all read from the results folder (nothing is re-run or re-scored here; the
statistics come from :mod:`bench.metrics.robust_stats` through ``scores.csv`` / ``scores.json``):

1. a scene x extractor matrix of inlier rms error (px) with the gross-error counts and the mean
   |error| in mm, per segment (the edge segment where a scene has one), ties marked ``≈`` where the
   paired bootstrap (``scores.json`` ``comparisons``) does not separate an extractor from the best;
2. the time/error Pareto ranked by inlier rms, with the gross-error rate and mm beside each extractor;
3. the extractors over a whole scan (:func:`bench.reporting.sections.scan.scan_comparison`);
4. the textbook chapter's table (``experiments/chapter/chapter.csv`` from ``laserbench experiment
   chapter``) beside the bench's own findings on the same frame, with the two mechanisms that make
   them differ.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench import markdown
from bench.metrics import robust_stats
from bench.pipeline.jobs.suite import DEFAULT_SUITE
from bench.reporting.document import Document, Table, make_figure
from bench.reporting.results import number as _num
from bench.reporting.results import read_csv as _read_csv

__all__ = ["CHAPTER_CSV", "order_scenes", "summary_section"]

#: Where the report looks for the chapter table.
CHAPTER_CSV = Path("experiments") / "chapter" / "chapter.csv"
#: The scene whose frame the chapter describes.
CHAPTER_SCENE = "textbook_profile"


def order_scenes(scenes: Sequence[Any]) -> list[Any]:
    """Scenes in the suite's order (headline scene first), others after by name."""
    rank = {name: i for i, name in enumerate(DEFAULT_SUITE)}
    return sorted(scenes, key=lambda s: (rank.get(s.name, len(rank)), s.name))


def _ties(scene) -> dict[str, dict]:
    comps = scene.provenance.get("comparisons") if isinstance(scene.provenance, dict) else None
    return robust_stats.best_not_significant(scene.scores, comps) if isinstance(comps, list) else {}


def tied_with_best(rows: Sequence[dict], comparisons: Sequence[dict] | None, segment: str) -> set[str]:
    """Extractors of one segment whose mean |error| the paired bootstrap does not tell apart from
    the best one's (95 % interval of the difference holds 0; ``scores.json`` ``comparisons``).

    The best (lowest ``mean_abs_px``) is not in the set; an extractor without a comparison with it
    (none shares a column, or the segment is not compared, e.g. ``edge``) is not either.
    """
    ranked = sorted(
        (_num(r.get("mean_abs_px")), r["extractor"])
        for r in rows
        if r.get("segment") == segment
        and r.get("status") == "ok"
        and math.isfinite(_num(r.get("mean_abs_px")))
    )
    if len(ranked) < 2 or not comparisons:
        return set()
    best = ranked[0][1]
    out = set()
    for c in comparisons:
        if c.get("segment") != segment or best not in (c.get("a"), c.get("b")):
            continue
        other = c["b"] if c["a"] == best else c["a"]
        if not c.get("significant", True):
            out.add(other)
    return out


#: Segments the summary tabulates, in order (``edge`` only where a scene has one).
SUMMARY_SEGMENTS = ("normal", "saturated", "edge")


def summary_segments(scenes: Sequence[Any]) -> list[str]:
    """The segments of :data:`SUMMARY_SEGMENTS` some scene has scores for."""
    present = {
        r["segment"] for s in scenes for r in s.scores if r.get("status") == "ok" and _num(r.get("n")) > 0
    }
    return [seg for seg in SUMMARY_SEGMENTS if seg in present]


def _cell(r: dict, tie: bool) -> str:
    """``inlier rms px (gross count) · mean |error| mm``, ``≈`` for a tie with the best."""
    rms, gross, mm = _num(r.get("inlier_rms_px")), _num(r.get("gross_errors")), _num(r.get("mean_abs_mm"))
    text = "" if math.isnan(rms) else f"{rms:.3f}"
    if math.isfinite(gross):
        text += f" ({gross:.0f})"
    if math.isfinite(mm):
        text += f" · {mm:.3f} mm"
    if tie:
        text += " ≈"
    return text.strip()


def _matrix(doc, scenes: Sequence[Any], segment: str) -> None:
    names = list(dict.fromkeys(n for s in scenes for n in s.extractors))
    header = ["extractor", *(s.name for s in scenes)]
    cells, best = [], set()
    by = {(s.name, r["extractor"]): r for s in scenes for r in s.scores if r["segment"] == segment}
    ties = {
        s.name: tied_with_best([r for r in s.scores], s.provenance.get("comparisons"), segment)
        for s in scenes
    }
    for j, s in enumerate(scenes, start=1):
        values = [
            (_num(by.get((s.name, n), {}).get("inlier_rms_px")), i)
            for i, n in enumerate(names)
            if by.get((s.name, n), {}).get("status") == "ok"
        ]
        values = [(v, i) for v, i in values if math.isfinite(v)]
        if values:
            top = min(v for v, _ in values)
            best |= {(i, j) for v, i in values if v <= top + 1e-12}
    for n in names:
        row = [n]
        for s in scenes:
            r = by.get((s.name, n))
            if r is None:
                row.append("")
            elif r["status"] != "ok":
                row.append(r["status"])
            else:
                row.append(_cell(r, n in ties[s.name]))
        cells.append(row)
    doc.table(Table(header, cells, best=best, numeric=set(range(1, len(header)))))


def _gross_px(scenes: Sequence[Any]) -> float:
    values = {s.provenance.get("gross_error_px") for s in scenes if isinstance(s.provenance, dict)}
    values.discard(None)
    return float(values.pop()) if len(values) == 1 else robust_stats.GROSS_ERROR_PX


def _mm(scene, extractor: str, segment: str = "normal") -> str:
    r = next((r for r in scene.scores if r["extractor"] == extractor and r["segment"] == segment), {})
    v = _num(r.get("mean_abs_mm"))
    return "" if math.isnan(v) else f"{v:.3f}"


def _pareto(doc, scene) -> None:
    from bench.reporting import figures
    from bench.reporting.sections.scene import inlier_pareto_series

    ranking = {seg: robust_stats.pareto_ranking(scene.scores, seg) for seg in ("normal", "saturated")}
    series = inlier_pareto_series(ranking)
    doc.figure_row(
        [
            make_figure(
                "summary-pareto",
                f"{scene.name}: time against inlier rms error",
                figures.pareto(
                    series,
                    ylabel="inlier rms error (px)",
                    title=f"{scene.name}: time against inlier rms (gross errors left out; scores.csv)",
                ),
                "Labels carry each extractor's gross-error rate on the normal columns.",
            )
        ]
    )
    cells = [
        [
            str(i + 1),
            p["extractor"],
            f"{p['inlier_rms_px']:.3f}",
            "" if math.isnan(p["gross_rate"]) else f"{100 * p['gross_rate']:.1f} %",
            _mm(scene, p["extractor"]),
            "" if math.isnan(p["ms_per_frame"]) else f"{p['ms_per_frame']:.2f}",
            "yes" if p["on_front"] else "",
        ]
        for i, p in enumerate(ranking["normal"])
    ]
    doc.table(
        Table(
            [
                "rank",
                "extractor",
                "inlier rms px (normal)",
                "gross-error rate",
                "mean |err| mm (normal)",
                "ms/frame",
                "Pareto front",
            ],
            cells,
            numeric={0, 2, 3, 4, 5},
        )
    )


def _bench_counterparts(results_dir: Path, scenes: Sequence[Any]) -> dict[tuple[str, str], float]:
    """(quantity, extractor) -> the bench's own value for the chapter's quantities it measures:
    the textbook scene's scores (plateau-centred ``cog``) and its frozen-speckle repeatability."""
    out: dict[tuple[str, str], float] = {}
    scene = next((s for s in scenes if s.name == CHAPTER_SCENE), None)
    if scene is not None:
        for r in scene.scores:
            if r["status"] != "ok":
                continue
            if r["segment"] == "normal":
                out[("normal_mean_abs_px", r["extractor"])] = _num(r["mean_abs_px"])
            if r["segment"] == "saturated":
                out[("saturated_mean_abs_px", r["extractor"])] = _num(r["mean_abs_px"])
                out[("saturated_bias_px", r["extractor"])] = _num(r["bias_px"])
    rep = results_dir / "experiments" / CHAPTER_SCENE / "repeatability.csv"
    if rep.is_file():
        for r in _read_csv(rep):
            if r.get("speckle", "frozen") != "frozen":
                continue
            tag = f"peak{_num(r['peak']):.0f}"
            out[(f"repeat_std_px_{tag}", r["extractor"])] = _num(r["std_px"])
            out[(f"repeat_std_mm_{tag}", r["extractor"])] = _num(r["std_mm"])
    return out


#: The two findings, each with its mechanism (the report states both sides).
CHAPTER_FINDINGS = (
    "**Centre of gravity on a clipped plateau.** The chapter's CoG (`cog_window`) centres a fixed "
    "window on the column's first maximum sample. On a clipped apex the maximum is a run of tied "
    "samples, the window sits on its upper end, cuts off the lower flank and the centroid is pulled "
    "up: a one-directional bias several times the normal segment's error, i.e. a height overestimate "
    "at a glossy apex, while the clip-aware Gaussian fit (clipped samples dropped) stays unbiased. The "
    "bench's `cog` centres its window on the plateau's middle: the clipped run is then symmetric "
    "about the window and CoG is unbiased on it too. Both statements hold; they are about different "
    "window placements.",
    "**Repeatability and speckle.** The chapter redraws the multiplicative speckle with every noise "
    "seed (`fresh`); the bench's default freezes it (a stationary part under a stationary laser), "
    "which leaves only shot and read noise and gives several times smaller figures, with the fit "
    "ahead of CoG. Quote `frozen` for repeated measurements of a part that does not move; quote "
    "`fresh` for a scan that moves the part by more than the speckle correlation length (about the "
    "grain size) between profiles, where every profile sees a new pattern.",
)


def _chapter(doc, results_dir: Path, scenes: Sequence[Any]) -> None:
    path = results_dir / CHAPTER_CSV
    doc.heading(3, "The textbook chapter beside the bench")
    for text in CHAPTER_FINDINGS:
        doc.text(text)
    if not path.is_file():
        doc.note(
            f"No {CHAPTER_CSV.as_posix()} (from `laserbench experiment chapter --out "
            f"RESULTS/{CHAPTER_CSV.parent.as_posix()}`): the chapter table is left out."
        )
        return
    try:
        rows = _read_csv(path)
        chapter = {(r["quantity"], r["extractor"]): _num(r["value"]) for r in rows}
        units = {r["quantity"]: r["unit"] for r in rows}
    except (KeyError, OSError, csv.Error) as exc:
        doc.note(f"{CHAPTER_CSV.as_posix()} unreadable ({type(exc).__name__}: {exc}); left out.")
        return
    bench = _bench_counterparts(results_dir, scenes)
    # Side by side: the chapter's CoG with the bench's, the chapter's fit with the bench's.
    pairs = (("chapter", "cog_window"), ("bench", "cog"), ("chapter", "gaussian"), ("bench", "gaussian"))
    source = {"chapter": chapter, "bench": bench}
    header = ["quantity", *(f"{where}: {name}" for where, name in pairs), "unit"]
    cells = []
    for q in dict.fromkeys(q for q, _ in chapter):
        vals = [source[where].get((q, name), math.nan) for where, name in pairs]
        integer = units.get(q) in ("columns", "lines") or q == "range_invalid_px"
        cells.append(
            [q]
            + ["" if math.isnan(v) else (f"{v:.0f}" if integer else f"{v:.3f}") for v in vals]
            + [units.get(q, "")]
        )
    doc.table(Table(header, cells, numeric=set(range(1, len(header) - 1))))
    doc.note(
        "Bench columns: the textbook scene's own scores (`cog` centred on the plateau) and its repeatability "
        "with frozen speckle (experiments/textbook_profile/repeatability.csv); blank where the bench "
        "has no counterpart in this results folder."
    )


def summary_section(doc: Document, scenes: Sequence[Any], results_dir: Path) -> None:
    """Write the Summary section into ``doc``; ``scenes`` (:class:`bench.reporting.results.SceneResults`)
    in report order, headline first."""
    doc.heading(2, "Summary")
    gross = _gross_px(scenes)
    doc.text(
        f"Inlier rms error (px; columns with |error| > {gross:g} px left out) per scene and extractor, with "
        f"the count of those gross errors in brackets (|err| > {gross:g} px), from each scene's "
        "`scores.csv`; the best of each scene is highlighted. A gross error is a wrong line (a glint, "
        "the belt beside a shadow edge), not a poor centre, so it is counted, not averaged in."
    )
    doc.text(
        "Each cell: inlier rms error px (gross errors) · mean |error| in mm through the scene's "
        "calibration (scores.json `calibration` says which). `≈` marks an extractor whose mean |error| "
        "a paired bootstrap over the columns does not tell apart from the segment's best (95 % interval "
        "of the difference holds 0): a tie, however the numbers rank. The edge segment (columns where the "
        "sheet straddles a step) is shown when a scene has one; it is not bootstrapped."
    )
    for segment in summary_segments(scenes):
        doc.heading(3, f"Inlier error: {segment} columns")
        _matrix(doc, [s for s in scenes], segment)
    ties = []
    for s in scenes:
        for segment, t in _ties(s).items():
            lo, hi = t["ci95"]
            ties.append(
                f"{s.name} {segment}: {t['best']} minus {t['runner_up']} in mean |error| "
                f"{t['diff_mean_abs_px']:+.4f} px, 95 % interval [{lo:+.4f}, {hi:+.4f}] px"
            )
    if ties:
        doc.note(
            "Best not significantly better than the runner-up (paired bootstrap over columns, scores.json "
            "`comparisons`): " + "; ".join(ties) + "."
        )
    if scenes:
        doc.heading(3, f"Time against error: {markdown.name(scenes[0].name)}")
        _pareto(doc, scenes[0])
    from bench.reporting.sections.scan import scan_comparison

    doc.heading(3, "Over a whole scan")
    scan_comparison(doc, results_dir)
    _chapter(doc, results_dir, scenes)
    doc.text("The scenes follow, headline scene first.")
