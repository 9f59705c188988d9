"""The textbook chapter's experiments, run with the chapter's own methods (``experiment chapter``).

The bench was built from a textbook chapter on laser triangulation. Its algorithms and protocols
differ from the bench's better-behaved variants in two places, and both change a finding:

* its centre of gravity places a fixed window on the column's first maximum sample
  (``cog_window``), which a clipped plateau biases one way; the bench's ``cog`` centres on the
  plateau and is unbiased there;
* its repeatability redraws the speckle with every noise seed (``fresh``); the bench's default
  freezes it (a stationary part), which gives ~4-6x smaller figures and ranks the fit ahead of CoG.

:func:`run_chapter` measures every quantity the chapter reports, with ``cog_window`` and the
clip-aware Gaussian fit, on the analytic ``textbook_profile`` frame and on an analytic 200-line
textbook scan (:func:`textbook_scan`), and writes ``chapter.csv`` (:data:`CHAPTER_COLUMNS`, one row
per quantity and extractor, quantities :data:`QUANTITIES`), ``chapter.md`` and the scans' range
images (``scan/<extractor>/range.png`` + ``range.json``, ``truth_range.exr``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio
from bench.metrics import derived, score
from bench.metrics.range_scores import top_height
from bench.metrics.rangeimage import RangeImage
from bench.model import sensor
from bench.pipeline.experiments.cells import lines_of
from bench.pipeline.experiments.repeatability import repeatability_experiment
from bench.pipeline.frames.frame import Frame, analytic_frame

__all__ = [
    "CHAPTER_COLUMNS",
    "CHAPTER_EXTRACTORS",
    "QUANTITIES",
    "ScanLines",
    "chapter_markdown",
    "ridge_top",
    "run_chapter",
    "textbook_scan",
]

#: The chapter's methods: its centre of gravity and the clip-aware Gaussian fit.
CHAPTER_EXTRACTORS = ("gaussian", "cog_window")
CHAPTER_COLUMNS = ("quantity", "extractor", "value", "unit")
#: Quantity -> (unit, what it is). The names are the chapter table's, fixed.
QUANTITIES = {
    "normal_mean_abs_px": ("px", "mean |row error| over the normal (valid, unclipped) columns"),
    "saturated_mean_abs_px": ("px", "mean |row error| over the 49 clipped apex columns"),
    "saturated_bias_px": ("px", "mean signed row error over the clipped columns (negative = too high)"),
    "apex_height_error_mm": ("mm", "height from the extracted row at the prism apex column minus truth"),
    "shadow_columns": ("columns", "columns in the laser shadow (truth)"),
    "shadow_flagged": ("columns", "shadowed columns the extractor reports no line in"),
    "repeat_std_px_peak220": ("px", "row std over 50 seeds, fresh speckle, peak 220 counts"),
    "repeat_std_mm_peak220": ("mm", "height std over 50 seeds, fresh speckle, peak 220 counts"),
    "repeat_std_px_peak100": ("px", "row std over 50 seeds, fresh speckle, peak 100 counts"),
    "repeat_std_mm_peak100": ("mm", "height std over 50 seeds, fresh speckle, peak 100 counts"),
    "range_rows": ("lines", "scan lines (rows) of the range image"),
    "range_cols": ("columns", "columns of the range image"),
    "range_invalid_px": ("px", "range-image pixels without a measurement (raw 0)"),
    "range_peak_mm": ("mm", "highest valid height in the range image"),
    "prism_top_mm": ("mm", "prism top read from the range image (highest median along the ridge)"),
    "bump_top_mm": ("mm", "bump top read from the range image (highest 5x5 median)"),
    "apex_raw_mm": ("mm", "raw uint16 at the prism apex read back from range.png, x resolution_z + offset_z"),
}

#: The textbook scan: lines (frames) and their spacing along the belt, mm (= the column pitch, so
#: the range image has square pixels and the spherical bump is a round spot).
SCAN_LINES = 200
LINE_STEP_MM = 1.25
#: Scan lines (half-open) on which the prism stands: 100 of the 200.
PRISM_LINES = (50, 150)
#: Line of the prism apex read back as ``apex_raw_mm`` (the middle of the prism's lines).
APEX_LINE = 99
#: Centre line of the spherical bump (the scan's middle, between lines 99 and 100).
BUMP_CENTRE_LINE = 99.5
#: Range image quantisation: mm per raw count and the height of raw 0, mm.
RESOLUTION_Z_MM = 0.01
OFFSET_Z_MM = -10.0
#: Truth heights above this belong to an object, mm (as in bench.pipeline.jobs.scan).
OBJECT_MIN_HEIGHT_MM = 1.0
#: Seeds of the scan lines start here (line i: SCAN_SEED + i); speckle is fresh on every line,
#: as the moving part sees a new pattern in every profile.
SCAN_SEED = 5000


def _textbook_module():
    from bench.render.scene import load_module, resolve

    return load_module(resolve("textbook_profile").path)


# ----------------------------------------------------------------------------- the textbook scan


@dataclasses.dataclass
class ScanLines:
    """The textbook scan's ground truth.

    Attributes
    ----------
    heights_mm : (F, W) float64
        True height per line and column, mm; NaN in the laser shadow.
    prism, bump : (F, W) bool
        Pixels on each object (true height > :data:`OBJECT_MIN_HEIGHT_MM`).
    """

    heights_mm: np.ndarray
    prism: np.ndarray
    bump: np.ndarray


def _scan_geometry(tb) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F, W) prism and bump heights (mm), the plateau and shadow masks (bool) of the scan."""
    cols = np.arange(tb.WIDTH_PX, dtype=np.float64)
    lines = np.arange(SCAN_LINES, dtype=np.float64)
    on_prism = (lines >= PRISM_LINES[0]) & (lines < PRISM_LINES[1])
    # The prism: textbook_profile's triangular cross-section, a ridge along the belt.
    lo, hi = tb.PRISM_COLS
    half = (hi - lo) / 2.0
    ridge = np.where(
        (cols >= lo) & (cols <= hi), tb.PRISM_HEIGHT_MM * (1.0 - np.abs(cols - lo - half) / half), 0.0
    )
    prism = np.where(on_prism[:, None], ridge[None, :], 0.0)
    # The bump: a spherical cap 30 mm tall with textbook_profile's 200 mm base diameter.
    lo, hi = tb.BUMP_COLS
    base_mm = (hi - lo) / 2.0 * tb.MM_PER_COL
    radius = (base_mm**2 + tb.BUMP_HEIGHT_MM**2) / (2.0 * tb.BUMP_HEIGHT_MM)
    dx = (cols[None, :] - (lo + hi) / 2.0) * tb.MM_PER_COL
    dy = (lines[:, None] - BUMP_CENTRE_LINE) * LINE_STEP_MM
    r2 = dx * dx + dy * dy
    bump = np.where(
        r2 <= base_mm**2, np.sqrt(np.maximum(radius**2 - r2, 0.0)) - (radius - tb.BUMP_HEIGHT_MM), 0.0
    )
    plateau = np.zeros((SCAN_LINES, tb.WIDTH_PX), dtype=bool)
    plateau[on_prism, tb.PLATEAU_COLS[0] : tb.PLATEAU_COLS[1]] = True
    shadow = np.zeros_like(plateau)
    shadow[on_prism, tb.SHADOW_COLS[0] : tb.SHADOW_COLS[1]] = True
    return prism, np.maximum(bump, 0.0), plateau, shadow


