"""``laserbench extract``: the extractors on camera images that no renderer of the bench drew.

Input: image files (PNG 8/16-bit, TIFF incl. 12-bit-in-16 and multi-page stacks, EXR, NPY), folders
(every image file in it, ordered by name) or glob patterns. Each frame goes through the same
crash-isolating :class:`~bench.pipeline.isolation.runner.ExtractorRunner` as ``run`` (built-ins in-process,
plugins and ad-hoc ``file.py:function`` extractors in worker processes with a timeout and a memory
limit), so one crashing or hanging plugin is reported while the others' results land.

Outputs in the output folder (each file written atomically):

``profiles.csv``
    ``image,col,extractor,row,width,peak,valid`` (+ ``height_mm,x_mm,sigma_mm`` with a calibration):
    one line per image, extractor and column (``bench.metrics.rows``). ``sigma_mm`` is the predicted
    1-sigma height uncertainty from the image's own background noise (``bench.metrics.frame_sigma``:
    an additive-noise lower bound; no sensor is known), empty where no model holds.
``detection.csv``
    Per image and extractor: status, columns, detected columns, detection rate (detected /
    columns), clipped columns (found from the image: >= 2 pixels of the column at the full-scale
    level), the full-scale level used.
``agreement.csv``
    Per image and pair of extractors: columns both report and the median |row_a - row_b| (px).
``scores.csv`` / ``scores.json`` / ``scores.md``
    With ``--truth``: exactly as ``run`` writes them (``bench.metrics.score``), one ``scene``
    label per image. Without a calibration the mm columns are empty.
``range.png`` / ``range.json`` / ``range.exr`` / ``cloud.ply``
    When the images form a scan (more than one frame of one width) and a calibration is given:
    the first extractor's heights stacked in image order, ``--step`` mm apart, written exactly
    like ``laserbench scan`` writes its range image (same quantisation; raw 0 = no height).
``summary.json``
    Inputs, outcomes (status and reason per image and extractor) and the tables above.
``report.html`` / ``report.md``
    Frames with the extracted lines over them, per-column agreement, errors against the truth.

The full-scale (clipping) level passed to the extractors is ``2**bits - 1`` with ``bits`` from
``--bits``, else from the file (TIFF BitsPerSample, PNG/NPY dtype); float images have none.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import itertools
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from bench import fileio
from bench.metrics import score
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable
from bench.pipeline.frames.frame import Frame, versions

#: A column counts as clipped when at least this many of its pixels sit at the full-scale level.
CLIPPED_MIN_PIXELS = 2


class ExtractInputError(ValueError):
    """Bad ``extract`` input (one line naming the file or option)."""


@dataclasses.dataclass
class ImageFrame:
    """One frame to extract from.

    Attributes
    ----------
    label : str
        Name in the tables: the file name (``#page`` for a page of a stack).
    path : Path
    frame : (H, W) uint8, uint16 or float, counts
    full_scale : float or None
        Clipping level in counts (None: unknown, float data).
    """

    label: str
    path: Path
    frame: np.ndarray
    full_scale: float | None


@dataclasses.dataclass
class ExtractResult:
    """Everything ``extract`` measured (see the module docstring for the tables)."""

    images: list[ImageFrame]
    names: list[str]
    lines: dict[str, dict[str, object]]
    outcomes: dict[str, dict[str, dict]]
    detection: list[dict]
    agreement: list[dict]
    scores: list[dict] | None
    clipped: dict[str, np.ndarray]
    heights: np.ndarray | None = None
    range_image: object | None = None
    notes: list[str] = dataclasses.field(default_factory=list)


# ------------------------------------------------------------------------------------- inputs


def collect_paths(specs: Sequence[str | Path]) -> list[Path]:
    """Image files named by files, folders (their image files, by name) and glob patterns."""
    paths: list[Path] = []
    for spec in specs:
        text = str(spec)
        p = Path(text)
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.is_file() and q.suffix.lower() in fileio.IMAGE_SUFFIXES
            )
            if not found:
                raise ExtractInputError(f"{p}: folder holds no image ({', '.join(fileio.IMAGE_SUFFIXES)})")
            paths += found
        elif any(ch in text for ch in "*?[") and not p.exists():
            found = sorted(Path(q) for q in glob.glob(text) if Path(q).is_file())
            if not found:
                raise ExtractInputError(f"{text}: the pattern matches no file")
            paths += found
        elif p.is_file():
            paths.append(p)
        else:
            raise ExtractInputError(f"{p}: no such image file or folder")
    return paths


def load_images(
    paths: Sequence[Path], *, channel: str | None = None, bits: int | None = None
) -> list[ImageFrame]:
    """Read every frame of every file (``bits`` overrides the files' bit depth)."""
    frames: list[ImageFrame] = []
    for path in paths:
        try:
            read = fileio.read_frames(path, channel=channel, bits=bits)
        except fileio.ImageReadError as exc:
            raise ExtractInputError(str(exc)) from None
        for label, frame, file_bits in read:
            use = bits if bits is not None else file_bits
            if np.issubdtype(frame.dtype, np.floating) and bits is None:
                level = None
            else:
                level = float(2 ** int(use) - 1) if use else None
            frames.append(ImageFrame(label, Path(path), frame, level))
    labels = [f.label for f in frames]
    if len(set(labels)) != len(labels):  # same file name in two folders: use the paths
        for f in frames:
            f.label = f"{f.path}" + (f.label[len(f.path.name) :] if f.label.startswith(f.path.name) else "")
    return frames


def parse_roi(text: str | None, height: int | None = None) -> tuple[int, int] | None:
    """``"R0:R1"`` -> (R0, R1), half-open image rows (ExtractInputError when malformed or empty)."""
    if text is None:
        return None
    lo, sep, hi = str(text).partition(":")
    try:
        roi = (int(lo), int(hi))
    except ValueError:
        raise ExtractInputError(f"--roi {text!r}: expected R0:R1 (image rows, R0 < R1)") from None
    if not sep or roi[0] < 0 or roi[1] <= roi[0] or (height is not None and roi[0] >= height):
        raise ExtractInputError(f"--roi {text!r}: expected R0:R1 with 0 <= R0 < R1 (and R0 < image height)")
    return roi


# ------------------------------------------------------------------------------- per-frame views


def clipped_columns(frame: np.ndarray, level: float | None) -> np.ndarray:
    """(W,) bool: columns with >= ``CLIPPED_MIN_PIXELS`` pixels at ``level`` (the full scale;
    for float data without one, the image's own maximum: a clipped sensor reads a flat top)."""
    img = np.asarray(frame)
    if level is None:
        level = float(img.max())
    return (img >= level).sum(axis=0) >= CLIPPED_MIN_PIXELS


def pairwise_agreement(label: str, lines: dict[str, object]) -> list[dict]:
    """Median |row_a - row_b| (px) over the columns both extractors report, for every pair."""
    out = []
    ok = {n: np.asarray(line.rows, dtype=np.float64) for n, line in lines.items() if line is not None}
    for a, b in itertools.combinations(ok, 2):
        both = np.isfinite(ok[a]) & np.isfinite(ok[b])
        diff = np.abs(ok[a][both] - ok[b][both])
        out.append(
            {
                "image": label,
                "extractor_a": a,
                "extractor_b": b,
                "columns_both": int(both.sum()),
                "median_abs_drow_px": float(np.median(diff)) if diff.size else math.nan,
            }
        )
    return out


def _frame_for(image: ImageFrame, truth: TruthTable | None, calibration: Calibration) -> Frame:
    """A :class:`Frame` view of a camera image (no radiance, no sensor model) for the scorer."""
    meta = {
        "scene": image.label,
        "scene_file": str(image.path),
        "scene_hash": hashlib.sha256(np.ascontiguousarray(image.frame).tobytes()).hexdigest()[:16],
        "kind": "image",
        "full_scale": image.full_scale,
        "width": int(image.frame.shape[1]),
        "height": int(image.frame.shape[0]),
    }
    return Frame(image.frame, None, None, truth, calibration, None, meta)


# ------------------------------------------------------------------------------------ the job


def run_extract(
    images: Sequence[ImageFrame],
    names: Sequence[str],
    *,
    calibration: Calibration | None = None,
    truth: TruthTable | None = None,
    roi: tuple[int, int] | None = None,
    step_mm: float = 1.0,
    runner_options: dict | None = None,
    progress: Callable[[str], None] | None = None,
) -> ExtractResult:
    """Run every extractor on every frame; score against ``truth`` when given.

    With one frame each extractor is timed over ``TIMING_REPEATS`` calls like in ``run``; with
    more (a scan) once per frame.
    """
    from bench.model.user_calibration import NoCalibration
    from bench.pipeline.isolation.runner import ExtractorRunner
    from bench.pipeline.jobs.suite import TIMING_REPEATS, extract_and_time

    if not images:
        raise ExtractInputError("no image to extract from")
    widths = {im.frame.shape[1] for im in images}
    if truth is not None:
        bad = [im for im in images if im.frame.shape[1] != truth.width]
        if bad:
            raise ExtractInputError(
                f"--truth has {truth.width} columns but {bad[0].label} is {bad[0].frame.shape[1]} px wide"
            )
    if roi is not None:
        for im in images:
            parse_roi(f"{roi[0]}:{roi[1]}", im.frame.shape[0])
    scorer_cal = calibration if calibration is not None else NoCalibration()
    repeats = TIMING_REPEATS if len(images) == 1 else 1
    lines: dict[str, dict[str, object]] = {}
    outcomes: dict[str, dict[str, dict]] = {}
    detection, agreement, clipped = [], [], {}
    scores: list[dict] | None = [] if truth is not None else None
    with ExtractorRunner(list(names), **(runner_options or {})) as runner:
        for k, image in enumerate(images):
            if progress:
                progress(f"{image.label} ({k + 1}/{len(images)})")
            frame = _frame_for(image, truth, scorer_cal)
            clipped[image.label] = clip = clipped_columns(image.frame, image.full_scale)
            lines[image.label], outcomes[image.label] = {}, {}
            for name in names:
                outcome, ms = extract_and_time(runner, name, frame, repeats=repeats, roi=roi)
                line = outcome.result if outcome.status == "ok" else None
                lines[image.label][name] = line
                outcomes[image.label][name] = {
                    "status": outcome.status,
                    "message": outcome.message,
                    "log": outcome.log,
                }
                W = image.frame.shape[1]
                detected = int(np.isfinite(line.rows).sum()) if line is not None else 0
                detection.append(
                    {
                        "image": image.label,
                        "extractor": name,
                        "status": outcome.status,
                        "columns": W,
                        "detected": detected if line is not None else None,
                        "detection_rate": detected / W if line is not None else math.nan,
                        "clipped_columns": int(clip.sum()),
                        "full_scale": image.full_scale,
                        "ms_per_frame": ms,
                    }
                )
                if scores is not None:
                    scores += score.score_line(
                        truth,
                        None if line is None else line.rows,
                        scorer_cal,
                        scene=image.label,
                        extractor=name,
                        status=outcome.status,
                        ms_per_frame=ms,
                    )
            agreement += pairwise_agreement(image.label, lines[image.label])
    result = ExtractResult(list(images), list(names), lines, outcomes, detection, agreement, scores, clipped)
    if len(images) > 1:
        if len(widths) != 1:
            result.notes.append("the images differ in width: no range image")
        elif calibration is None:
            result.notes.append("no --calibration: the scan's range image (heights in mm) is not written")
        else:
            result.heights, result.range_image = stack_range_image(
                [lines[im.label][names[0]] for im in images], calibration, step_mm, images[0].frame.shape
            )
    return result


def stack_range_image(
    lines: Sequence[object], calibration: Calibration, step_mm: float, shape: tuple[int, int]
):
    """One extractor's lines, frame after frame, as a rectified range image like ``scan``'s.

    Each (column, row) maps through the calibration to (x, z); profile k sits at
    ``y = k * step_mm`` (``extract`` knows no motion or laser plane: the frame is the
    calibration's plane, profiles ``step_mm`` apart). The grid is uniform in x at the finest mm per
    pixel over the image's rows (``bench.metrics.rectify``, rule ``nearest``), empty cells invalid.

    Returns ((F, W) float64 heights on the native grid, mm, NaN where no line or out of the range
    image's span; the rectified RangeImage).
    """
    from bench.metrics.rangeimage import SCAN_OFFSET_Z_MM, SCAN_RESOLUTION_Z_MM, RangeImage, scan_range_image
    from bench.metrics.rectify import DEFAULT_RULE, rectify
    from bench.metrics.scan_geometry import LaserPlane, ScanMotion, measuring_grid, scan_points

    h, w = shape
    cols = np.arange(w, dtype=np.float64)
    rows = np.full((len(lines), w), np.nan)
    heights = np.full((len(lines), w), np.nan)
    for k, line in enumerate(lines):
        if line is not None:
            rows[k] = np.asarray(line.rows, dtype=np.float64)
            heights[k] = calibration.height_mm(cols, rows[k])
    _, heights, _ = scan_range_image(heights, calibration, step_mm=step_mm, row=h - 1.0)
    plane = LaserPlane((0.0, 1.0, 0.0), 0.0)  # y = 0 on the plane; the profile index gives y
    motion = ScanMotion(0.0, -float(step_mm), len(lines))
    grid = measuring_grid(calibration, plane, width=w, band_rows=(0.0, h - 1.0), motion=motion)
    points = scan_points(calibration, plane, rows, motion, keep=np.isfinite(heights))
    rectified, _ = rectify(points["x_mm"], points["y_mm"], points["z_mm"], grid, rule=DEFAULT_RULE)
    image = RangeImage.from_heights(
        rectified, resolution_z=SCAN_RESOLUTION_Z_MM, offset_z=SCAN_OFFSET_Z_MM, **grid.geometry()
    )
    image.meta.update(
        grid="rectified",
        rule=DEFAULT_RULE,
        x_spacing_mm=grid.resolution_x,
        y_note="profile k at y = k * step_mm (extract knows no motion)",
    )
    return heights, image


# ------------------------------------------------------------------------------------ outputs

DETECTION_COLUMNS = (
    "image",
    "extractor",
    "status",
    "columns",
    "detected",
    "detection_rate",
    "clipped_columns",
    "full_scale",
    "ms_per_frame",
)
AGREEMENT_COLUMNS = ("image", "extractor_a", "extractor_b", "columns_both", "median_abs_drow_px")


def line_sigmas(image: ImageFrame, lines: dict, calibration: Calibration) -> dict[str, np.ndarray]:
    """Each finished extractor's predicted height sigma on one image, (W,) mm
    (:func:`bench.metrics.frame_sigma.line_sigma_mm`; NaN where no model holds)."""
    from bench.metrics.frame_sigma import line_sigma_mm

    return {
        name: line_sigma_mm(image.frame, line, calibration, name, image.full_scale)
        for name, line in lines.items()
        if line is not None
    }


def _sigma_note(calibration: Calibration | None) -> dict:
    """``summary.json`` ``"sigma_mm"``: the model ``profiles.csv``'s sigma_mm follows, or why none."""
    from bench.metrics.frame_sigma import MODEL

    if calibration is None:
        return {"written": False, "why": "no --calibration: no heights, so no height uncertainty"}
    return {"written": True, "model": MODEL}


def write_extract(
    result: ExtractResult,
    out: Path,
    *,
    calibration: Calibration | None,
    inputs: dict,
    step_mm: float,
) -> list[Path]:
    """Write every output of ``extract`` into ``out`` (see the module docstring); returns them."""
    from bench.metrics.rows import rows_text
    from bench.pipeline.jobs.suite import machine, write_scene_scores

    out.mkdir(parents=True, exist_ok=True)
    written = []
    text = "".join(
        rows_text(
            result.lines[image.label],
            calibration,
            image=image.label,
            header=k == 0,
            with_height=calibration is not None,
            sigma=None if calibration is None else line_sigmas(image, result.lines[image.label], calibration),
        )
        for k, image in enumerate(result.images)
    )
    written.append(fileio.write_text(out / "profiles.csv", text))
    written.append(fileio.write_csv_rows(out / "detection.csv", DETECTION_COLUMNS, result.detection))
    written.append(fileio.write_csv_rows(out / "agreement.csv", AGREEMENT_COLUMNS, result.agreement))
    for image in result.images:
        for name, o in result.outcomes[image.label].items():
            if o["status"] != "ok" and o.get("log"):
                log = out / f"{fileio.safe_filename(image.label)}-{fileio.safe_filename(name)}.log"
                written.append(fileio.write_text(log, o["log"]))
    outcomes = {
        label: {n: {k: v for k, v in o.items() if k != "log"} for n, o in by.items()}
        for label, by in result.outcomes.items()
    }
    if result.scores is not None:
        from bench.model.user_calibration import NoCalibration

        first = _frame_for(result.images[0], None, calibration or NoCalibration())
        if len(result.images) > 1:
            first.meta["scene"] = f"{len(result.images)} images"
        write_scene_scores(out, result.scores, first, outcomes)
        written += [out / "scores.csv", out / "scores.json", out / "scores.md"]
    if result.range_image is not None:
        extra = {
            "frames": len(result.images),
            "step_mm": step_mm,
            "extractor": result.names[0],
            "images": [im.label for im in result.images],
            "invalid": "raw 0 (height = raw * resolution_z + offset_z for raw > 0)",
        }
        result.range_image.write_exr(out / "range.exr")
        result.range_image.write_ply(out / "cloud.ply", invalid="drop")
        result.range_image.write_png(out / "range.png", out / "range.json", extra=extra)
        written += [out / "range.exr", out / "cloud.ply", out / "range.png", out / "range.json"]
    fileio.write_json(
        out / "summary.json",
        {
            "inputs": inputs,
            "extractors": result.names,
            "outcomes": outcomes,
            "detection": result.detection,
            "agreement": result.agreement,
            "notes": result.notes,
            "sigma_mm": _sigma_note(calibration),
            "machine": machine(),
            "versions": versions(),
        },
    )
    written.append(out / "summary.json")
    return written
