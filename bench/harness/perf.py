"""Performance harness: run time against error, cost growth, and the physical limit.

:func:`run_perf` measures, in one run (so every ratio compares figures taken side by side):

throughput
    ms per 640 x 480 frame of each extractor on the synthetic frame of :mod:`extractors.speed`
    (uint8, and the same frame as 12-bit data in uint16), and ``floor_ratio``: that time over one
    memory pass ``frame.sum(axis=0)`` over the same frame, timed right before it.
pareto
    Per scene and extractor, RMS row error on the ``normal`` and ``saturated`` segments against ms
    per frame (run through :class:`bench.pipeline.runner.ExtractorRunner`), with the Pareto front.
crlb
    The Cramér–Rao bound (:mod:`bench.model.crlb`) of the row on flat belt columns, and each
    extractor's efficiency: the row's std over re-exposures (speckle off, geometry frozen) over
    the bound's std. With speckle on, the speckle-limited uncertainty beside the measured std.
render
    Render convergence (spp vs Monte Carlo row error vs time, :mod:`bench.harness.perf_render`), full
    frame vs laser band, cold (fresh process, empty Dr.Jit kernel cache) vs first call in a
    process vs warm vs a cached frame loaded from :mod:`bench.pipeline.cache`.
scan
    Frames per second of :func:`bench.pipeline.scan.run_scan` (band, per-frame cache) against the naive
    path (``full_frame=True``), with both paths' height errors.
main_job
    ``laserbench run`` of the Mitsuba scene in fresh processes: cold (new render cache) then warm
    (everything cached), and the ratio.
growth
    Time against image width, height and number of scan frames, with log-log slopes.

Every timed figure keeps its spread (min / median / max over repeats) in ``perf.json`` under
``figures`` so :func:`compare` can tell a change from run-to-run noise.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import imageio
from bench.model import crlb, sensor

__all__ = [
    "FULL",
    "QUICK",
    "PerfParams",
    "compare",
    "compare_markdown",
    "load_perf",
    "parameter_differences",
    "pareto_front",
    "run_perf",
    "summary_line",
]

SECTIONS = ("throughput", "pareto", "crlb", "render", "scan", "main_job", "growth", "sweep")
#: Extractors whose cost growth is measured (the ones with speed targets).
GROWTH_EXTRACTORS = ("cog", "gaussian", "steger")
#: Extractor used by the scan measurement.
SCAN_EXTRACTOR = "cog"
#: Peak threshold of the scans, counts above background: the naive path searches whole columns,
#: where the extractor's noise-based default reads ambient-lit shadow edges as lines.
SCAN_THRESHOLD = 25.0
#: Best extractor's target efficiency (RMS / CRLB) on the shot-and-read-noise-only flat segment.
CRLB_TARGET = 1.5
#: Re-exposure seeds start here (clear of the small seeds frames are rendered with).
FIRST_SEED = 5000
#: Rows each side of the true crossing used to fit the line model of a flat column, px.
FIT_HALF_WINDOW = 10
#: Relative change below which a deterministic figure counts as unchanged.
DETERMINISTIC_TOLERANCE = 1e-9


@dataclasses.dataclass(frozen=True)
class PerfParams:
    """How much work each measurement does (all recorded in ``perf.json``).

    Attributes
    ----------
    repeats : int
        Timed calls per extractor and dtype (after one warm-up).
    floor_repeats : int
        Timed memory passes before each extractor's timing.
    crlb_seeds : int
        Re-exposures per scene for the efficiency (speckle off; as many again with speckle on).
    crlb_columns : int
        Flat columns per scene.
    spps : tuple of int
        Render convergence sample counts.
    reference_spp : int
        Reference render of the convergence study.
    mc_seeds : tuple of int
        Monte Carlo seeds per spp.
    noise_seeds : int
        Sensor-noise seeds of the convergence study's noise floor.
    render_repeats : int
        Timed renders each of the full frame and the band.
    scan_frames : int
        Frames of the timed scans (band and naive).
    growth_repeats : int
        Timed calls per size of the cost-growth study.
    widths, heights : tuple of int
        Synthetic frame sizes of the cost-growth study, px.
    """

    repeats: int
    floor_repeats: int
    crlb_seeds: int
    crlb_columns: int
    spps: tuple[int, ...]
    reference_spp: int
    mc_seeds: tuple[int, ...]
    noise_seeds: int
    render_repeats: int
    scan_frames: int
    growth_repeats: int
    widths: tuple[int, ...] = (160, 320, 640, 1280, 2560)
    heights: tuple[int, ...] = (120, 240, 480, 960, 1920)


QUICK = PerfParams(
    repeats=15,
    floor_repeats=60,
    crlb_seeds=40,
    crlb_columns=100,
    spps=(1, 4, 16),
    reference_spp=64,
    mc_seeds=(2, 3),
    noise_seeds=8,
    render_repeats=3,
    scan_frames=20,
    growth_repeats=9,
)
FULL = PerfParams(
    repeats=50,
    floor_repeats=200,
    crlb_seeds=200,
    crlb_columns=200,
    spps=(1, 2, 4, 8, 16, 36, 64),  # multijitter rounds 32 up to 35
    reference_spp=256,
    mc_seeds=(2, 3, 4),
    noise_seeds=20,
    render_repeats=7,
    scan_frames=200,
    growth_repeats=15,
)


# ------------------------------------------------------------------------------------- figures


def _samples(fn: Callable[[], Any], repeats: int) -> list[float]:
    """Wall times of ``repeats`` calls, s."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def _figure(values, unit: str, kind: str = "time") -> dict[str, Any]:
    """A figure with its spread: median, min, max and count of the finite samples.

    ``kind``: ``time`` (varies run to run) or ``error``/``ratio``/``count`` of fixed seeds
    (deterministic for the same code and machine).
    """
    v = [float(x) for x in np.atleast_1d(np.asarray(values, dtype=np.float64)) if math.isfinite(x)]
    if not v:
        return {"value": None, "min": None, "max": None, "n": 0, "unit": unit, "kind": kind}
    return {
        "value": float(statistics.median(v)),
        "min": min(v),
        "max": max(v),
        "n": len(v),
        "unit": unit,
        "kind": kind,
    }


def _ratio_figure(num: Sequence[float], den: Sequence[float], unit: str = "x") -> dict[str, Any]:
    """Ratio of two timed samples: median over median, spread from the extremes of each."""
    num, den = [float(x) for x in num], [float(x) for x in den]
    med = statistics.median(num) / statistics.median(den)
    return {
        "value": med,
        "min": min(num) / max(den),
        "max": max(num) / min(den),
        "n": min(len(num), len(den)),
        "unit": unit,
        "kind": "time",
    }


def _num(x) -> float | None:
    """JSON-friendly float (None for NaN/inf/None)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _slope(sizes: Sequence[float], seconds: Sequence[float]) -> float | None:
    """Least-squares slope of log(time) on log(size)."""
    x, y = np.asarray(sizes, dtype=np.float64), np.asarray(seconds, dtype=np.float64)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(x[ok]), np.log(y[ok]), 1)[0])


# ----------------------------------------------------------------------------------- throughput


def _test_frames() -> dict[str, tuple[np.ndarray, int]]:
    """The speed test's frame as uint8 and as 12-bit data in uint16, with their saturation levels."""
    from extractors import speed

    base = speed.synthetic_frame()
    return {"uint8": (base, 255), "uint16": (base.astype(np.uint16) * 16, 4095)}


def measure_throughput(names: Sequence[str], params: PerfParams) -> list[dict[str, Any]]:
    """Time per frame and ratio to one memory pass, per extractor and dtype.

    The memory pass (``frame.sum(axis=0)`` on the same array) is timed right before each
    extractor, so a change of machine load between extractors does not skew their ratios.

    Returns
    -------
    list of dict
        ``name``, ``dtype``, ``ms_per_frame``, ``floor_ms``, ``floor_ratio``, ``target``,
        ``passed`` (None without a target), ``profiles_per_s``, ``valid_columns``, and the
        samples ``_ms`` / ``_floor_ms`` (lists, ms).
    """
    from extractors import registry, speed

    out = []
    for dtype, (frame, level) in _test_frames().items():
        for name in names:
            ext = registry.load(name)
            res = ext.extract(frame, saturation_level=level)  # warm-up: imports, JIT, caches
            frame.sum(axis=0)
            floor = [1e3 * t for t in _samples(lambda frame=frame: frame.sum(axis=0), params.floor_repeats)]
            ms = [
                1e3 * t
                for t in _samples(
                    lambda ext=ext, frame=frame, level=level: ext.extract(frame, saturation_level=level),
                    params.repeats,
                )
            ]
            med, floor_med = statistics.median(ms), statistics.median(floor)
            target = speed.TARGETS.get(name)
            out.append(
                {
                    "name": name,
                    "dtype": dtype,
                    "ms_per_frame": med,
                    "floor_ms": floor_med,
                    "floor_ratio": med / floor_med,
                    "target": target,
                    "passed": None if target is None else bool(med / floor_med <= target),
                    "profiles_per_s": 1e3 / med,
                    "valid_columns": int(np.isfinite(res.rows).sum()),
                    "_ms": ms,
                    "_floor_ms": floor,
                }
            )
    return out