def textbook_scan(
    extractors: Sequence[str], runner, *, peak: float = 220.0, background: float = 30.0, sigma_px: float = 2.0
) -> tuple[dict[str, np.ndarray], ScanLines]:
    """Scan the analytic textbook target: 200 lines x 640 columns, extracted line by line.

    The target is ``textbook_profile`` extended along the belt: its prism (with the specular
    clipped apex and the 37-column laser shadow on the lower-right slope) stands on 100 of the 200
    lines (:data:`PRISM_LINES`), so the shadow is a band of 37 columns over those lines; its bump
    becomes a spherical cap, 30 mm tall, 200 mm across (a round spot in the range image). Each
    line is one 640 x 480 frame, exposed through :func:`bench.model.sensor.apply_electrons` with
    seed ``SCAN_SEED + line`` (fresh speckle, shot and read noise).

    Parameters
    ----------
    extractors : names run on every frame (through ``runner``, an ExtractorRunner).
    peak, background, sigma_px : the line as in ``textbook_profile.render`` (counts, counts, px).

    Returns
    -------
    heights : dict name -> (F, W) float64
        Measured heights, mm (``(360 - row) / 0.8``); NaN where the extractor reports no line.
    truth : ScanLines
    """
    tb = _textbook_module()
    settings = tb.TEXTBOOK_SENSOR
    gain = sensor.gain_counts_per_e(settings)
    level = float(sensor.full_scale(settings))
    prism, bump, plateau, shadow = _scan_geometry(tb)
    true_height = prism + bump
    ambient_e = float(background) / gain
    heights = {name: np.full((SCAN_LINES, tb.WIDTH_PX), np.nan) for name in extractors}
    for line in range(SCAN_LINES):
        rows = tb.BASELINE_ROW - tb.PX_PER_MM * true_height[line]
        amplitude = np.full(tb.WIDTH_PX, float(peak) - float(background))
        amplitude[plateau[line]] *= tb.PLATEAU_GAIN
        amplitude[shadow[line]] = 0.0
        laser_e = tb.pixel_integrated_gaussian(rows, float(sigma_px)) * amplitude[None, :] / gain
        frame = sensor.apply_electrons(laser_e, ambient_e, settings, seed=SCAN_SEED + line)
        for name in extractors:
            outcome = runner.run(name, frame, saturation_level=level)
            if outcome.status == "ok":
                row = np.asarray(outcome.result.rows, dtype=np.float64)
                heights[name][line] = (tb.BASELINE_ROW - row) / tb.PX_PER_MM
    truth = ScanLines(
        heights_mm=np.where(shadow, np.nan, true_height),
        prism=prism > OBJECT_MIN_HEIGHT_MM,
        bump=bump > OBJECT_MIN_HEIGHT_MM,
    )
    return heights, truth


