"""Extractor measurements of the performance harness: throughput against one memory pass, time
against error (the Pareto front), and cost growth with image width, height and scan length."""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.harness.perf_common import (
    PerfParams,
    _num,
    _slope,
)
from bench.metrics.pareto import pareto_front
from bench.timing import paired_samples, sample_seconds

# ----------------------------------------------------------------------------------- throughput


def _test_frames() -> dict[str, tuple[np.ndarray, int]]:
    """The speed test's frame as uint8 and as 12-bit data in uint16, with their saturation levels."""
    from bench.harness import extractor_speed as speed

    base = speed.synthetic_frame()
    return {"uint8": (base, 255), "uint16": (base.astype(np.uint16) * 16, 4095)}


def measure_throughput(names: Sequence[str], params: PerfParams) -> list[dict[str, Any]]:
    """Time per frame and ratio to one memory pass, per extractor and dtype.

    The memory pass (``frame.sum(axis=0)`` on the same array) is timed in turn with each
    extractor (``bench.timing.paired_samples``), so a change of machine load during the run moves
    both alike and does not skew their ratios.

    Returns
    -------
    list of dict
        ``name``, ``dtype``, ``ms_per_frame``, ``floor_ms``, ``floor_ratio``, ``target``,
        ``passed`` (None without a target), ``profiles_per_s``, ``valid_columns``, and the
        samples ``_ms`` / ``_floor_ms`` (lists, ms).
    """
    from bench.harness import extractor_speed as speed
    from extractors import registry

    out = []
    for dtype, (frame, level) in _test_frames().items():
        for name in names:
            ext = registry.load(name)
            res = ext.extract(frame, saturation_level=level)  # warm-up: imports, JIT, caches
            frame.sum(axis=0)
            calls, passes = paired_samples(
                lambda ext=ext, frame=frame, level=level: ext.extract(frame, saturation_level=level),
                lambda frame=frame: frame.sum(axis=0),
                params.repeats,
                references_per_call=max(1, -(-params.floor_repeats // params.repeats)),
            )
            ms, floor = [1e3 * t for t in calls], [1e3 * t for t in passes]
            med, floor_med = statistics.median(ms), statistics.median(floor)
            # The speed targets are set for the 640 x 480 uint8 frame (and for a 2048 x 1088 12-bit
            # one: `perf extractors --width 2048 --height 1088 --bits 12`), not for this frame at
            # 12 bits, whose one memory pass (~0.1 ms) leaves the per-call cost most of the time.
            target = speed.TARGETS.get(name) if dtype == "uint8" else None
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


def sized_speed_frame(width: int, height: int, bits: int) -> tuple[np.ndarray, int]:
    """The speed test's frame at another size and bit depth, with its saturation level (counts).

    The line, background and noise of :func:`bench.model.line_frames.speed_frame` scaled to
    ``height`` (row wave) and ``width`` (wave period), and to ``bits`` (counts x 2^(bits - 8));
    uint8 up to 8 bits, uint16 above. At 640 x 480 x 8 it is exactly the speed frame.

    Returns
    -------
    frame : (height, width) uint8 or uint16
    level : int
        ``2^bits - 1``.
    """
    from bench.model import line_frames as lf

    if not (1 <= bits <= 16 and width >= 1 and height >= 1):
        raise ValueError(f"frame {width} x {height} x {bits} bits: need sizes >= 1 and 1..16 bits")
    scale = 2.0 ** (bits - 8)
    cols = np.arange(width)
    centre = height / 2 + 40.0 * (height / lf.SPEED_HEIGHT) * np.sin(cols / (90.0 * width / lf.SPEED_WIDTH))
    rng = np.random.default_rng(0)
    clean = lf.gaussian_line(
        centre + 0.37,
        lf.SPEED_SIGMA,
        height=height,
        amplitude=(lf.SPEED_PEAK - lf.SPEED_BACKGROUND) * scale,
        background=lf.SPEED_BACKGROUND * scale,
        pixel_integrated=False,
    )
    level = 2**bits - 1
    frame = clean + rng.normal(0.0, lf.SPEED_NOISE * scale, (height, width))
    return np.clip(np.rint(frame), 0, level).astype(np.uint8 if bits <= 8 else np.uint16), level


def measure_floor_ratios(
    names: Sequence[str], frame: np.ndarray, level: int, repeats: int
) -> list[dict[str, Any]]:
    """Median ms per call of each extractor on ``frame`` and its ratio to one memory pass.

    The memory pass (``frame.sum(axis=0)``) is timed in turn with each extractor, as in
    :func:`measure_throughput`. Returns rows in the form of
    :func:`bench.harness.extractor_speed.measure` (``name``, ``ms``, ``ratio``, ``target``,
    ``pass_ms``, ``valid_columns``).
    """
    from bench.harness import extractor_speed as speed
    from extractors import registry

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    out = []
    for name in names:
        ext = registry.load(name)
        res = ext.extract(frame, saturation_level=level)  # warm-up: imports, JIT, caches
        frame.sum(axis=0)
        calls, passes = paired_samples(
            lambda ext=ext: ext.extract(frame, saturation_level=level), lambda: frame.sum(axis=0), repeats
        )
        ms, floor = statistics.median(calls), statistics.median(passes)
        out.append(
            {
                "name": name,
                "ms": 1e3 * ms,
                "ratio": ms / floor,
                "target": speed.TARGETS.get(name),
                "pass_ms": 1e3 * floor,
                "valid_columns": int(np.isfinite(res.rows).sum()),
            }
        )
    return out


def floor_ratio_json(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """``{name: {"ms": ms per call, "x_floor": ratio to one memory pass}}`` of the rows of
    :func:`measure_floor_ratios`."""
    return {r["name"]: {"ms": float(r["ms"]), "x_floor": float(r["ratio"])} for r in rows}


# --------------------------------------------------------------------------------------- pareto


def measure_pareto(frames: Mapping[str, Any], names: Sequence[str], runner) -> dict[str, Any]:
    """RMS error per segment against ms per frame, per scene, with the Pareto fronts.

    Returns
    -------
    dict
        Per scene: ``points`` (``extractor``, ``ms_per_frame``, ``rms_normal_px``,
        ``rms_saturated_px``, ``mean_abs_normal_mm``, ``valid_normal``, ``valid_saturated``) and
        ``front_normal`` / ``front_saturated`` (extractor names, fastest first).
    """
    from bench.pipeline.jobs.suite import score_frame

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
        times = [math.nan if p["ms_per_frame"] is None else p["ms_per_frame"] for p in points]
        for seg in ("normal", "saturated"):
            errors = [math.nan if p[f"rms_{seg}_px"] is None else p[f"rms_{seg}_px"] for p in points]
            fronts[f"front_{seg}"] = [points[i]["extractor"] for i in pareto_front(times, errors)]
        out[scene_name] = {"points": points, **fronts}
    return out


# --------------------------------------------------------------------------------------- growth


def _sized_frame(height: int, width: int) -> np.ndarray:
    """The speed test's frame widened by tiling columns, or heightened by background rows / cropped."""
    from bench.harness import extractor_speed as speed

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
                    for t in sample_seconds(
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