# --------------------------------------------------------------------------------------- pareto


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates (lower is better in each).

    NaN points are never on the front. Returned in increasing first coordinate.
    """
    pts = [
        (i, float(x), float(y)) for i, (x, y) in enumerate(points) if math.isfinite(x) and math.isfinite(y)
    ]
    front = []
    for i, x, y in pts:
        dominated = any((x2 <= x and y2 <= y) and (x2 < x or y2 < y) for j, x2, y2 in pts if j != i)
        if not dominated:
            front.append((x, i))
    return [i for _, i in sorted(front)]


def measure_pareto(frames: Mapping[str, Any], names: Sequence[str], runner) -> dict[str, Any]:
    """RMS error per segment against ms per frame, per scene, with the Pareto fronts.

    Returns
    -------
    dict
        Per scene: ``points`` (``extractor``, ``ms_per_frame``, ``rms_normal_px``,
        ``rms_saturated_px``, ``mean_abs_normal_mm``, ``valid_normal``, ``valid_saturated``) and
        ``front_normal`` / ``front_saturated`` (extractor names, fastest first).
    """
    from bench.pipeline.suite import score_frame

    out = {}
    for scene_name, frame in frames.items():
        rows, _ = score_frame(frame, names, runner, scene_name)
        by = {(r["extractor"], r["segment"]): r for r in rows}
        points = []
        for name in names:
            normal, sat = by[(name, "normal")], by[(name, "saturated")]
            points.append(
                {
                    "extractor": name,
                    "ms_per_frame": _num(normal["ms_per_frame"]),
                    "rms_normal_px": _num(normal["rms_px"]),
                    "rms_saturated_px": _num(sat["rms_px"]),
                    "mean_abs_normal_mm": _num(normal["mean_abs_mm"]),
                    "valid_normal": _num(normal["valid_rate"]),
                    "valid_saturated": _num(sat["valid_rate"]),
                    "n_saturated": int(sat["n"]),
                }
            )
        fronts = {}
        for seg in ("normal", "saturated"):
            xy = [
                (
                    p["ms_per_frame"] if p["ms_per_frame"] is not None else math.nan,
                    p[f"rms_{seg}_px"] if p[f"rms_{seg}_px"] is not None else math.nan,
                )
                for p in points
            ]
            fronts[f"front_{seg}"] = [points[i]["extractor"] for i in pareto_front(xy)]
        out[scene_name] = {"points": points, **fronts}
    return out


# ----------------------------------------------------------------------------------------- crlb


def _electrons(frame) -> tuple[np.ndarray, np.ndarray]:
    """Mean laser and ambient electrons per pixel of a frame, (H, W) float64 each."""
    k = sensor.electrons_per_radiance(frame.settings)
    laser = np.asarray(frame.laser, dtype=np.float64) * k
    ambient = np.broadcast_to(np.asarray(frame.ambient, dtype=np.float64) * k, laser.shape)
    return laser, ambient


def column_bounds(frame, cols: np.ndarray, settings: sensor.SensorSettings) -> dict[str, np.ndarray]:
    """Fit the line model to the noise-free flat columns and compute their bounds.

    Parameters
    ----------
    frame : bench.pipeline.frame.Frame
    cols : (N,) int
        Columns with exactly one valid crossing.
    settings : SensorSettings
        Sensor whose noise model applies (speckle ignored).

    Returns
    -------
    dict
        ``params`` (N, 4) fitted ``(a, r0, c, b)`` in counts/px; ``estimated`` / ``known`` (N,)
        bound variances, px²; ``residual`` (N,) rms fit residual over the amplitude;
        ``true_rows`` (N,) px.
    """
    laser_e, ambient_e = _electrons(frame)
    expected = sensor.expected_counts_from_electrons(laser_e[:, cols], ambient_e[:, cols], settings)
    true_rows, _ = frame.truth.valid_crossings()
    truth = np.nanmin(true_rows[cols], axis=1)
    H = expected.shape[0]
    start = np.clip(np.rint(truth).astype(np.int64) - FIT_HALF_WINDOW, 0, H - 2 * FIT_HALF_WINDOW - 1)
    local = np.arange(2 * FIT_HALF_WINDOW + 1)
    profiles = expected[start[:, None] + local[None, :], np.arange(cols.size)[:, None]]
    fit = crlb.fit_line(local.astype(np.float64), profiles)
    model = crlb.line_mean(local.astype(np.float64), np.nan_to_num(fit))
    residual = np.sqrt(np.mean((model - profiles) ** 2, axis=1)) / np.abs(fit[:, 0])
    glob = fit.copy()
    glob[:, 1] += start
    noise = crlb.NoiseModel.from_settings(settings)
    bounds = crlb.row_crlb(np.nan_to_num(glob, nan=1.0), noise, rows=start[:, None] + local[None, :])
    bad = ~np.all(np.isfinite(fit), axis=1)
    for key in bounds:
        bounds[key] = np.where(bad, np.nan, bounds[key])
    return {**bounds, "params": glob, "residual": residual, "true_rows": truth}


def _speckle_limits(frame, cols: np.ndarray, loaded=None) -> dict[str, Any]:
    """Speckle-limited row (px) and depth (mm) uncertainty of a frame's sensor and geometry.

    The image-side bound needs only N, M, pitch and lambda; the depth bound divides it by the
    height sensitivity at the flat columns. With a loaded Mitsuba scene the object-side
    ``C lambda / (2 pi sin u sin theta)`` is also evaluated from the geometry (u: lens aperture
    radius over the distance to the laser-plane point; theta: angle between the chief ray and
    the laser sheet).
    """
    from bench.render.radiance import height_sensitivity

    s = frame.settings
    c = float(s.speckle_contrast)
    if loaded is not None:
        cam = loaded.camera
        f_number, magnification, pitch = cam.f_number, cam.magnification, cam.pixel_pitch_um
    else:
        f_number, magnification, pitch = s.f_number, s.magnification, s.pixel_pitch_um
    out: dict[str, Any] = {
        "speckle_contrast": c,
        "wavelength_nm": float(s.wavelength_nm),
        "f_number": float(f_number),
        "magnification": float(magnification),
    }
    true_rows, _ = frame.truth.valid_crossings()
    col = float(np.median(cols))
    row = float(np.nanmedian(np.nanmin(true_rows[cols], axis=1)))
    sens = abs(height_sensitivity(frame.calibration, col, row))
    out["height_sensitivity_px_per_mm"] = sens
    row_px = crlb.speckle_row_limit_px(c, s.wavelength_nm, f_number, magnification, pitch)
    out["speckle_row_px"] = row_px
    out["speckle_depth_mm"] = row_px / sens if sens > 0 else None
    if loaded is not None:
        origin, direction = cam.chief_rays(col, row)
        m = np.asarray(loaded.lasers[0]["to_world"], dtype=np.float64)
        normal = m[:3, 1] / np.linalg.norm(m[:3, 1])
        t = float(normal @ (m[:3, 3] - origin)) / float(normal @ direction)
        sin_theta = abs(float(normal @ direction))
        sin_u = cam.aperture_radius / t
        out.update(
            {
                "sin_u": sin_u,
                "sin_theta": sin_theta,
                "theta_deg": math.degrees(math.asin(sin_theta)),
                "speckle_depth_geometric_mm": crlb.speckle_depth_limit_mm(
                    c, s.wavelength_nm, sin_u, sin_theta
                )
                if c > 0
                else 0.0,
            }
        )
    return out


def measure_crlb(
    frames: Mapping[str, Any], names: Sequence[str], runner, params: PerfParams, loaded: Mapping[str, Any]
) -> dict[str, Any]:
    """Efficiency of every extractor against the Cramér–Rao bound, per scene.

    On up to ``crlb_columns`` flat belt columns (:func:`bench.pipeline.experiments.flat_columns`) the
    frame's radiance is re-exposed ``crlb_seeds`` times with speckle off (shot and read noise only,
    geometry frozen). ``ratio`` = sqrt(mean over columns of the row's variance over seeds) /
    sqrt(mean bound); ``ratio_rms_truth`` uses the rms error against the true row instead (bias
    included). With speckle on (a fresh pattern per seed) the same std is reported beside the
    speckle-limited uncertainty.
    """
    from bench.pipeline.experiments import flat_columns

    out = {}
    for scene_name, frame in frames.items():
        cols = flat_columns(frame, params.crlb_columns)
        if cols.size == 0:
            out[scene_name] = {"skipped": "no flat unsaturated belt columns"}
            continue
        quiet = dataclasses.replace(frame.settings, speckle_contrast=0.0)
        bounds = column_bounds(frame, cols, quiet)
        laser_e, ambient_e = _electrons(frame)
        level = sensor.full_scale(quiet)
        speckled = frame.settings.speckle_contrast > 0
        modes = (("quiet", quiet), ("speckle", frame.settings)) if speckled else (("quiet", quiet),)
        rows = {(m, n): np.full((params.crlb_seeds, cols.size), np.nan) for m, _ in modes for n in names}
        for mode, settings in modes:
            for i in range(params.crlb_seeds):
                image = sensor.apply_electrons(laser_e, ambient_e, settings, seed=FIRST_SEED + i)
                for name in names:
                    outcome = runner.run(name, image, saturation_level=level)
                    if outcome.status == "ok":
                        rows[(mode, name)][i] = outcome.result.rows[cols]
        est = bounds["estimated"]
        ok_cols = np.isfinite(est)
        bound_std = math.sqrt(float(np.mean(est[ok_cols])))
        limits = _speckle_limits(frame, cols, loaded.get(scene_name))
        per = []
        for name in names:
            q = rows[("quiet", name)][:, ok_cols]
            enough = np.isfinite(q).sum(axis=0) >= 2
            std = (
                math.sqrt(float(np.mean(np.nanvar(q[:, enough], axis=0, ddof=1))))
                if enough.any()
                else math.nan
            )
            err = q - bounds["true_rows"][ok_cols][None, :]
            rms = math.sqrt(float(np.nanmean(err * err))) if np.isfinite(err).any() else math.nan
            finite = q[np.isfinite(q)]
            # An estimator that locks to pixel centres has no variance but up to 0.5 px of bias the
            # bound (for unbiased estimators) says nothing about: not rated.
            locked = bool(finite.size and np.mean(np.abs(finite - np.rint(finite)) < 1e-9) > 0.9)
            entry = {
                "extractor": name,
                "std_px": std,
                "rms_truth_px": rms,
                "ratio": None if locked else std / bound_std,
                "ratio_rms_truth": None if locked else rms / bound_std,
                "pixel_locked": locked,
                "detect_rate": float(np.isfinite(q).mean()),
            }
            if speckled:
                s = rows[("speckle", name)][:, ok_cols]
                enough = np.isfinite(s).sum(axis=0) >= 2
                entry["speckle_std_px"] = (
                    math.sqrt(float(np.mean(np.nanvar(s[:, enough], axis=0, ddof=1))))
                    if enough.any()
                    else math.nan
                )
            per.append({k: (_num(v) if isinstance(v, float) else v) for k, v in entry.items()})
        p = bounds["params"][ok_cols]
        out[scene_name] = {
            "columns": int(ok_cols.sum()),
            "seeds": params.crlb_seeds,
            "crlb_std_px": bound_std,
            "crlb_known_std_px": math.sqrt(float(np.mean(bounds["known"][ok_cols]))),
            "line_amplitude_counts": float(np.median(p[:, 0])),
            "line_sigma_px": float(np.median(p[:, 2])),
            "background_counts": float(np.median(p[:, 3])),
            "fit_residual": float(np.median(bounds["residual"][ok_cols])),
            "noise": dataclasses.asdict(crlb.NoiseModel.from_settings(quiet)),
            **limits,
            "extractors": per,
        }
    return out


# --------------------------------------------------------------------------------------- render

_COLD_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from bench.render import radiance as render
from bench.render import scene
loaded = scene.load(scene.resolve(sys.argv[1]))
t1 = time.perf_counter()
_, _, first = render.render_radiance(loaded)
_, _, second = render.render_radiance(loaded, seed=loaded.seed + 1)
print(json.dumps({"import_load_s": t1 - t0, "first_render_s": first, "second_render_s": second}))
"""


def _fresh_process_render(scene_name: str, cold: bool) -> dict[str, Any]:
    """First and second render in a new process; ``cold``: with an empty Dr.Jit kernel cache.

    Dr.Jit keeps compiled kernels under ``$HOME/.drjit``; pointing HOME at an empty folder makes
    every kernel compile again.
    """
    env = dict(os.environ)
    with tempfile.TemporaryDirectory(prefix="laserbench-perf-home-") as home:
        if cold:
            env["HOME"] = home
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _COLD_SCRIPT, scene_name],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
            cwd=Path(__file__).resolve().parents[2],
        )
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": tail[-300:]}
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["process_s"] = wall
    return res