def _range_image(heights: np.ndarray, tb, extractor: str) -> RangeImage:
    return RangeImage.from_heights(
        heights,
        resolution_z=RESOLUTION_Z_MM,
        offset_z=OFFSET_Z_MM,
        resolution_x=tb.MM_PER_COL,
        offset_x=-tb.CENTER_COL * tb.MM_PER_COL,
        resolution_y=LINE_STEP_MM,
        offset_y=0.0,
        meta={
            "scene": "textbook_scan",
            "extractor": extractor,
            "frames": SCAN_LINES,
            "step_mm": LINE_STEP_MM,
        },
    )


def ridge_top(measured: np.ndarray, region: np.ndarray) -> float:
    """Top of a ridge running along the scan (the prism) as read from a range image, mm.

    Per column, the median of the region's valid pixels along the scan direction (a ridge has the
    same height on every line); the top is the highest of those medians, over columns with at
    least half their region pixels valid. A 5 x 5 median (``range_scores.top_height``) would
    straddle the sharp apex across columns and read a flank instead (0.625 mm per column lower on
    the textbook prism). NaN when no column qualifies.
    """
    m = np.where(region, measured, np.nan)
    valid = np.isfinite(m).sum(axis=0)
    enough = (valid > 0) & (valid * 2 >= region.sum(axis=0))
    if not enough.any():
        return math.nan
    return float(np.nanmedian(m[:, enough], axis=0).max())


def _apex_raw_mm(png: Path, sidecar: Path, line: int, col: int) -> float:
    """The chapter's ``GetValue``: one raw uint16 from the PNG, scaled by hand with the sidecar's
    ``resolution_z`` and ``offset_z`` (NaN for raw 0, no measurement)."""
    raw = fileio.read_png(png)
    geometry = json.loads(sidecar.read_text(encoding="utf-8"))
    value = int(raw[line, col])
    return math.nan if value == 0 else value * float(geometry["resolution_z"]) + float(geometry["offset_z"])


# ------------------------------------------------------------------------------------- the table


def _row(quantity: str, extractor: str, value: float) -> dict[str, Any]:
    return {"quantity": quantity, "extractor": extractor, "value": value, "unit": QUANTITIES[quantity][0]}


