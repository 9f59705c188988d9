"""The scan section: the range images of ``laserbench scan``, their errors against the truth, the
extractors compared over whole scans, the predicted sigma's honesty and the calibration's share.

Reads ``scan/`` and every folder below it holding a scan (``scan/<name>/``, ``scan/<scene>/<name>/``):
``range.png`` + ``range.json``, ``truth_range.exr`` and ``scan_scores.json``; each missing piece
becomes a note, never an error. One scan is one extractor: :func:`scan_comparison` puts the scans of
a scene side by side (mean |error| mm, coverage, cloud-to-mesh, and how honest the predicted sigma
is: ``scan_scores.json`` ``"uncertainty"``), the scan section adds the binned figure of predicted
sigma against measured error and, for a scan measured with a fitted calibration, its error budget
(``"calibration_budget"``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bench import markdown
from bench.reporting import figures
from bench.reporting.document import Document, Table, make_figure, plain
from bench.reporting.results import ReportError, read_json

__all__ = ["SCAN_COLUMNS", "scan_comparison", "scan_dirs", "scan_records", "scan_section"]

#: How deep below ``scan/`` scans are looked for (``scan/<scene>/<extractor>/``).
_SCAN_DEPTH = 2


def _is_scan(folder: Path) -> bool:
    return (folder / "range.png").is_file() or (folder / "scan_scores.json").is_file()


def scan_dirs(results_dir: Path) -> list[Path]:
    """``scan/`` and its sub-folders (two levels) that hold a scan, in path order."""
    root = results_dir / "scan"
    if not root.is_dir():
        return []
    found = [root] if _is_scan(root) else []
    level = [root]
    for _ in range(_SCAN_DEPTH):
        level = sorted(q for p in level for q in p.iterdir() if q.is_dir())
        found += [q for q in level if _is_scan(q)]
    return sorted(found)


def _get(d, *keys):
    for k in keys:
        d = d.get(k) if isinstance(d, dict) else None
    return d


def _f(v) -> float:
    return (
        float(v) if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) else math.nan
    )


def scan_records(results_dir: Path) -> list[dict]:
    """One record per readable ``scan_scores.json`` below ``scan/``: ``label`` (its folder),
    ``scene``, ``extractor``, ``frames``, the figures of :data:`SCAN_COLUMNS` (NaN when absent) and
    ``binned`` (the uncertainty table, possibly empty)."""
    out = []
    for folder in scan_dirs(results_dir):
        path = folder / "scan_scores.json"
        try:
            s = read_json(path) if path.is_file() else None
        except ReportError:
            s = None
        if not isinstance(s, dict):
            continue
        out.append(
            {
                "label": folder.relative_to(results_dir).as_posix(),
                "scene": str(s.get("scene") or "?"),
                "extractor": str(s.get("extractor") or "?"),
                "frames": s.get("frames"),
                "mean_abs_mm": _f(s.get("mean_abs_mm")),
                "rms_mm": _f(s.get("rms_mm")),
                "coverage": _f(s.get("coverage")),
                "cloud_to_mesh_mm": _f(_get(s, "cloud_to_mesh_mm", "mean")),
                "within_2sigma": _f(_get(s, "uncertainty", "within_2sigma")),
                "median_sigma_mm": _f(_get(s, "uncertainty", "median_sigma_mm")),
                "binned": _get(s, "uncertainty", "binned") or [],
                "calibration_budget": s.get("calibration_budget"),
            }
        )
    return out


#: The columns of the whole-scan comparison: (record key, header, best is "low"/"high"/None).
SCAN_COLUMNS = (
    ("mean_abs_mm", "mean |err| mm", "low"),
    ("rms_mm", "rms mm", "low"),
    ("coverage", "coverage", "high"),
    ("cloud_to_mesh_mm", "cloud-to-mesh mean mm", "low"),
    ("within_2sigma", "within 2σ (flat px)", None),
    ("median_sigma_mm", "median σ mm", None),
)


def _tied(records: list[dict]) -> set[int]:
    """Indices of the scans whose mean |error| differs from the best scan's by less than the
    predicted sigma of a single point (the larger median sigma of the two): a difference no one
    measured point resolves is a tie. Without a predicted sigma no tie is claimed."""
    ok = [(r["mean_abs_mm"], i) for i, r in enumerate(records) if math.isfinite(r["mean_abs_mm"])]
    if len(ok) < 2:
        return set()
    top, j = min(ok)
    out = set()
    for v, i in ok:
        if i == j:
            continue
        sigmas = [
            records[k]["median_sigma_mm"] for k in (i, j) if math.isfinite(records[k]["median_sigma_mm"])
        ]
        if sigmas and v - top < max(sigmas):
            out.add(i)
    return out


def scan_comparison(doc: Document, results_dir: Path) -> None:
    """The extractors compared over whole scans: one table per scene, one row per scan."""
    records = scan_records(results_dir)
    if not records:
        doc.note(
            "No scan_scores.json under scan/ (from `laserbench scan SCENE --extractor NAME --out "
            "RESULTS/scan/SCENE/NAME`, one scan per extractor): no whole-scan comparison."
        )
        return
    doc.text(
        "Range-image errors per extractor over whole scans (each scan_scores.json: the rectified range "
        "image against the truth), the cloud's distance to the scene's meshes, and the predicted "
        "uncertainty's honesty: the share of flat pixels whose |error| lies within 2σ (≈ 95 % for a "
        "calibrated model) and the median predicted σ. `≈` marks a mean |error| that differs from the "
        "scene's best by less than one point's predicted σ."
    )
    for scene in dict.fromkeys(r["scene"] for r in records):
        group = [r for r in records if r["scene"] == scene]
        ties = _tied(group)
        best = set()
        for j, (key, _, direction) in enumerate(SCAN_COLUMNS, start=2):
            vals = [(r[key], i) for i, r in enumerate(group) if math.isfinite(r[key])]
            if direction and len(vals) > 1:
                top = (min if direction == "low" else max)(v for v, _ in vals)
                best |= {(i, j) for v, i in vals if abs(v - top) <= 1e-12 * max(abs(top), 1.0)}
        cells = []
        for i, r in enumerate(group):
            row = [r["extractor"], r["label"]]
            for key, _, _ in SCAN_COLUMNS:
                v = r[key]
                text = (
                    ""
                    if math.isnan(v)
                    else (f"{100 * v:.1f} %" if key in ("coverage", "within_2sigma") else f"{v:.4f}")
                )
                if key == "mean_abs_mm" and i in ties:
                    text += " ≈"
                row.append(text)
            cells.append(row)
        doc.text(f"Scene {markdown.name(scene)}:")
        doc.table(
            Table(
                ["extractor", "scan folder", *(h for _, h, _ in SCAN_COLUMNS)],
                cells,
                best=best,
                numeric=set(range(2, 2 + len(SCAN_COLUMNS))),
            )
        )


def _sigma_figure(doc: Document, records: list[dict]) -> None:
    """Predicted sigma against measured error per scene (binned), one line per extractor."""
    items = []
    for scene in dict.fromkeys(r["scene"] for r in records):
        series = {
            r["extractor"] if r["extractor"] != "?" else r["label"]: r["binned"]
            for r in records
            if r["scene"] == scene and r["binned"]
        }
        if not series:
            continue
        items.append(
            make_figure(
                f"scan-{scene}-sigma",
                f"{scene}: predicted sigma against measured error",
                figures.sigma_calibration(
                    series, title=f"{scene}: predicted σ against measured |error| (flat pixels, binned)"
                ),
                "Bins of equal count by predicted σ (scan_scores.json `uncertainty.binned`); on the "
                "dashed line the model is calibrated, above it optimistic.",
            )
        )
    if items:
        doc.figure_row(items)
    else:
        doc.note(
            "No scan_scores.json with an `uncertainty` table: the figure of predicted σ against "
            "measured error is left out."
        )


def _budget_table(doc: Document, label: str, b: dict) -> None:
    """The calibration error budget of one scan measured with a fitted calibration."""

    def fmt(v):
        return "" if not isinstance(v, int | float) else f"{v:+.4f}" if v < 0 else f"{v:.4f}"

    rows = [
        [
            "fitted calibration",
            *(fmt(_get(b, "fitted", k)) for k in ("mean_abs_mm", "p95_abs_mm", "bias_mm")),
        ],
        ["true calibration", *(fmt(_get(b, "true", k)) for k in ("mean_abs_mm", "p95_abs_mm", "bias_mm"))],
        [
            "difference (calibration's share)",
            fmt(_get(b, "difference", "mean_abs_mm")),
            fmt(_get(b, "difference", "p95_abs_mm")),
            "",
        ],
    ]
    diff = _get(b, "difference", "mean_abs_mm")
    doc.text(
        f"{markdown.name(label)}: measured with a fitted calibration. The same frames' measured rows "
        "through the fitted and through the scene's true map, each against the truth "
        f"({b.get('pixels', 0)} native pixels, step edges left out): the fitted calibration adds "
        f"{fmt(diff) or '?'} mm to the mean |error|"
        + (
            f" (the maps differ by {b['map_rms_mm']:.4f} mm rms)."
            if isinstance(b.get("map_rms_mm"), int | float)
            else "."
        )
    )
    doc.table(Table(["heights through", "mean |err| mm", "p95 |err| mm", "bias mm"], rows, numeric={1, 2, 3}))


def scan_section(doc: Document, results_dir: Path) -> None:
    from bench.metrics.rangeimage import RangeImage, read_heights_exr

    doc.heading(2, "Scan: range images")
    doc.text(
        "Holes, pixel by pixel against the truth range image: a *true hole* is a pixel where the truth "
        "has no surface point (laser shadow, camera occlusion, no target); a *false hole* is a pixel "
        "where the truth has a surface point but the extractor reported no height; a *filled hole* is a "
        "pixel where the truth has none but the extractor reported a height anyway."
    )
    dirs = scan_dirs(results_dir)
    if not dirs:
        doc.note(
            "No scan output in this results folder (expected scan/range.png + range.json + truth_range.exr "
            "from `laserbench scan SCENE --out RESULTS/scan`): range image and error map left out."
        )
        return
    doc.text("The extractors over whole scans are compared in the summary (Over a whole scan).")
    records = scan_records(results_dir)
    doc.heading(3, "Predicted uncertainty against measured error")
    _sigma_figure(doc, records)
    for r in records:
        if isinstance(r["calibration_budget"], dict):
            doc.heading(3, f"Calibration error budget: {markdown.name(r['label'])}")
            _budget_table(doc, r["label"], r["calibration_budget"])
    for folder in dirs:
        label = folder.relative_to(results_dir).as_posix()
        if not (folder / "range.png").is_file():
            continue  # scores only: in the tables above
        doc.heading(3, f"Range image: {markdown.name(label)}")
        try:
            ri = RangeImage.read_png(folder / "range.png", folder / "range.json")
        except (ValueError, OSError) as exc:
            doc.note(f"{markdown.name(label)}: range image unreadable ({exc}); left out.")
            continue
        heights = ri.heights_mm
        x, y = ri.x_mm, ri.y_mm
        rx, ry = ri.resolution_x, ri.resolution_y
        extent = (x[0] - rx / 2, x[-1] + rx / 2, y[-1] + ry / 2, y[0] - ry / 2)
        what = f"{ri.meta.get('scene', label)}, {ri.meta.get('extractor', '?')}, {ri.shape[0]} frames"
        items = [
            make_figure(
                f"{label}-range",
                f"{label}: range image",
                figures.image_map(
                    heights, cmap="gray", label="height (mm)", title=f"Range image ({what})", extent=extent
                ),
            )
        ]
        truth_path = folder / "truth_range.exr"
        if truth_path.is_file():
            truth = read_heights_exr(truth_path).astype(np.float64)
            if truth.shape == heights.shape:
                m_ok, t_ok = np.isfinite(heights), np.isfinite(truth)
                items.append(
                    make_figure(
                        f"{label}-range-error",
                        f"{label}: error map",
                        figures.image_map(
                            heights - truth,
                            cmap="RdBu_r",
                            label="measured - true height (mm)",
                            title=f"Error against truth_range.exr ({what})",
                            extent=extent,
                            symmetric=True,
                            overlays={
                                "false hole": (t_ok & ~m_ok, "#e377c2"),
                                "filled hole": (~t_ok & m_ok, "#ffd700"),
                            },
                        ),
                        "Black: invalid in both; magenta: truth valid, no measurement; yellow: measured "
                        "where the truth has no surface.",
                    )
                )
            else:
                doc.note(
                    f"{markdown.name(label)}: truth_range.exr is {truth.shape}, "
                    f"range.png {heights.shape}: no error map."
                )
        else:
            doc.note(f"{markdown.name(label)}: no truth_range.exr beside range.png: error map left out.")
        doc.figure_row(items)
        scores_path = folder / "scan_scores.json"
        try:
            s = read_json(scores_path) if scores_path.is_file() else None
        except ReportError as exc:
            doc.note(f"{exc}: scan scores left out.")
            s = None
        if isinstance(s, dict):
            keys = (
                "mean_abs_mm",
                "bias_mm",
                "rms_mm",
                "coverage",
                "false_holes",
                "filled_holes",
                "true_holes",
            )
            doc.table(Table(["metric", "value"], [[k, plain(s.get(k))] for k in keys if k in s], numeric={1}))