def measure_render(scene_name: str, loaded, frame, params: PerfParams, first_render_s: float | None) -> dict:
    """Convergence, full frame vs band, cold / first / warm / cached times of one Mitsuba scene."""
    from bench.harness.perf_render import render_convergence
    from bench.pipeline import cache
    from bench.pipeline.frame import frame_key
    from bench.render import radiance as render
    from bench.render.scene import resolve

    conv = render_convergence(
        scene_name,
        spps=params.spps,
        reference_spp=params.reference_spp,
        noise_seeds=params.noise_seeds,
        mc_seeds=params.mc_seeds,
        loaded=loaded,
    )
    band = render.laser_band(loaded)
    render.render_radiance(loaded)  # warm both kernels before timing
    full = [render.render_radiance(loaded, seed=10 + i)[2] for i in range(params.render_repeats)]
    band_s = None
    if band is not None:
        render.render_radiance(loaded, band=band, background_spp=0)
        band_s = [
            render.render_radiance(loaded, seed=10 + i, band=band, background_spp=0)[2]
            for i in range(params.render_repeats)
        ]
    cold = _fresh_process_render(scene_name, cold=True)
    fresh = _fresh_process_render(scene_name, cold=False)
    with tempfile.TemporaryDirectory(prefix="laserbench-perf-cache-") as root:
        key = frame_key(resolve(scene_name), spp=frame.meta.get("spp"), seed=frame.meta.get("seed"))
        cached = {}
        for compress in (True, False):
            cache.store(key, frame, root=root, compress=compress)
            cache.load(key, root=root)
            cached["compressed" if compress else "uncompressed"] = _samples(
                lambda: cache.load(key, root=root), params.render_repeats
            )
    return {
        "scene": scene_name,
        "spp": loaded.spp,
        "convergence": conv,
        "band_rows": list(band) if band else None,
        "full_s": full,
        "band_s": band_s,
        "first_call_in_process_s": first_render_s,
        "cold_process": cold,
        "fresh_process": fresh,
        "cached_load_s": cached,
    }


# ----------------------------------------------------------------------------------------- scan


