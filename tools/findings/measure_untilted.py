"""Line width and extraction error: profile target with and without the Scheimpflug tilt.

Run: ``.venv/bin/python tools/findings/measure_untilted.py`` (about a minute on 2 cores).
Line width = per-column RMS width (second moment) of the noise-free laser radiance within
``WINDOW_PX`` rows of the true row; errors from ``bench.metrics.score`` on the default-spp frame.
"""

from __future__ import annotations

import numpy as np

from bench.metrics import score
from bench.pipeline.frames.frame import render_frame
from bench.render import radiance as render
from bench.render import scene
from extractors import registry

WINDOW_PX = 12
WIDTH_SPP = 64
EXTRACTORS = ("cog", "gaussian", "parabola", "steger", "max")


def line_width(laser: np.ndarray, truth) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cols, heights, rms width px) of columns with exactly one valid crossing."""
    keep = truth.state == "valid"
    cols, rows, h = truth.cols[keep], truth.rows[keep], truth.height_mm[keep]
    single = np.bincount(cols, minlength=laser.shape[1])[cols] == 1
    cols, rows, h = cols[single], rows[single], h[single]
    r = np.arange(laser.shape[0], dtype=np.float64)[:, None]
    win = np.abs(r - rows[None, :]) <= WINDOW_PX
    img = laser[:, cols].astype(np.float64) * win
    s = img.sum(0)
    mu = (img * r).sum(0) / s
    var = (img * (r - mu) ** 2).sum(0) / s
    return cols, h, np.sqrt(var)


def width_sweep(f_numbers=(4.0, 2.0, 1.4)) -> None:
    """Median belt / bump-crown / apex line width per f-number, tilted vs untilted (noise-free)."""
    from bench.render.truth import compute_truth

    for fn in f_numbers:
        for name in ("profile_target", "profile_target_untilted"):
            loaded = scene.load(scene.resolve(name), spp=WIDTH_SPP, f_number=fn)
            laser, _, _ = render.render_radiance(loaded)
            cols, h, w = line_width(laser, compute_truth(loaded.scene, loaded.camera, loaded.lasers[0]))
            print(
                f"F/{fn:g} {name}: belt {np.median(w[np.abs(h) < 1e-6]):.3f} px,"
                f" bump crown {np.median(w[(h > 25) & (cols < 320)]):.3f} px,"
                f" apex {np.median(w[h > 45]):.3f} px"
            )


def main() -> None:
    out = {}
    for name in ("profile_target", "profile_target_untilted"):
        src = scene.resolve(name)
        loaded = scene.load(src, spp=WIDTH_SPP)
        laser, _, _ = render.render_radiance(loaded)
        frame = render_frame(src)
        cols, h, w = line_width(laser, frame.truth)
        belt, apex = np.abs(h) < 1e-6, h > 40
        print(f"{name}: tilt {loaded.camera.tilt_deg:.3f} deg")
        print(f"  width belt median {np.median(w[belt]):.3f} px, p95 {np.percentile(w[belt], 95):.3f}")
        print(f"  width apex (>40 mm) median {np.median(w[apex]):.3f} px")
        for lo, hi in ((0, 160), (160, 480), (480, 640)):
            sel = belt & (cols >= lo) & (cols < hi)
            print(f"  width belt cols {lo}-{hi}: {np.median(w[sel]):.3f} px")
        for ex in EXTRACTORS:
            res = registry.load(ex).extract(frame.frame, saturation_level=frame.meta["full_scale"])
            rows = score.score_line(frame.truth, res.rows, frame.calibration, scene=name, extractor=ex)
            for r in rows:
                if r["segment"] in ("normal", "saturated"):
                    out[(name, ex, r["segment"])] = r
                    print(
                        f"  {ex:9s} {r['segment']:9s} n={r['n']:3d} mean_abs {r['mean_abs_px']:.3f} px"
                        f" bias {r['bias_px']:+.3f} px  p95 {r['p95_px']:.3f}"
                        f"  mean_abs {r['mean_abs_mm']:.3f} mm"
                    )
    width_sweep()


if __name__ == "__main__":
    main()
