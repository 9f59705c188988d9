"""Render convergence: samples per pixel against extracted-row error and time per frame.

Monte Carlo noise in the rendered radiance moves the extracted line like sensor noise does. For
each spp the noise-free (no speckle, shot or read noise) frame is extracted with ``cog`` and
compared with the same extraction on a high-spp reference render; the sensor-noise floor (row
std over noise seeds at the same exposure) is measured beside it, so the spp the line needs is
the smallest whose Monte Carlo error is small against that floor.

Run as part of ``laserbench perf`` (its ``render`` section).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.harness.perf_common import PerfParams
from bench.model import sensor
from bench.render import radiance as render
from bench.render import scene
from bench.timing import sample_seconds


def _cog_rows(counts: np.ndarray, cols: np.ndarray) -> np.ndarray:
    from extractors import registry

    return registry.load("cog").extract(counts, saturation_level=255).rows[cols]


def render_convergence(
    name: str = "profile_target",
    spps=(1, 2, 4, 8, 16, 32),
    reference_spp: int = 256,
    noise_seeds: int = 20,
    *,
    mc_seeds=(2, 3, 4),
    loaded=None,
) -> dict:
    """Measure MC row error and time per frame for each spp; returns a dict of rows and the floor.

    ``mc_seeds``: Monte Carlo seeds rendered per spp (errors pooled, time = median over them);
    ``loaded``: an already loaded scene (``bench.render.scene.load``) to reuse instead of loading ``name``.
    Each row also carries ``seconds_all`` (every timed render, s) for run-to-run spreads.
    """
    mc_seeds = tuple(int(s) for s in mc_seeds)
    if not mc_seeds:
        raise ValueError("render_convergence: mc_seeds is empty")
    if loaded is None:
        loaded = scene.load(scene.resolve(name))
    settings = render.sensor_settings(loaded)
    from bench.render import truth

    table = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    ref_laser, ref_amb, _ = render.render_radiance(loaded, spp=reference_spp, seed=1000)
    expected = sensor.expected_counts(ref_laser, ref_amb, settings)
    table = truth.mark_saturated(table, expected, sensor.full_scale(settings))
    normal = np.nonzero(table.segment_masks()["normal"])[0]
    ref_rows = _cog_rows(np.rint(expected).astype(np.uint8), normal)
    floor = np.std(
        [_cog_rows(sensor.expose(ref_laser, ref_amb, settings, seed=s), normal) for s in range(noise_seeds)],
        axis=0,
    )
    rows = []
    for spp in spps:
        render.render_radiance(loaded, spp=spp, seed=1)  # warm the kernel for this spp
        errs, times = [], []
        for seed in mc_seeds:
            laser, amb, seconds = render.render_radiance(loaded, spp=spp, seed=seed)
            counts = np.rint(sensor.expected_counts(laser, amb, settings)).astype(np.uint8)
            errs.append(_cog_rows(counts, normal) - ref_rows)
            times.append(seconds)
        err = np.concatenate(errs)
        err = err[np.isfinite(err)]
        # Robust sigma: a few dim columns at the shadow edge jump to another peak under MC noise;
        # they are counted separately, not allowed to dominate the figure.
        rows.append(
            {
                "spp": spp,
                "mc_sigma_px": float(1.4826 * np.median(np.abs(err))),
                "outlier_share": float(np.mean(np.abs(err) > 0.5)),
                "seconds": float(np.median(times)),
                "seconds_all": [float(t) for t in times],
            }
        )
    return {
        "scene": name,
        "reference_spp": reference_spp,
        "sensor_noise_std_px": float(np.nanmean(floor)),
        "rows": rows,
    }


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
    from bench.pipeline.frames import render_cache as cache
    from bench.pipeline.frames.frame import frame_key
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
            cached["compressed" if compress else "uncompressed"] = sample_seconds(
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