def measure_scan(source, frames: int) -> dict[str, Any]:
    """Band scan (cold cache, then all hits) against the naive full-frame path, same frames.

    Both paths are warmed first (kernels, JIT) in throw-away caches, so the timed runs compare
    steady-state costs. ``seconds`` / ``naive_seconds`` are the whole ``run_scan`` calls (scene
    load included). A path that fails after its frames (e.g. a height the range image cannot hold)
    keeps its time, with its error recorded instead of its scores.
    """
    from bench.pipeline.scan import run_scan

    def scan(cache_root, n=frames, **kw):
        return run_scan(
            source,
            frames=n,
            step_mm=None,
            extractor=SCAN_EXTRACTOR,
            threshold=SCAN_THRESHOLD,
            cache_root=cache_root,
            **kw,
        )

    def timed(**kw):
        t0 = time.perf_counter()
        try:
            res, err = scan(**kw), None
        except ValueError as exc:
            res, err = None, str(exc).splitlines()[0]
        return res, err, time.perf_counter() - t0

    with tempfile.TemporaryDirectory(prefix="laserbench-perf-scan-") as tmp:
        scan(Path(tmp) / "w", n=2)
        scan(Path(tmp) / "w", n=1, full_frame=True)
        # The interreflection probe is a once-per-scene measurement, warmed like the kernels.
        if (Path(tmp) / "w" / "probes").is_dir():
            shutil.copytree(Path(tmp) / "w" / "probes", Path(tmp) / "c" / "probes")
        stamps: list[float] = []
        band, band_err, seconds = timed(
            cache_root=Path(tmp) / "c", progress=lambda k, n: stamps.append(time.perf_counter())
        )
        again, _, cached_seconds = timed(cache_root=Path(tmp) / "c")
        naive_stamps: list[float] = []
        naive, naive_err, naive_seconds = timed(
            cache_root=Path(tmp) / "n",
            full_frame=True,
            progress=lambda k, n: naive_stamps.append(time.perf_counter()),
        )
    per_frame = np.diff(np.asarray(stamps)) if len(stamps) > 1 else np.asarray([])
    # Frames 2..N: the per-frame cost without the one-time scene load and range-image assembly.
    steady = stamps[-1] - stamps[0] if len(stamps) > 1 else None
    naive_steady = naive_stamps[-1] - naive_stamps[0] if len(naive_stamps) > 1 else None

    def score(res, key):
        return None if res is None else _num(res.scores.get(key))

    return {
        "scene": source.name,
        "extractor": SCAN_EXTRACTOR,
        "threshold_counts": SCAN_THRESHOLD,
        "frames": frames,
        "seconds": seconds,
        "frames_per_s": frames / seconds,
        "naive_seconds": naive_seconds,
        "naive_frames_per_s": frames / naive_seconds,
        "speedup": naive_seconds / seconds,
        "steady_seconds": steady,
        "naive_steady_seconds": naive_steady,
        "steady_speedup": naive_steady / steady if steady and naive_steady else None,
        "cached_seconds": cached_seconds,
        "cached_frames_per_s": frames / cached_seconds,
        "cache_hits": None if again is None else int(again.timings["cache_hits"]),
        "mean_abs_mm": score(band, "mean_abs_mm"),
        "naive_mean_abs_mm": score(naive, "mean_abs_mm"),
        "coverage": score(band, "coverage"),
        "naive_coverage": score(naive, "coverage"),
        "errors": {"band": band_err, "naive": naive_err},
        "band_rows": None if band is None else band.timings.get("band_rows"),
        "timings": {
            "band": None if band is None else band.timings,
            "naive": None if naive is None else naive.timings,
        },
        "_per_frame_s": [float(x) for x in per_frame],
        "_stamps_s": [float(s - stamps[0]) for s in stamps] if stamps else [],
    }


# ------------------------------------------------------------------------------------- main job


def measure_main_job(scene_name: str, extractor: str = "cog") -> dict[str, Any]:
    """``laserbench run SCENE --extractors EXTRACTOR`` twice, each in a fresh process, with one new
    render cache: cold (render, truth, extraction, report) then warm (all of it from the caches).
    The Dr.Jit kernel cache on disk is left as it is (warm on a used machine)."""
    root = Path(__file__).resolve().parents[2]
    seconds = []
    with tempfile.TemporaryDirectory(prefix="laserbench-perf-run-") as tmp:
        env = {**os.environ, "LASERBENCH_CACHE": str(Path(tmp) / "cache"), "CI": "1"}
        command = [sys.executable, "-m", "bench.cli", "run", scene_name, "--out", str(Path(tmp) / "out")]
        command += ["--extractors", extractor]
        for _ in range(2):
            t0 = time.perf_counter()
            proc = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env, cwd=root)
            seconds.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
                return {"scene": scene_name, "extractor": extractor, "error": tail[-300:]}
    return {
        "scene": scene_name,
        "extractor": extractor,
        "cold_s": seconds[0],
        "warm_s": seconds[1],
        "speedup": seconds[0] / seconds[1],
    }


# --------------------------------------------------------------------------------------- growth


