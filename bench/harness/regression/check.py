"""The check itself: a case's test passes against its golden (images and extracted rows), the
sensitivity probe that proves it can fail, and the diagnostics written on failure."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from bench.harness.regression.cases import CASES, AnalyticCase, RenderCase
from bench.harness.regression.goldens import Golden, golden_path
from bench.harness.regression.rendering import (
    expected_frames,
    extract_rows,
    laser_shift_for_rows,
    load_case,
    render_passes,
    textbook_frames,
)
from bench.harness.regression.stats import ChannelVerdict, image_verdicts


@dataclasses.dataclass
class RowsVerdict:
    """Outcome of the rows gate for one extractor.

    Attributes
    ----------
    extractor : str
    rows, reference, tolerance : (w,) float64
    n_columns : int
        Columns with a line in both.
    n_outside : int
        Of those, how many differ by more than ``tolerance``.
    n_nan_mismatch : int
        Columns with a line in exactly one of the two.
    passed : bool
    """

    extractor: str
    rows: np.ndarray
    reference: np.ndarray
    tolerance: np.ndarray
    n_columns: int
    n_outside: int
    n_nan_mismatch: int
    passed: bool

    def summary(self) -> str:
        d = np.abs(self.rows - self.reference)
        worst = float(np.nanmax(d / self.tolerance)) if self.n_columns else float("nan")
        return (
            f"rows[{self.extractor}]: {self.n_outside}/{self.n_columns} columns outside tolerance, "
            f"{self.n_nan_mismatch} NaN mismatches, worst |diff|/tol {worst:.2f}, "
            f"median |diff| {float(np.nanmedian(d)):.4f} px"
        )


def rows_gate(
    rows: np.ndarray,
    golden: Golden,
    name: str,
    passes: int,
    *,
    sigmas: float = 5.0,
    floor_px: float = 1e-4,
    allowed_fraction: float = 0.005,
) -> RowsVerdict:
    """Compare rows extracted from the test mean with the golden's.

    Tolerance per column: ``sigmas * sqrt(pass_std² / passes + ref_std²) + floor_px``. Passes when
    at most ``allowed_fraction`` of the columns are outside it or change between line / no line.
    """
    ref = golden.rows[name]
    std = np.sqrt(
        np.nan_to_num(golden.rows_pass_std[name]) ** 2 / passes
        + np.nan_to_num(golden.rows_ref_std[name]) ** 2
    )
    tol = sigmas * std + floor_px
    both = np.isfinite(rows) & np.isfinite(ref)
    mismatch = int(np.count_nonzero(np.isfinite(rows) != np.isfinite(ref)))
    outside = int(np.count_nonzero(np.abs(rows[both] - ref[both]) > tol[both]))
    limit = allowed_fraction * rows.size
    return RowsVerdict(name, rows, ref, tol, int(both.sum()), outside, mismatch, outside + mismatch <= limit)


@dataclasses.dataclass
class CaseResult:
    """A full check of one case: per-channel verdicts, rows gates, and the test mean."""

    name: str
    channels: list
    rows: list
    test_mean: np.ndarray
    golden: Golden
    diagnostics: Path | None = None

    @property
    def images_passed(self) -> bool:
        return all(v.passed for v in self.channels)

    @property
    def rows_passed(self) -> bool:
        return all(v.passed for v in self.rows)

    @property
    def passed(self) -> bool:
        return self.images_passed and self.rows_passed

    def summary(self) -> str:
        parts = [v.summary() for v in self.channels] + [v.summary() for v in self.rows]
        where = f"; diagnostics in {self.diagnostics}" if self.diagnostics else ""
        return f"{self.name}: " + " | ".join(parts) + where


def check_render_case(
    case: RenderCase,
    golden: Golden,
    seeds,
    *,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    **mutations,
) -> CaseResult:
    """Render ``len(seeds)`` passes of a case (optionally mutated, see :func:`scene_dict`) and test
    them against ``golden``."""
    if golden.provenance.get("test_spp") != case.test_spp:
        raise ValueError(
            f"golden {case.name} measured its variance at spp {golden.provenance.get('test_spp')}, "
            f"the case tests at {case.test_spp}: regenerate it"
        )
    loaded = load_case(case, **mutations)
    passes = render_passes(loaded, case.test_spp, seeds)
    verdicts = image_verdicts(passes, golden, alpha, pass_fraction)
    mean = passes.mean(axis=0)
    rows = extract_rows(expected_frames(mean[None], loaded), case.extractors)
    gates = [rows_gate(rows[n][0], golden, n, len(seeds)) for n in case.extractors]
    return CaseResult(case.name, verdicts, gates, mean, golden)


def check_textbook_case(
    case: AnalyticCase, golden: Golden, seeds, *, alpha: float = 0.01, pass_fraction: float = 0.9975
) -> CaseResult:
    """Test noisy textbook frames of ``seeds`` against the golden ensemble, plus the noise-free
    counts (deterministic: equal to float32 precision) as an extra channel verdict."""
    frames, expected = textbook_frames(case, seeds)
    verdicts = image_verdicts(frames, golden, alpha, pass_fraction, channels=("counts",))
    stored = golden.extra["expected"].astype(np.float64)
    diff = np.abs(expected - stored)
    ok = diff <= 1e-6 * np.maximum(np.abs(stored), 1.0)
    n = int(ok.size)
    verdicts.append(
        ChannelVerdict(
            "noise_free_counts",
            n,
            n - int(ok.sum()),
            0.0,
            float(ok.mean()),
            1.0,
            (expected - stored)[0],
            ok[0].astype(np.float64),
            bool(ok.all()),
        )
    )
    mean = frames.mean(axis=0)
    rows = extract_rows(mean, case.extractors)
    gates = [rows_gate(rows[n][0], golden, n, len(seeds)) for n in case.extractors]
    return CaseResult(case.name, verdicts, gates, mean, golden)


def check(name: str, seeds=None, golden: Golden | None = None, **kwargs) -> CaseResult:
    """Check a case by name against its stored golden (seeds default to 0 .. test_passes-1)."""
    case = CASES[name]
    golden = golden or Golden.load(golden_path(name))
    seeds = list(range(case.test_passes)) if seeds is None else list(seeds)
    if isinstance(case, AnalyticCase):
        return check_textbook_case(case, golden, seeds, **kwargs)
    return check_render_case(case, golden, seeds, **kwargs)


def _to_rgb_diverging(t: np.ndarray, limit: float) -> np.ndarray:
    """(h, w) -> (h, w, 3) uint8: blue negative, white 0, red positive, saturating at ``limit``."""
    x = np.clip(np.nan_to_num(t) / limit, -1, 1)
    rgb = np.ones(t.shape + (3,))
    rgb[..., 1] -= np.abs(x)
    rgb[..., 2] -= np.clip(x, 0, 1)
    rgb[..., 0] -= np.clip(-x, 0, 1)
    return (rgb * 255).round().astype(np.uint8)


def _to_gray(img: np.ndarray, scale: float) -> np.ndarray:
    return (
        (np.clip(np.nan_to_num(img) / scale, 0, 1) * 255).round().astype(np.uint8)
        if scale > 0
        else (np.zeros(img.shape, np.uint8))
    )


def write_diagnostics(result: CaseResult, folder: str | Path) -> Path:
    """Write the render mean, the reference, the t-map (PNG per channel, EXR with everything) and a
    summary; returns the folder (also stored on ``result.diagnostics``)."""
    from PIL import Image

    from bench.fileio import write_exr, write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    exr = {}
    for c, verdict in enumerate(result.channels):
        if c >= result.test_mean.shape[0]:
            exr[f"{verdict.channel}.t"] = verdict.t_map.astype(np.float32)
            continue
        render, ref = result.test_mean[c], result.golden.mean[c].astype(np.float64)
        scale = float(np.percentile(ref, 99.9)) or float(ref.max())
        Image.fromarray(_to_gray(render, scale)).save(folder / f"{verdict.channel}_render.png")
        Image.fromarray(_to_gray(ref, scale)).save(folder / f"{verdict.channel}_reference.png")
        Image.fromarray(_to_rgb_diverging(verdict.t_map, 8.0)).save(folder / f"{verdict.channel}_t.png")
        exr[f"{verdict.channel}.render"] = render.astype(np.float32)
        exr[f"{verdict.channel}.reference"] = ref.astype(np.float32)
        exr[f"{verdict.channel}.t"] = verdict.t_map.astype(np.float32)
    write_exr(folder / "diagnostics.exr", exr)
    write_text(folder / "summary.txt", result.summary() + "\n")
    result.diagnostics = folder
    return folder


def sensitivity(name: str = "profile_target", shift_px: float = 0.1, power: float = 1.02) -> dict[str, Any]:
    """Verdicts of the case for another seed, a laser shift of ``shift_px`` and a power factor."""
    case = CASES[name]
    golden = Golden.load(golden_path(name))
    base = load_case(case)
    shift_mm = laser_shift_for_rows(base.camera, base.lasers[0], shift_px)
    seeds = list(range(500, 500 + case.test_passes))
    out = {}
    for label, mutation in (
        ("another seed", {}),
        (f"shift {shift_px} px ({shift_mm:.4f} mm)", {"laser_shift_mm": shift_mm}),
        (f"power x{power}", {"power_scale": power}),
    ):
        out[label] = check_render_case(case, golden, seeds, **mutation)
    return out