def _frame_rows(frame: Frame, lines: dict[str, np.ndarray | None], apex_col: int) -> list[dict[str, Any]]:
    masks = frame.truth.segment_masks()
    out = []
    for name, line in lines.items():
        rows = np.full(frame.truth.width, np.nan) if line is None else line
        by = {
            r["segment"]: r
            for r in score.score_line(
                frame.truth, line, frame.calibration, scene="textbook_profile", extractor=name
            )
        }
        _, err_mm = derived.signed_errors(frame.truth, rows, frame.calibration)
        out += [
            _row("normal_mean_abs_px", name, by["normal"]["mean_abs_px"]),
            _row("saturated_mean_abs_px", name, by["saturated"]["mean_abs_px"]),
            _row("saturated_bias_px", name, by["saturated"]["bias_px"]),
            _row("apex_height_error_mm", name, float(err_mm[apex_col])),
            _row("shadow_columns", name, int(masks["shadowed"].sum())),
            _row("shadow_flagged", name, int((masks["shadowed"] & ~np.isfinite(rows)).sum())),
        ]
    return out


def run_chapter(out_dir: str | Path, *, n_seeds: int = 50, n_columns: int = 100, progress=None) -> list[dict]:
    """Run the chapter's experiments and write ``chapter.csv``, ``chapter.md`` and the scans.

    Parameters
    ----------
    out_dir : folder for the outputs (created).
    n_seeds, n_columns : repeatability protocol (the chapter's: 50 renders, 100 flat columns).

    Returns
    -------
    list of dict
        The rows of ``chapter.csv``: every quantity of :data:`QUANTITIES` once per extractor of
        :data:`CHAPTER_EXTRACTORS`, in that order.
    """
    from bench.pipeline.isolation.runner import ExtractorRunner
    from bench.render.scene import resolve

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(CHAPTER_EXTRACTORS)
    say = progress or (lambda _msg: None)
    tb = _textbook_module()
    frame = analytic_frame(resolve("textbook_profile"))
    apex_col = int(round((tb.PRISM_COLS[0] + tb.PRISM_COLS[1]) / 2))

    rows: list[dict[str, Any]] = []
    with ExtractorRunner(names) as runner:
        say("chapter: textbook frame")
        lines = {}
        for name in names:
            outcome = runner.run(name, frame.frame, saturation_level=frame.meta.get("full_scale"))
            lines[name] = lines_of(outcome)
        rows += _frame_rows(frame, lines, apex_col)

        say("chapter: repeatability (fresh speckle)")
        rep = repeatability_experiment(
            frame, names, n_seeds=n_seeds, n_columns=n_columns, peaks=(220.0, 100.0), speckle="fresh"
        )["repeatability"]
        for r in rep:
            tag = f"peak{r['peak']:.0f}"
            rows += [
                _row(f"repeat_std_px_{tag}", r["extractor"], r["std_px"]),
                _row(f"repeat_std_mm_{tag}", r["extractor"], r["std_mm"]),
            ]

        say("chapter: textbook scan")
        heights, truth = textbook_scan(names, runner)

    scan_root = out / "scan"
    scan_root.mkdir(exist_ok=True)
    RangeImage.heights_to_exr(scan_root / "truth_range.exr", truth.heights_mm.astype(np.float32))
    for name in names:
        image = _range_image(heights[name], tb, name)
        folder = scan_root / name
        folder.mkdir(exist_ok=True)
        png, sidecar = image.write_png(folder / "range.png", folder / "range.json")
        image.write_exr(folder / "range.exr")
        measured = image.heights_mm
        rows += [
            _row("range_rows", name, int(image.shape[0])),
            _row("range_cols", name, int(image.shape[1])),
            _row("range_invalid_px", name, int((~image.valid).sum())),
            _row("range_peak_mm", name, float(np.nanmax(measured)) if image.valid.any() else math.nan),
            _row("prism_top_mm", name, ridge_top(measured, truth.prism)),
            _row("bump_top_mm", name, top_height(measured, truth.bump)),
            _row("apex_raw_mm", name, _apex_raw_mm(png, sidecar, APEX_LINE, apex_col)),
        ]

    order = {q: i for i, q in enumerate(QUANTITIES)}
    rows.sort(key=lambda r: (order[r["quantity"]], names.index(r["extractor"])))
    fileio.write_csv_rows(out / "chapter.csv", CHAPTER_COLUMNS, rows)
    truth_invalid = int(np.isnan(truth.heights_mm).sum())
    fileio.write_text(out / "chapter.md", chapter_markdown(rows, truth_invalid=truth_invalid))
    return rows