def _sized_frame(height: int, width: int) -> np.ndarray:
    """The speed test's frame widened by tiling columns, or heightened by background rows / cropped."""
    from extractors import speed

    base = speed.synthetic_frame()
    H, W = base.shape
    if width != W:
        base = np.tile(base, (1, -(-width // W)))[:, :width]
    if height < H:
        top = (H - height) // 2  # the line stays within rows 190..290 of the 480
        return np.ascontiguousarray(base[top : top + height])
    pad = height - H
    background = base[:150]  # rows above the line: background and noise only
    above = np.resize(background, (pad // 2, base.shape[1]))
    below = np.resize(background, (pad - pad // 2, base.shape[1]))
    return np.ascontiguousarray(np.vstack([above, base, below]))


def measure_growth(
    names: Sequence[str], params: PerfParams, scan: Mapping[str, Any] | None
) -> dict[str, Any]:
    """Extraction time against width and height, and scan time against frames, with slopes."""
    from extractors import registry

    out: dict[str, Any] = {"width": {}, "height": {}}
    for axis, sizes in (("width", params.widths), ("height", params.heights)):
        for name in names:
            ext = registry.load(name)
            series = []
            for size in sizes:
                frame = _sized_frame(480, size) if axis == "width" else _sized_frame(size, 640)
                ext.extract(frame, saturation_level=255)
                ms = [
                    1e3 * t
                    for t in _samples(
                        lambda e=ext, f=frame: e.extract(f, saturation_level=255), params.growth_repeats
                    )
                ]
                series.append({"size": int(size), "ms": statistics.median(ms), "_ms": ms})
            sizes_ms = [p["size"] for p in series], [p["ms"] for p in series]
            out[axis][name] = {
                "points": series,
                "slope": _slope(*sizes_ms),
                # Fixed per-call costs dominate small frames: the largest three show the growth.
                "slope_large": _slope(sizes_ms[0][-3:], sizes_ms[1][-3:]),
            }
    if scan and len(scan.get("_stamps_s", [])) > 2:
        stamps = np.asarray(scan["_stamps_s"])  # time after frame 1 at the end of frame k
        k = np.arange(1, stamps.size)  # frames after the first
        out["frames"] = {
            "scene": scan["scene"],
            "frames": k.tolist(),
            "seconds": stamps[1:].tolist(),
            "slope": _slope(k, stamps[1:]),
            "note": "cumulative time of frames 2..k of the band scan (set-up and first frame excluded)",
        }
    return out


# ----------------------------------------------------------------------------------------- run


def _trusted_names() -> list[str]:
    from extractors import registry

    return [n for n in registry.available() if registry.is_trusted(n)]


def run_perf(
    out: str | os.PathLike,
    *,
    quick: bool = False,
    scenes: Sequence[str] = ("profile_target", "textbook_profile"),
    extractors: Sequence[str] | None = None,
    frames: int | None = None,
    sections: Iterable[str] = SECTIONS,
    params: PerfParams | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the harness and write ``perf.json``, ``perf.md`` and the plots into ``out``.

    Parameters
    ----------
    out : path
        Output folder (created).
    quick : bool
        Use :data:`QUICK` instead of :data:`FULL` (ignored when ``params`` is given).
    scenes : sequence of str
        Scene names or paths; the first Mitsuba scene also gives the render and scan figures.
    extractors : sequence of str or None
        Extractors (default: every trusted, i.e. built-in, one).
    frames : int or None
        Overrides ``params.scan_frames``.
    sections : iterable of str
        Subset of :data:`SECTIONS` to run.
    params : PerfParams or None
    progress : callable(str) or None
        Told the stage being measured.

    Returns
    -------
    dict
        The document written to ``perf.json``.
    """
    from bench.pipeline.frame import produce_frame, versions
    from bench.pipeline.suite import git_commit, machine
    from bench.render import scene as scene_mod

    t_start = time.perf_counter()
    params = params or (QUICK if quick else FULL)
    if frames is not None:
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 3:
            raise ValueError(f"frames must be an int >= 3, got {frames!r}")
        params = dataclasses.replace(params, scan_frames=frames)
    sections = tuple(sections)
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        raise ValueError(f"sections: unknown {', '.join(unknown)}; choose from {', '.join(SECTIONS)}")
    names = list(extractors) if extractors is not None else _trusted_names()
    if not names:
        raise ValueError("extractors: none to measure")
    say = progress or (lambda message: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sources = [scene_mod.resolve(s) for s in scenes]
    timings: dict[str, float] = {}
    doc: dict[str, Any] = {
        "format": 1,
        "quick": bool(quick),
        "machine": machine(),
        "commit": git_commit(),
        "versions": versions(),
        "parameters": {
            **dataclasses.asdict(params),
            "scenes": [s.name for s in sources],
            "extractors": names,
        },
    }

    def stage(name):
        say(name)
        timings[name] = time.perf_counter()

    def done(name):
        timings[name] = time.perf_counter() - timings[name]

    from extractors import registry

    # Third-party plugins run only crash-isolated (runner); direct timing is for the built-ins.
    direct = [n for n in names if registry.is_trusted(n)]
    throughput = []
    if "throughput" in sections:
        stage("throughput")
        throughput = measure_throughput(direct, params)
        done("throughput")

    frames_by_scene: dict[str, Any] = {}
    loaded: dict[str, Any] = {}
    first_render: dict[str, float] = {}
    needs_frames = {"pareto", "crlb", "render"} & set(sections)
    if needs_frames:
        stage("frames")
        for src in sources:
            frame = produce_frame(src)
            frames_by_scene[src.name] = frame
            if src.kind != "analytic":
                first_render[src.name] = float(frame.meta["timings_s"]["render"])
                loaded[src.name] = scene_mod.load(src)
        done("frames")
    mitsuba_scene = next((s for s in sources if s.kind != "analytic"), None)

    if {"pareto", "crlb"} & set(sections):
        from bench.pipeline.runner import ExtractorRunner

        with ExtractorRunner(names) as runner:
            if "pareto" in sections:
                stage("pareto")
                doc["pareto"] = measure_pareto(frames_by_scene, names, runner)
                done("pareto")
            if "crlb" in sections:
                stage("crlb")
                doc["crlb"] = measure_crlb(frames_by_scene, names, runner, params, loaded)
                done("crlb")

    if "render" in sections:
        if mitsuba_scene is None:
            doc["render"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("render")
            n = mitsuba_scene.name
            doc["render"] = measure_render(n, loaded[n], frames_by_scene[n], params, first_render.get(n))
            done("render")

    scan = None
    if "scan" in sections:
        if mitsuba_scene is None:
            doc["scan"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("scan")
            scan = measure_scan(mitsuba_scene, params.scan_frames)
            doc["scan"] = scan
            done("scan")

    if "main_job" in sections:
        if mitsuba_scene is None:
            doc["main_job"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            stage("main_job")
            doc["main_job"] = measure_main_job(mitsuba_scene.name)
            done("main_job")

    if "sweep" in sections:
        if mitsuba_scene is None:
            doc["sweep"] = {"skipped": "no Mitsuba scene among the scenes"}
        else:
            from bench.harness.perf_sweep import measure_sweep

            stage("sweep")
            doc["sweep"] = measure_sweep(mitsuba_scene.name, seeds=2 if quick else 6, variants=not quick)
            done("sweep")

    if "growth" in sections:
        stage("growth")
        doc["growth"] = measure_growth([n for n in GROWTH_EXTRACTORS if n in direct], params, scan)
        done("growth")

    doc["reference_scene"] = sources[0].name
    doc["extractors"] = _extractor_entries(throughput, doc, names, sources[0].name)
    doc["figures"] = _figures(doc, throughput)
    doc["stage_seconds"] = timings
    doc["total_seconds"] = time.perf_counter() - t_start
    say("writing")
    plots = _write_plots(out, doc)
    doc["plots"] = plots
    imageio.write_json(out / "perf.json", _public(doc))
    imageio.write_text(out / "perf.md", perf_markdown(doc))
    return _public(doc)


def _public(obj):
    """Drop private sample lists (keys starting with ``_``) from nested dicts."""
    if isinstance(obj, dict):
        return {k: _public(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list):
        return [_public(v) for v in obj]
    return obj


def _extractor_entries(throughput, doc, names, reference) -> list[dict[str, Any]]:
    """The ``extractors`` list: throughput per dtype, errors and efficiency on the reference scene (uint8)."""
    pareto = {p["extractor"]: p for p in doc.get("pareto", {}).get(reference, {}).get("points", [])}
    bound = {e["extractor"]: e for e in doc.get("crlb", {}).get(reference, {}).get("extractors", [])}
    timed = {(t["name"], t["dtype"]): t for t in throughput}
    dtypes = sorted({t["dtype"] for t in throughput}, key=lambda d: d != "uint8") or ["uint8"]
    out = []
    for dtype in dtypes:
        for name in names:
            t = timed.get((name, dtype), {})
            scored = dtype == "uint8"  # the scenes are 8-bit: errors belong to the uint8 entry
            out.append(
                {
                    "name": name,
                    "dtype": dtype,
                    "ms_per_frame": _num(t.get("ms_per_frame")),
                    "floor_ms": _num(t.get("floor_ms")),
                    "floor_ratio": _num(t.get("floor_ratio")),
                    "target": t.get("target"),
                    "passed": t.get("passed"),
                    "profiles_per_s": _num(t.get("profiles_per_s")),
                    "scene": reference if scored else None,
                    "rms_normal_px": pareto.get(name, {}).get("rms_normal_px") if scored else None,
                    "rms_saturated_px": pareto.get(name, {}).get("rms_saturated_px") if scored else None,
                    "crlb_ratio": bound.get(name, {}).get("ratio") if scored else None,
                }
            )
    return out


def _figures(doc, throughput) -> dict[str, dict[str, Any]]:
    """Every comparable figure with its spread, keyed ``section/.../name``."""
    fig: dict[str, dict[str, Any]] = {}
    for t in throughput:
        key = f"throughput/{t['name']}/{t['dtype']}"
        fig[f"{key}/ms_per_frame"] = _figure(t["_ms"], "ms")
        fig[f"{key}/floor_ratio"] = _ratio_figure(t["_ms"], t["_floor_ms"])
    for scene_name, sec in doc.get("pareto", {}).items():
        for p in sec["points"]:
            for k in ("rms_normal_px", "rms_saturated_px"):
                fig[f"pareto/{scene_name}/{p['extractor']}/{k}"] = _figure(
                    [p[k]] if p[k] is not None else [], "px", "error"
                )
    for scene_name, sec in doc.get("crlb", {}).items():
        for e in sec.get("extractors", []):
            fig[f"crlb/{scene_name}/{e['extractor']}/ratio"] = _figure(
                [e["ratio"]] if e["ratio"] else [], "x", "ratio"
            )
    r = doc.get("render", {})
    if "full_s" in r:
        fig["render/full_frame_s"] = _figure(r["full_s"], "s")
        if r.get("band_s"):
            fig["render/band_s"] = _figure(r["band_s"], "s")
            fig["render/full_over_band"] = _ratio_figure(r["full_s"], r["band_s"])
        for mode, samples in r["cached_load_s"].items():
            fig[f"render/cached_load_{mode}_s"] = _figure(samples, "s")
        for row in r["convergence"]["rows"]:
            fig[f"render/convergence/spp{row['spp']}/seconds"] = _figure(row["seconds_all"], "s")
            fig[f"render/convergence/spp{row['spp']}/mc_sigma_px"] = _figure(
                [row["mc_sigma_px"]], "px", "error"
            )
        for mode in ("cold_process", "fresh_process"):
            if "first_render_s" in r[mode]:
                fig[f"render/{mode}_first_render_s"] = _figure([r[mode]["first_render_s"]], "s")
    s = doc.get("scan", {})
    if "seconds" in s:
        fig["scan/seconds"] = _figure([s["seconds"]], "s")
        fig["scan/naive_seconds"] = _figure([s["naive_seconds"]], "s")
        fig["scan/ms_per_frame"] = _figure([1e3 * x for x in s.get("_per_frame_s", [])], "ms")
        fig["scan/mean_abs_mm"] = _figure([s["mean_abs_mm"]], "mm", "error")
        fig["scan/naive_mean_abs_mm"] = _figure([s["naive_mean_abs_mm"]], "mm", "error")
    m = doc.get("main_job", {})
    if "speedup" in m:
        fig["main_job/cold_s"] = _figure([m["cold_s"]], "s")
        fig["main_job/warm_s"] = _figure([m["warm_s"]], "s")
    for axis in ("width", "height"):
        for name, g in doc.get("growth", {}).get(axis, {}).items():
            for p in g["points"]:
                fig[f"growth/{axis}/{name}/{p['size']}/ms"] = _figure(p["_ms"], "ms")
    return fig


# ----------------------------------------------------------------------------------------- report


def _f(x, digits: int = 3, suffix: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x}{suffix}"
    return f"{x:.{digits}f}{suffix}"


#: Table columns holding text (left-aligned); every other column but the first is numeric.
_TEXT_HEADERS = frozenset({"dtype", "target", "note", "points", "ratio range", "significant", "unit", "path"})


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    align = ["---" if i == 0 or h in _TEXT_HEADERS else "---:" for i, h in enumerate(header)]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


SIGNIFICANCE_RULE = (
    "`laserbench perf compare OLD NEW` gives NEW / OLD per figure (medians). A timed figure keeps "
    "its min, median and max over repeats; its change is **significant** only when the two ranges "
    "do not overlap, i.e. the ratio's own range [min_new / max_old, max_new / min_old] excludes 1 "
    "(both runs need at least 2 samples; a figure timed once is never called significant). Error "
    "and efficiency figures come from fixed seeds and are deterministic on one machine: any change "
    f"beyond a relative {DETERMINISTIC_TOLERANCE:g} is significant."
)


def perf_markdown(doc: Mapping[str, Any]) -> str:
    """The human-readable report ``perf.md``."""
    p = doc["parameters"]
    m = doc["machine"]
    lines = [
        "# Performance: run time against error\n",
        f"Machine `{m.get('node')}` ({m.get('machine')}, {m.get('cpus')} CPUs, {m.get('system')}), commit "
        f"`{doc.get('commit')}`, {'quick' if doc.get('quick') else 'full'} run in "
        f"{doc.get('total_seconds', 0):.0f} s. "
        f"Repeats: {p['repeats']} timed calls per extractor, {p['floor_repeats']} memory passes, "
        f"{p['crlb_seeds']} re-exposures on up to {p['crlb_columns']} flat columns, spp {list(p['spps'])} "
        f"(reference {p['reference_spp']}, MC seeds {list(p['mc_seeds'])}), {p['render_repeats']} timed "
        "renders, "
        f"{p['scan_frames']} scan frames, {p['growth_repeats']} calls per growth size. "
        "Versions: " + ", ".join(f"{k} {v}" for k, v in doc["versions"].items()) + ".\n",
    ]
    ex = doc.get("extractors", [])
    if any(e["ms_per_frame"] is not None for e in ex):
        ref = doc.get("reference_scene")
        lines.append("## Extractor throughput and error\n")
        lines.append(
            "Time per 640 x 480 frame on the synthetic frame of `extractors/speed.py` (uint8; uint16 holds "
            "the "
            "same frame x 16 as 12-bit data), median of the repeats, extractor called directly. `x floor` = "
            "that time over one memory pass `frame.sum(axis=0)` over the same frame, timed just before. "
            f"Errors and efficiency are on `{ref}` (uint8 rows): RMS of extracted minus true row on the "
            "normal "
            "and saturated segments, and `x CRLB` (see below).\n"
        )
        rows = []
        for e in ex:
            target = "" if e["target"] is None else f"≤ {e['target']:g} ({'pass' if e['passed'] else 'FAIL'})"
            rows.append(
                [
                    e["name"],
                    e["dtype"],
                    _f(e["ms_per_frame"]),
                    _f(e["floor_ratio"], 2),
                    target,
                    _f(e["profiles_per_s"], 0),
                    _f(e["rms_normal_px"]),
                    _f(e["rms_saturated_px"]),
                    _f(e["crlb_ratio"], 2),
                ]
            )
        lines.append(
            _table(
                [
                    "extractor",
                    "dtype",
                    "ms/frame",
                    "x floor",
                    "target",
                    "profiles/s",
                    "rms normal px",
                    "rms sat. px",
                    "x CRLB",
                ],
                rows,
            )
        )
    for scene_name, sec in doc.get("pareto", {}).items():
        lines.append(f"## Time against error: {scene_name}\n")
        lines.append(
            "ms per frame through the extractor runner on the scene's frame (median of 5) against RMS row "
            "error; "
            "`*` marks the Pareto front (no other extractor is both faster and more accurate) of each "
            "segment. "
            f"Fronts: normal {', '.join(sec['front_normal']) or '–'}; saturated "
            f"{', '.join(sec['front_saturated']) or '–'}.\n"
        )
        rows = []
        for pt in sec["points"]:
            n = pt["extractor"]
            rows.append(
                [
                    n,
                    _f(pt["ms_per_frame"]),
                    _f(pt["rms_normal_px"]) + (" *" if n in sec["front_normal"] else ""),
                    _f(pt["rms_saturated_px"]) + (" *" if n in sec["front_saturated"] else ""),
                    _f(pt["mean_abs_normal_mm"], 4),
                    _f(None if pt["valid_saturated"] is None else 100 * pt["valid_saturated"], 1, " %"),
                ]
            )
        lines.append(
            _table(
                [
                    "extractor",
                    "ms/frame",
                    "rms normal px",
                    "rms saturated px",
                    "mean abs normal mm",
                    "valid saturated",
                ],
                rows,
            )
        )
    if doc.get("crlb"):
        lines.append("## The physical limit (Cramér–Rao bound)\n")
        lines.append(
            "On flat belt columns a pixel-integrated Gaussian line (amplitude a, centre r0, sigma c, "
            "background b) "
            "is fitted to the noise-free counts; the bound is the r0 element of the inverse Fisher matrix "
            "with "
            "per-pixel variance gain² (electrons + read²) + 1/12 count² (`bench/model/crlb.py`), nuisance "
            "parameters "
            "estimated (`known`: a, c, b known). The frame's radiance is re-exposed with fresh shot and "
            "read noise "
            "per seed, speckle off, geometry frozen; `x CRLB` = the row's std over seeds (averaged as rms "
            "over "
            "columns) over the bound's std; `rms/CRLB` uses the error against the true row instead (bias "
            "included). "
            "With speckle on (fresh pattern per seed) the std is shown beside the speckle-limited "
            "uncertainty "
            "C λ / (2π sin u′) on the sensor (δz = C λ / (2π sin u sin θ) in depth). "
            f"Target: the best extractor ≤ {CRLB_TARGET:g} x CRLB.\n"
        )
        for scene_name, sec in doc["crlb"].items():
            if "skipped" in sec:
                lines.append(f"**{scene_name}**: skipped ({sec['skipped']}).\n")
                continue
            best = min((e for e in sec["extractors"] if e["ratio"]), key=lambda e: e["ratio"], default=None)
            verdict = "–"
            if best is not None:
                passed = "pass" if best["ratio"] <= CRLB_TARGET else "FAIL"
                verdict = f"{best['extractor']} {best['ratio']:.2f} x ({passed})"
            geo = ""
            if "sin_theta" in sec:
                geo = (
                    f" Geometry: sin u = {sec['sin_u']:.4f}, θ = {sec['theta_deg']:.1f}°, "
                    f"δz = {_f(sec['speckle_depth_geometric_mm'], 4)} mm."
                )
            lines.append(
                f"**{scene_name}**: {sec['columns']} columns, {sec['seeds']} seeds; fitted a = "
                f"{sec['line_amplitude_counts']:.1f} "
                f"counts, c = {sec['line_sigma_px']:.3f} px, b = {sec['background_counts']:.1f} counts (fit "
                "residual "
                f"{100 * sec['fit_residual']:.2f} % of a). CRLB std {sec['crlb_std_px']:.4f} px (known "
                "nuisance "
                f"{sec['crlb_known_std_px']:.4f} px). Speckle C = {sec['speckle_contrast']:g}: limit "
                f"{sec['speckle_row_px']:.4f} px on the sensor, {_f(sec['speckle_depth_mm'], 4)} mm in depth "
                f"(sensitivity {sec['height_sensitivity_px_per_mm']:.3f} px/mm).{geo} Best: {verdict}.\n"
            )
            rows = [
                [
                    e["extractor"],
                    _f(e["std_px"], 4),
                    _f(e["ratio"], 2),
                    _f(e["rms_truth_px"], 4),
                    _f(e["ratio_rms_truth"], 2),
                    _f(e.get("speckle_std_px"), 4),
                    _f(100 * e["detect_rate"], 1, " %"),
                ]
                for e in sec["extractors"]
            ]
            lines.append(
                _table(
                    [
                        "extractor",
                        "std px",
                        "x CRLB",
                        "rms truth px",
                        "rms/CRLB",
                        "std speckle on px",
                        "detected",
                    ],
                    rows,
                )
            )
    r = doc.get("render", {})
    if "full_s" in r:
        conv = r["convergence"]
        lines.append(f"## Rendering: {r['scene']}\n")
        lines.append(
            f"Convergence: each spp rendered with seeds {list(p['mc_seeds'])}; the noise-free frame's `cog` "
            "rows on "
            f"the normal segment against those of a {conv['reference_spp']}-spp reference (robust sigma, "
            "outliers > 0.5 px "
            f"counted apart); the sensor-noise floor (row std over {p['noise_seeds']} noise seeds) is "
            f"{conv['sensor_noise_std_px']:.4f} px.\n"
        )
        rows = [
            [
                str(row["spp"]),
                _f(row["mc_sigma_px"], 4),
                _f(row["mc_sigma_px"] / conv["sensor_noise_std_px"], 2),
                _f(100 * row["outlier_share"], 2, " %"),
                _f(row["seconds"]),
            ]
            for row in conv["rows"]
        ]
        lines.append(_table(["spp", "MC sigma px", "/ sensor noise", "outliers", "s/frame"], rows))
        band = r.get("band_s")
        cold, fresh = r["cold_process"], r["fresh_process"]
        rows = [
            ["full frame, warm", _f(statistics.median(r["full_s"])), f"{r['spp']} spp, 640 x 480"],
            [
                "band only, warm",
                _f(statistics.median(band)) if band else "–",
                f"rows {r['band_rows']}, background not rendered" if band else "no band",
            ],
            [
                "first render in this process",
                _f(r.get("first_call_in_process_s")),
                "kernel cache on disk may be warm",
            ],
            [
                "fresh process, warm kernel cache",
                _f(fresh.get("first_render_s")),
                f"second call {_f(fresh.get('second_render_s'))} s; process {_f(fresh.get('process_s'), 1)} "
                "s",
            ],
            [
                "fresh process, empty kernel cache (cold)",
                _f(cold.get("first_render_s")),
                f"second call {_f(cold.get('second_render_s'))} s; process {_f(cold.get('process_s'), 1)} s",
            ],
        ]
        for mode, samples in r["cached_load_s"].items():
            rows.append(
                [
                    f"cached frame ({mode}), bench.pipeline.cache.load",
                    _f(statistics.median(samples), 4),
                    "no render",
                ]
            )
        lines.append("\n" + _table(["render", "s/frame", "note"], rows))
    s = doc.get("scan", {})
    if "seconds" in s:
        lines.append(f"## Scan: {s['scene']}\n")
        lines.append(
            f"`run_scan` with `{s['extractor']}`, {s['frames']} frames, both paths warmed first; whole "
            "calls timed "
            "(scene load included). Band: only the laser band rendered and searched, per-frame cache empty; "
            "cached: the same scan again (all hits); naive: `full_frame=True`.\n"
        )
        rows = [
            [
                "band",
                _f(s["seconds"], 2),
                _f(s["frames_per_s"], 2),
                "1.00",
                _f(s["mean_abs_mm"], 4),
                _f(s["coverage"], 4),
            ],
            [
                "cached",
                _f(s["cached_seconds"], 2),
                _f(s["cached_frames_per_s"], 2),
                _f(s["seconds"] / s["cached_seconds"], 2),
                _f(s["mean_abs_mm"], 4),
                _f(s["coverage"], 4),
            ],
            [
                "naive",
                _f(s["naive_seconds"], 2),
                _f(s["naive_frames_per_s"], 2),
                _f(s["seconds"] / s["naive_seconds"], 2),
                _f(s["naive_mean_abs_mm"], 4),
                _f(s["naive_coverage"], 4),
            ],
        ]
        lines.append(_table(["path", "s", "frames/s", "speed vs band", "mean abs mm", "coverage"], rows))
        lines.append(
            f"\nThe band path is {s['speedup']:.2f} x faster than the naive path over whole calls, "
            f"{_f(s.get('steady_speedup'), 2)} x per frame in steady state (frames 2..{s['frames']}: "
            f"{_f(s.get('steady_seconds'), 2)} s against {_f(s.get('naive_steady_seconds'), 2)} s). "
            f"Peak threshold {s['threshold_counts']:g} counts on both paths (the naive path searches whole "
            "columns, where the default noise threshold reads ambient-lit shadow edges as lines).\n"
        )
        if any((s.get("errors") or {}).values()):
            lines.append(f"Failures: {s['errors']}.\n")
    m = doc.get("main_job", {})
    if "speedup" in m or "error" in m:
        lines.append(f"## Main job: {m['scene']}\n")
        if "error" in m:
            lines.append(f"Failed: {m['error']}\n")
        else:
            lines.append(
                f"`laserbench run {m['scene']} --extractors {m['extractor']}` in a fresh process, twice with "
                f"one new render cache: cold {m['cold_s']:.2f} s (render, truth, extraction, report), warm "
                f"{m['warm_s']:.2f} s (everything from the caches, no Mitsuba import): "
                f"{m['speedup']:.1f} x.\n"
            )
    g = doc.get("growth", {})
    if g.get("width") or g.get("frames"):
        lines.append("## Cost growth\n")
        lines.append(
            "Log-log slope of time against image width (480 rows; the speed frame tiled), height (640 "
            "columns; "
            "background rows added or the frame cropped) and scan frames (expected ≈ 1; fixed per-call costs "
            "pull small sizes up and the slope down).\n"
        )
        rows = []
        for axis in ("width", "height"):
            for name, series in g.get(axis, {}).items():
                pts = ", ".join(f"{q['size']}: {q['ms']:.2f}" for q in series["points"])
                rows.append(
                    [
                        f"{name} vs {axis}",
                        _f(series["slope"], 2),
                        _f(series.get("slope_large"), 2),
                        pts + " ms",
                    ]
                )
        if g.get("frames"):
            fr = g["frames"]
            rows.append(
                [
                    "scan vs frames",
                    _f(fr["slope"], 2),
                    "",
                    f"{fr['frames'][-1]} frames after the first: {fr['seconds'][-1]:.2f} s",
                ]
            )
        lines.append(_table(["series", "slope", "slope, 3 largest", "points"], rows))
    if doc.get("sweep"):
        from bench.harness.perf_sweep import sweep_markdown

        lines += sweep_markdown(doc["sweep"])
    lines.append("## Comparing runs\n")
    lines.append(SIGNIFICANCE_RULE + "\n")
    if doc.get("plots"):
        lines.append("## Plots\n")
        lines += [f"![{Path(q).stem}]({q})\n" for q in doc["plots"]]
    return "\n".join(lines)


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    imageio._write_bytes_atomic(path, buf.getvalue())


def _write_plots(out: Path, doc: Mapping[str, Any]) -> list[str]:
    """Matplotlib (Agg) PNGs of the sections present; returns their file names."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    written = []
    ex = [e for e in doc.get("extractors", []) if e["floor_ratio"] is not None]
    if ex:
        fig, ax = plt.subplots(figsize=(8, 3.5))
        names = sorted({e["name"] for e in ex})
        for k, dtype in enumerate(sorted({e["dtype"] for e in ex})):
            vals = {e["name"]: e["floor_ratio"] for e in ex if e["dtype"] == dtype}
            ax.bar(
                np.arange(len(names)) + 0.4 * k - 0.2, [vals.get(n, np.nan) for n in names], 0.4, label=dtype
            )
        for n, t in ((e["name"], e["target"]) for e in ex if e["target"] and e["dtype"] == "uint8"):
            i = names.index(n)
            ax.hlines(t, i - 0.45, i + 0.45, colors="k", linestyles="--")
        ax.set_xticks(range(len(names)), names, rotation=30)
        ax.set_yscale("log")
        ax.set_ylabel("time / memory pass")
        ax.set_title("Extractor throughput (dashed: target)")
        ax.legend()
        _save(fig, out / "throughput.png")
        plt.close(fig)
        written.append("throughput.png")
    if doc.get("pareto"):
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
        for ax, seg in zip(axes, ("normal", "saturated"), strict=True):
            for (scene_name, sec), marker in zip(doc["pareto"].items(), "os^v", strict=False):
                pts = [q for q in sec["points"] if q["ms_per_frame"] and q[f"rms_{seg}_px"]]
                ax.scatter(
                    [q["ms_per_frame"] for q in pts],
                    [q[f"rms_{seg}_px"] for q in pts],
                    marker=marker,
                    label=scene_name,
                )
                for q in pts:
                    ax.annotate(q["extractor"], (q["ms_per_frame"], q[f"rms_{seg}_px"]), fontsize=7)
                front = [next(q for q in pts if q["extractor"] == n) for n in sec[f"front_{seg}"]]
                if front:
                    ax.step(
                        [q["ms_per_frame"] for q in front],
                        [q[f"rms_{seg}_px"] for q in front],
                        where="post",
                        alpha=0.6,
                    )
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("ms per frame")
            ax.set_ylabel(f"RMS error, {seg} segment (px)")
            ax.set_title(f"{seg}: Pareto front (steps)")
            ax.legend(fontsize=8)
        _save(fig, out / "pareto.png")
        plt.close(fig)
        written.append("pareto.png")
    if doc.get("crlb"):
        secs = {k: v for k, v in doc["crlb"].items() if "extractors" in v}
        if secs:
            fig, ax = plt.subplots(figsize=(8, 3.5))
            names = [e["extractor"] for e in next(iter(secs.values()))["extractors"]]
            width = 0.8 / len(secs)
            for k, (scene_name, sec) in enumerate(secs.items()):
                vals = {e["extractor"]: e["ratio"] or np.nan for e in sec["extractors"]}
                ax.bar(
                    np.arange(len(names)) + width * (k - (len(secs) - 1) / 2),
                    [vals[n] for n in names],
                    width,
                    label=scene_name,
                )
            ax.axhline(CRLB_TARGET, color="k", ls="--", lw=1)
            ax.axhline(1.0, color="grey", lw=1)
            ax.set_xticks(range(len(names)), names, rotation=30)
            ax.set_yscale("log")
            ax.set_ylabel("row std / CRLB std")
            ax.set_title(f"Efficiency against the Cramér–Rao bound (dashed: {CRLB_TARGET:g} x)")
            ax.legend(fontsize=8)
            _save(fig, out / "crlb.png")
            plt.close(fig)
            written.append("crlb.png")
    r = doc.get("render", {})
    if "convergence" in r:
        conv = r["convergence"]
        fig, ax = plt.subplots(figsize=(6, 4))
        spp = [row["spp"] for row in conv["rows"]]
        ax.loglog(spp, [row["mc_sigma_px"] for row in conv["rows"]], "o-", label="MC row sigma (cog)")
        ax.axhline(conv["sensor_noise_std_px"], color="k", ls="--", label="sensor-noise floor")
        ax.set_xlabel("spp")
        ax.set_ylabel("row error (px)")
        ax2 = ax.twinx()
        ax2.loglog(spp, [row["seconds"] for row in conv["rows"]], "s:", color="C1", label="s / frame")
        ax2.set_ylabel("s per frame")
        ax.legend(loc="upper center", fontsize=8)
        ax2.legend(loc="upper right", fontsize=8)
        ax.set_title(f"Render convergence: {conv['scene']}")
        _save(fig, out / "render_convergence.png")
        plt.close(fig)
        written.append("render_convergence.png")
    g = doc.get("growth", {})
    if g.get("width") or g.get("frames"):
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), layout="constrained")
        for ax, axis in zip(axes[:2], ("width", "height"), strict=True):
            for name, series in g.get(axis, {}).items():
                ax.loglog(
                    [q["size"] for q in series["points"]],
                    [q["ms"] for q in series["points"]],
                    "o-",
                    label=f"{name} (slope {_f(series['slope'], 2)})",
                )
            sizes = [q["size"] for series in g.get(axis, {}).values() for q in series["points"]]
            if sizes:
                ax.minorticks_off()
                ax.set_xticks(sorted(set(sizes)), [str(v) for v in sorted(set(sizes))])
            ax.set_xlabel(f"image {axis} (px)")
            ax.set_ylabel("ms per frame")
            ax.legend(fontsize=8)
        if g.get("frames"):
            fr = g["frames"]
            axes[2].loglog(fr["frames"], fr["seconds"], ".-", label=f"scan (slope {_f(fr['slope'], 2)})")
            axes[2].legend(fontsize=8)
        axes[2].set_xlabel("frames after the first")
        axes[2].set_ylabel("s")
        fig.suptitle("Cost growth")
        _save(fig, out / "growth.png")
        plt.close(fig)
        written.append("growth.png")
    return written


def summary_line(doc: Mapping[str, Any], out: str | os.PathLike) -> str:
    """One line for the terminal: where the report is and the headline ratios."""
    parts = []
    for e in doc.get("extractors", []):
        if e["dtype"] == "uint8" and e["target"] is not None and e["floor_ratio"] is not None:
            parts.append(f"{e['name']} {e['floor_ratio']:.2f}x floor")
    ratios = [e["crlb_ratio"] for e in doc.get("extractors", []) if e.get("crlb_ratio")]
    if ratios:
        parts.append(f"best {min(ratios):.2f}x CRLB")
    scan = doc.get("scan", {})
    if "speedup" in scan:
        parts.append(f"scan {scan['speedup']:.1f}x naive")
    main_job = doc.get("main_job", {})
    if "speedup" in main_job:
        parts.append(f"warm run {main_job['speedup']:.1f}x cold")
    return f"{Path(out) / 'perf.md'}: " + ("; ".join(parts) or "written")


# ---------------------------------------------------------------------------------------- compare


def load_perf(path: str | os.PathLike) -> dict[str, Any]:
    """A ``perf.json`` document from the file or a folder holding one (ValueError with one line)."""
    p = Path(path)
    if p.is_dir():
        p = p / "perf.json"
    if not p.is_file():
        raise ValueError(f"{str(path)!r} is neither a perf.json file nor a folder holding one")
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{str(p)!r} is not readable JSON: {exc}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("figures"), dict):
        raise ValueError(f"{str(p)!r} has no 'figures' (not a laserbench perf.json)")
    return doc


def _significant(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool | None:
    """The rule of :data:`SIGNIFICANCE_RULE`; None when it cannot judge."""
    if old.get("value") is None or new.get("value") is None:
        return None
    if old.get("kind", "time") != "time" and new.get("kind", "time") != "time":
        scale = max(abs(old["value"]), abs(new["value"]), 1e-300)
        return abs(new["value"] - old["value"]) > DETERMINISTIC_TOLERANCE * scale
    if min(old.get("n", 0), new.get("n", 0)) < 2:
        return None
    return bool(new["min"] > old["max"] or new["max"] < old["min"])


def compare(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per common figure: old and new medians, ratio NEW / OLD, its range and significance.

    Parameters
    ----------
    old, new : dict
        ``perf.json`` documents (or any dicts with a ``figures`` mapping of :func:`_figure` dicts).

    Returns
    -------
    list of dict
        ``figure``, ``unit``, ``old``, ``new``, ``ratio``, ``ratio_min``, ``ratio_max``,
        ``significant`` (True / False / None = not judged), in figure-name order; figures present
        in only one document have None for the other side.
    """
    fo, fn = old.get("figures", {}), new.get("figures", {})
    out = []
    for key in sorted(set(fo) | set(fn)):
        a, b = fo.get(key), fn.get(key)
        row = {"figure": key, "unit": (a or b).get("unit"), "old": None, "new": None, "ratio": None}
        row.update({"ratio_min": None, "ratio_max": None, "significant": None})
        if a:
            row["old"] = a.get("value")
        if b:
            row["new"] = b.get("value")
        if a and b and a.get("value") and b.get("value") is not None:
            row["ratio"] = b["value"] / a["value"]
            if a.get("min") and a.get("max") and b.get("min") is not None:
                row["ratio_min"] = b["min"] / a["max"]
                row["ratio_max"] = b["max"] / a["min"]
            row["significant"] = _significant(a, b)
        out.append(row)
    return out


def parameter_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Names of the ``parameters`` (repeats, seeds, spp, frames, ...) that differ between two runs."""
    a, b = old.get("parameters", {}) or {}, new.get("parameters", {}) or {}
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def compare_markdown(
    rows: Sequence[Mapping[str, Any]], *, only_significant: bool = False, differing: Sequence[str] = ()
) -> str:
    """A Markdown table of :func:`compare` rows (significant changes marked, rule stated below).

    ``differing``: parameter names that differ between the runs (see :func:`parameter_differences`);
    named in a warning, because error figures of different seeds or spp differ without any change.
    """
    body = []
    for r in rows:
        if only_significant and not r["significant"]:
            continue
        mark = {True: "**yes**", False: "no", None: "–"}[r["significant"]]
        spread = "" if r["ratio_min"] is None else f"{r['ratio_min']:.3f} .. {r['ratio_max']:.3f}"
        body.append(
            [r["figure"], _f(r["old"], 4), _f(r["new"], 4), r["unit"] or "", _f(r["ratio"], 3), spread, mark]
        )
    n_sig = sum(1 for r in rows if r["significant"])
    warning = ""
    if differing:
        warning = (
            f"Warning: the runs used different parameters ({', '.join(differing)}); error figures are "
            "only comparable between runs of the same parameters.\n\n"
        )
    return (
        warning
        + _table(["figure", "old", "new", "unit", "new/old", "ratio range", "significant"], body)
        + f"\n{n_sig} of {len(rows)} figures changed significantly. {SIGNIFICANCE_RULE}\n"
    )
