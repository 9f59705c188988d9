"""The scan section: the range image of ``laserbench scan`` and its error map against the truth.

Reads ``scan/`` (or every ``scan/<name>/``): ``range.png`` + ``range.json``, ``truth_range.exr``
and ``scan_scores.json``; each missing piece becomes a note, never an error.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench import markdown
from bench.reporting import figures
from bench.reporting.document import Document, Table, make_figure, plain
from bench.reporting.results import ReportError, read_json

__all__ = ["scan_dirs", "scan_section"]


def scan_dirs(results_dir: Path) -> list[Path]:
    root = results_dir / "scan"
    if not root.is_dir():
        return []
    if (root / "range.png").is_file():
        return [root]
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / "range.png").is_file())


def scan_section(doc: Document, results_dir: Path) -> None:
    from bench.metrics.rangeimage import RangeImage, read_heights_exr

    doc.heading(2, "Scan: range image")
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
    for folder in dirs:
        label = folder.relative_to(results_dir).as_posix()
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