def _value(rows: Sequence[dict], quantity: str, extractor: str) -> float:
    for r in rows:
        if r["quantity"] == quantity and r["extractor"] == extractor:
            return float(r["value"])
    return math.nan


def chapter_table(rows: Sequence[dict]) -> tuple[list[str], list[list[str]]]:
    """The chapter table as (header, cells): one line per quantity, one column per extractor."""
    names = list(dict.fromkeys(r["extractor"] for r in rows))
    header = ["quantity", *names, "unit", "what"]
    cells = []
    for q, (unit, what) in QUANTITIES.items():
        values = [_value(rows, q, n) for n in names]
        integer = unit in ("columns", "lines") or q == "range_invalid_px"
        cells.append(
            [
                q,
                *("" if math.isnan(v) else (f"{v:.0f}" if integer else f"{v:.4f}") for v in values),
                unit,
                what,
            ]
        )
    return header, cells


def chapter_markdown(rows: Sequence[dict], *, truth_invalid: int | None = None) -> str:
    """``chapter.md``: the table and what was measured, how."""
    header, cells = chapter_table(rows)
    table = "\n".join(
        [
            "| " + " | ".join(header) + " |",
            "| " + " | ".join(["---"] + ["---:"] * (len(header) - 3) + ["---", "---"]) + " |",
        ]
        + ["| " + " | ".join(c) + " |" for c in cells]
    )
    w, g = (_value(rows, "saturated_bias_px", n) for n in ("cog_window", "gaussian"))
    truth_note = f" (the truth has {truth_invalid} shadowed pixels)" if truth_invalid is not None else ""
    return (
        "# The textbook chapter's experiments\n\n"
        "Every measurement the chapter reports, with the chapter's methods: `cog_window` (a fixed "
        "window centred on the column's first maximum sample, background removed, no plateau handling) "
        "and the clip-aware Gaussian fit `gaussian` (samples at full scale dropped).\n\n"
        "- Frame quantities: the analytic `textbook_profile` frame (seed 0), errors against its "
        "ground truth; `apex_height_error_mm` at the prism apex column.\n"
        "- Repeatability: the chapter's protocol, 100 flat columns, geometry fixed, 50 noise seeds with "
        "the speckle redrawn per seed (`fresh`), std of each column's row (height) averaged over the "
        "columns, at peak 220 and dimmed to 100 counts.\n"
        f"- Scan: {SCAN_LINES} lines x 640 columns of the analytic textbook target, {LINE_STEP_MM} mm "
        f"per line, one fresh exposure per line; the prism on lines {PRISM_LINES[0]}-{PRISM_LINES[1] - 1} "
        "(its 37-column laser shadow a band over those lines), a 30 mm spherical-cap bump centred on the "
        f"scan. Range image `scan/<extractor>/range.png` (uint16, raw 0 = no measurement{truth_note}), "
        f"resolution_z {RESOLUTION_Z_MM} mm, offset_z {OFFSET_Z_MM} mm. The bump's top is the highest 5x5 "
        "median over its pixels (as `laserbench scan` reads tops); the prism is a sharp ridge along the "
        "scan, so its top is the highest per-column median along its lines (a 5x5 window straddles the "
        "apex and reads the flank, 0.625 mm per column lower); "
        f"`apex_raw_mm` is the raw value at line {APEX_LINE}, apex column, "
        "read back from the PNG and scaled by hand with `resolution_z`/`offset_z` from `range.json`.\n\n"
        + table
        + "\n\n"
        f"On the clipped apex `cog_window`'s window sits on the upper end of the run of tied maxima, cuts "
        f"off the plateau's lower flank and pulls the centroid up (bias {w:+.3f} px, a height "
        f"overestimate); the fit drops the clipped samples and stays unbiased ({g:+.3f} px). The bench's "
        "`cog` centres its window on the plateau and is unbiased there too (see `laserbench run "
        "textbook_profile`).\n"
    )
