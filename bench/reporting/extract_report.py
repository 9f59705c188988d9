"""Report of ``laserbench extract``: ``report.html`` (self-contained) and ``report.md`` + figures.

For each shown image (all of them up to :data:`MAX_IMAGES`, else the first, middle and last): the
frame with every extractor's line drawn over it, the per-column agreement (each extractor's row
minus the median row of all extractors, px) and, when a truth was given, the per-column error
against it (the scorer's rule: extracted row minus the nearest valid true crossing). Tables:
detection per extractor, pairwise agreement, scores (with truth) and every non-``ok`` status with
its reason. Built from the in-memory :class:`bench.pipeline.jobs.extract.ExtractResult`.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from bench import markdown
from bench.metrics.derived import column_errors
from bench.reporting import figures
from bench.reporting.document import Document, Table, make_figure, write_pages
from bench.reporting.sections.score_table import score_table

#: Up to this many images every image is drawn; beyond it the first, middle and last.
MAX_IMAGES = 4


def _shown(images: list) -> list:
    if len(images) <= MAX_IMAGES:
        return list(images)
    return [images[0], images[len(images) // 2], images[-1]]


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if v != v else f"{v:.3f}"
    return str(v)


def _frame_with_lines(image, lines: dict, clipped: np.ndarray):
    level = image.full_scale or float(np.max(image.frame)) or 1.0
    spans = {"saturated": figures.segment_spans(np.where(clipped, "saturated", ""), "saturated")}
    fig = figures.camera_view(
        image.frame, spans, full_scale=level, title=f"{image.label} with the extracted lines"
    )
    ax = fig.axes[0]
    cols = np.arange(image.frame.shape[1])
    for i, (name, line) in enumerate(lines.items()):
        if line is not None:
            ax.plot(cols, line.rows, lw=0.8, color=f"C{i % 10}", label=name)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.8)
    return fig


def _agreement_plot(image, lines: dict):
    ok = {n: np.asarray(line.rows, dtype=np.float64) for n, line in lines.items() if line is not None}
    if len(ok) < 2:
        return None
    stack = np.vstack(list(ok.values()))
    with warnings.catch_warnings():  # all-NaN columns give NaN, which is what we want
        warnings.simplefilter("ignore", RuntimeWarning)
        median = np.nanmedian(stack, axis=0)
    cols = np.arange(stack.shape[1], dtype=np.float64)
    return figures.line_plot(
        {n: (cols, r - median) for n, r in ok.items()},
        xlabel="column (px)",
        ylabel="row - median of extractors (px)",
        title=f"{image.label}: per-column agreement",
    )


def _error_plot(image, lines: dict, truth):
    series = {
        n: (np.arange(truth.width, dtype=np.float64), column_errors(truth, line.rows))
        for n, line in lines.items()
        if line is not None
    }
    if not series:
        return None
    segments = truth.column_segments()
    spans = {s: figures.segment_spans(segments, s) for s in ("saturated", "shadowed")}
    return figures.line_plot(
        series,
        xlabel="column (px)",
        ylabel="extracted - true row (px)",
        title=f"{image.label}: error against the truth",
        spans=spans,
    )


def write_extract_report(out: Path, result, *, truth=None, inputs: dict | None = None) -> list[Path]:
    """Write ``out/report.html``, ``out/report.md`` and ``out/figures/*.png``; returns the two reports."""
    doc = Document()
    doc.text(
        f"`laserbench extract` on {len(result.images)} image(s) with {len(result.names)} extractor(s): "
        f"{', '.join(markdown.name(n) for n in result.names)}. Rows have pixel centres at integers; "
        "a column without a line stays "
        "empty, never interpolated. Clipped columns: at least 2 pixels at the full-scale level "
        "(found from the image itself)."
    )
    if inputs:
        doc.table(Table(["input", "value"], [[k, _fmt(v)] for k, v in inputs.items()]))
    doc.heading(2, "Detection")
    doc.text(
        "Detection rate: share of the image's columns in which the extractor reports a line "
        "(it says nothing about whether the line is right: see the agreement, or the scores with a truth)."
    )
    cols = [
        "image",
        "extractor",
        "status",
        "detected",
        "columns",
        "detection_rate",
        "clipped_columns",
        "ms_per_frame",
    ]
    doc.table(
        Table(
            cols,
            [[_fmt(r[c]) for c in cols] for r in result.detection],
            numeric={3, 4, 5, 6, 7},
        )
    )
    bad = [
        (label, name, o)
        for label, by in result.outcomes.items()
        for name, o in by.items()
        if o["status"] != "ok"
    ]
    if bad:
        doc.heading(2, "Extractors that did not finish")
        doc.text(
            "Every status other than `ok` with its reason (signal, exception, limit hit); the worker's "
            "output is in the `.log` files beside this report."
        )
        doc.table(
            Table(
                ["image", "extractor", "status", "reason"],
                [[a, b, o["status"], o["message"]] for a, b, o in bad],
            )
        )
    if result.agreement:
        doc.heading(2, "Pairwise agreement")
        doc.text("Median |row_a - row_b| over the columns both extractors report (px).")
        acols = ["image", "extractor_a", "extractor_b", "columns_both", "median_abs_drow_px"]
        doc.table(Table(acols, [[_fmt(r[c]) for c in acols] for r in result.agreement], numeric={3, 4}))
    if result.scores:
        doc.heading(2, "Scores against the truth")
        doc.text(
            "As `laserbench run` scores a frame (`scores.csv`): error = extracted row minus the nearest "
            "valid true crossing, per segment of the truth's columns."
        )
        doc.table(score_table(result.scores))
    for image in _shown(result.images):
        lines = result.lines[image.label]
        doc.heading(2, f"Image {markdown.name(image.label)}")
        items = [
            make_figure(
                f"extract-{image.label}-lines",
                f"{image.label}: frame and lines",
                _frame_with_lines(image, lines, result.clipped[image.label]),
                "Clipped columns tinted orange.",
            )
        ]
        agreement = _agreement_plot(image, lines)
        if agreement is not None:
            items.append(
                make_figure(f"extract-{image.label}-agreement", f"{image.label}: agreement", agreement)
            )
        if truth is not None:
            errors = _error_plot(image, lines, truth)
            if errors is not None:
                items.append(make_figure(f"extract-{image.label}-errors", f"{image.label}: errors", errors))
        doc.figure_row(items)
    if len(result.images) > len(_shown(result.images)):
        doc.note(f"{len(result.images)} images: only the first, middle and last are drawn.")
    if result.range_image is not None:
        ri = result.range_image
        doc.heading(2, "Range image")
        doc.text(
            f"The heights of {result.names[0]} stacked frame after frame ({ri.shape[0]} frames, "
            f"{ri.resolution_y:g} mm apart); black: no height (the extractor reported no line, or the "
            "height is outside the range image's span)."
        )
        doc.figure_row(
            [
                make_figure(
                    "extract-range",
                    "range image",
                    figures.image_map(ri.heights_mm, cmap="gray", label="height (mm)", title="Range image"),
                )
            ]
        )
    for note in result.notes:
        doc.note(note)
    doc.note(_sigma_note(inputs or {}))

    return write_pages(out, doc, "laserbench extract")


def _sigma_note(inputs: dict) -> str:
    """What ``profiles.csv``'s ``sigma_mm`` holds, and what it cannot claim."""
    if not inputs.get("calibration"):
        return (
            "No --calibration: profiles.csv has no heights and no sigma_mm (a height uncertainty "
            "needs the image -> mm map)."
        )
    return (
        "profiles.csv `sigma_mm`: the predicted 1-sigma height uncertainty from each column's own "
        "background noise (additive-noise Cramér-Rao bound times the extractor's efficiency, over the "
        "calibration's sensitivity). No sensor is known here, so the line's shot noise and speckle are "
        "left out: a lower bound, optimistic for bright lines. Empty where no model holds (a clipped "
        "line, a second line in the column, no background noise measured, an extractor without a "
        "measured efficiency)."
    )
