"""Extractor bias on ``translucent_block`` against the surface truth.

Run: ``.venv/bin/python tools/findings/measure_translucent.py`` (a few minutes on 2 cores).
Line shape per column on the block top: noise-free laser radiance, RMS width and centroid offset
(±25 rows of the true row); extractor errors from ``bench.metrics.score`` on the block-top columns.
"""

from __future__ import annotations

import numpy as np

from bench.pipeline.frames.frame import render_frame
from bench.render import scene
from extractors import registry

EXTRACTORS = (
    "max",
    "cog",
    "gaussian",
    "parabola",
    "steger",
    "fir_peak",
    "blais_rioux",
    "robust",
    "plateau_center",
)
WINDOW_PX = 25


def main(albedos=(0.9, 0.5)) -> None:
    for albedo in albedos:
        frame = _frame(albedo)
        t = frame.truth
        v = (t.state == "valid") & (np.abs(t.height_mm - 20.0) < 1e-6)
        cols, rows = t.cols[v], t.rows[v]
        inner = np.abs(cols - np.median(cols)) < 0.4 * (cols.max() - cols.min())
        cols, rows = cols[inner], rows[inner]
        r = np.arange(frame.laser.shape[0], dtype=np.float64)[:, None]
        img = frame.laser[:, cols].astype(np.float64) * (np.abs(r - rows) <= WINDOW_PX)
        s = img.sum(0)
        mu = (img * r).sum(0) / s
        width = np.sqrt((img * (r - mu) ** 2).sum(0) / s)
        print(
            f"albedo {albedo}: {len(cols)} top columns, centroid offset {np.median(mu - rows):+.2f} px,"
            f" RMS width {np.median(width):.2f} px, saturated {int(t.saturated[v].sum())}"
        )
        for ex in EXTRACTORS:
            res = registry.load(ex).extract(frame.frame, saturation_level=frame.meta["full_scale"])
            picked = np.asarray(res.rows, dtype=np.float64)[cols]
            e = picked - rows
            ok = np.isfinite(e)
            mm = frame.calibration.height_mm(cols[ok], picked[ok]) - 20.0
            print(
                f"  {ex:14s} bias {np.mean(e[ok]):+.2f} px ({np.mean(mm):+.3f} mm)"
                f"  mean|e| {np.mean(np.abs(e[ok])):.2f} px  found {ok.mean():.0%}"
            )


def _frame(albedo: float):
    from bench.render import scene as sc

    orig = sc.load

    def load(source, **kw):
        return orig(source, **{**kw, "albedo": albedo})

    sc.load = load
    try:
        return render_frame(scene.resolve("translucent_block"))
    finally:
        sc.load = orig


if __name__ == "__main__":
    main()
