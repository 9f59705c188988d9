"""Pipeline timings of the performance harness: the scan (band and per-frame cache against the naive
full-frame path, and where each timed scan's time goes) and the main job cold then warm in fresh
processes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.harness.perf_common import (
    SCAN_EXTRACTOR,
    SCAN_THRESHOLD,
    _num,
)

# ----------------------------------------------------------------------------------------- scan

#: The issue's bound on the truth's share of a scan's time on the built-in scenes (``truth_s /
#: total_s``); on a user mesh of 20k triangles it is 20 %, which this harness does not scan.
TRUTH_SHARE_TARGET = 0.15
#: Phases of ``run_scan``'s frame loop, on the loop's own thread (they add up with ``other_s``).
_LOOP_PHASES = ("render_s", "truth_s")
#: Phases on other threads, overlapped with the loop (each within ``total_s``, not additive).
_OVERLAPPED_PHASES = ("extract_s", "cloud_to_mesh_s")


def scan_breakdown(timings: dict[str, Any]) -> dict[str, Any]:
    """Where one ``run_scan`` call's time went, from its ``ScanResult.timings``.

    Returns
    -------
    dict
        ``render_mode``; ``total_s``; the loop's phases ``render_s`` and ``truth_s`` (the truth's
        casting, before each frame's render) and ``other_s`` = total - render - truth
        (scene load, probe, exposure, cache writes waited for, range image and scores); the
        overlapped phases ``extract_s`` and ``cloud_to_mesh_s`` (on the writer thread);
        ``shares`` of ``total_s`` for each phase (each in [0, 1]); ``truth_share`` = truth_s / total_s against
        :data:`TRUTH_SHARE_TARGET` with ``truth_meets``.
    """
    total = float(timings["total_s"])
    out: dict[str, Any] = {"render_mode": timings.get("render_mode"), "total_s": total}
    for k in (*_LOOP_PHASES, *_OVERLAPPED_PHASES):
        out[k] = None if timings.get(k) is None else float(timings[k])
    out["other_s"] = total - out["render_s"] - out["truth_s"]
    phases = (*_LOOP_PHASES, "other_s", *_OVERLAPPED_PHASES)
    out["shares"] = {k: None if out[k] is None or total <= 0 else out[k] / total for k in phases}
    out["truth_share"] = out["shares"]["truth_s"]
    out["truth_share_target"] = TRUTH_SHARE_TARGET
    share = out["truth_share"]
    out["truth_meets"] = None if share is None else bool(share <= TRUTH_SHARE_TARGET)
    return out


def measure_scan(source, frames: int) -> dict[str, Any]:
    """Band scan (cold cache, then all hits) against the naive full-frame path, same frames.

    Both paths are warmed first (kernels, JIT) in throw-away caches, so the timed runs compare
    steady-state costs. ``seconds`` / ``naive_seconds`` are the whole ``run_scan`` calls (scene
    load included). ``breakdown`` splits the cold band (windowed where the scene allows) scan and
    the naive one by phase (:func:`scan_breakdown`), the truth's share against its target. A path
    that fails after its frames (e.g. a height the range image cannot hold) keeps its time, with
    its error recorded instead of its scores.
    """
    from bench.pipeline.jobs.scan import run_scan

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
        "breakdown": {
            "band": None if band is None else scan_breakdown(band.timings),
            "naive": None if naive is None else scan_breakdown(naive.timings),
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
