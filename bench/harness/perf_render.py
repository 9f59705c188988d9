"""Render convergence: samples per pixel against extracted-row error and time per frame.

Monte Carlo noise in the rendered radiance moves the extracted line like sensor noise does. For
each spp the noise-free (no speckle, shot or read noise) frame is extracted with ``cog`` and
compared with the same extraction on a high-spp reference render; the sensor-noise floor (row
std over noise seeds at the same exposure) is measured beside it, so the spp the line needs is
the smallest whose Monte Carlo error is small against that floor.

Run: ``python -m bench.harness.perf_render [SCENE]``.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from bench.model import sensor
from bench.render import radiance as render
from bench.render import scene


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


def main(argv=None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    t0 = time.perf_counter()
    res = render_convergence(argv[0] if argv else "profile_target")
    floor = res["sensor_noise_std_px"]
    print(
        f"scene {res['scene']}: sensor-noise row std (cog) {floor:.4f} px; "
        f"reference {res['reference_spp']} spp"
    )
    print("spp  mc_sigma_px  mc/sensor  outliers  s/frame")
    for r in res["rows"]:
        print(
            f"{r['spp']:>3}  {r['mc_sigma_px']:.4f}       {r['mc_sigma_px'] / floor:.2f}       "
            f"{r['outlier_share']:.2%}    {r['seconds']:.3f}"
        )
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
