"""Burr heights in ``electrode_burr`` by extractor, and false rejections against a spec limit.

Run: ``.venv/bin/python tools/findings/measure_burr.py`` (about a minute on 2 cores).
Burr height = highest measured point over the burr's columns minus the median height of the
strip's flat foil (columns of the strip more than 0.3 mm from its burr and edges), in µm, through
the frame's calibration. Truth: the same from the ray-cast truth.
"""

from __future__ import annotations

import numpy as np

from bench.render import scene
from bench.render.scene import load_module
from extractors import registry

SPEC_LIMIT_UM = 50.0
EXTRACTORS = ("cog", "gaussian", "steger", "plateau_center", "max")
VARIANTS = {
    "as made (1 mW, specular 1.0)": {},
    "power / 4 (0.25 mW)": {"laser_power": 0.00025},
    "power / 4, exposure x 4": {"laser_power": 0.00025, "exposure_time_us": 520.0},
    "specular weight 0.1 (polarizer-like)": {"specular_weight": 0.1},
    "specular weight 0.01": {"specular_weight": 0.01},
}


def burr_heights(frame, heights: np.ndarray, module) -> np.ndarray:
    """(4,) burr heights in µm from per-column heights (mm, NaN = none)."""
    cal = frame.calibration
    out = []
    for i in range(len(module.BURR_HEIGHTS_UM)):
        a, b = module.burr_extent(i)
        x0 = module.strip_lefts()[i]
        c = lambda x: float(cal.to_image(x, module.FOIL_THICKNESS_MM)[0])  # noqa: E731
        ca, cb = sorted((c(a), c(b)))
        fa, fb = sorted((c(x0 + 0.3), c(a - 0.3)))
        cols = np.arange(len(heights))
        burr = heights[(cols >= np.floor(ca)) & (cols <= np.ceil(cb))]
        flat = heights[(cols >= fa) & (cols <= fb)]
        out.append(1e3 * (np.nanmax(burr) - np.nanmedian(flat)) if np.isfinite(burr).any() else np.nan)
    return np.array(out)


def truth_heights(frame) -> np.ndarray:
    t = frame.truth
    h = np.full(frame.frame.shape[1], np.nan)
    v = t.state == "valid"
    np.fmax.at(h, t.cols[v], t.height_mm[v])
    return h


def main() -> None:
    src = scene.resolve("electrode_burr")
    module = load_module(scene.SCENES_DIR / "electrode_burr.py")
    print(f"known burr heights {module.BURR_HEIGHTS_UM} um; spec: reject > {SPEC_LIMIT_UM} um")
    for label, overrides in VARIANTS.items():
        frame = _frame(src, overrides)
        sat = int(np.unique(frame.truth.cols[frame.truth.saturated]).size)
        print(f"\n{label}: saturated columns {sat}")
        print(f"  truth      {np.round(burr_heights(frame, truth_heights(frame), module), 1)}")
        for ex in EXTRACTORS:
            res = registry.load(ex).extract(frame.frame, saturation_level=frame.meta["full_scale"])
            rows = np.asarray(res.rows, dtype=np.float64)
            h = frame.calibration.height_mm(np.arange(len(rows)), rows)
            b = burr_heights(frame, h, module)
            wrong = int(np.sum((b > SPEC_LIMIT_UM) != (np.array(module.BURR_HEIGHTS_UM) > SPEC_LIMIT_UM)))
            print(f"  {ex:14s} {np.round(b, 1)}  wrong verdicts {wrong}/4")


def _frame(src, overrides):
    """A frame with scene-parameter overrides: ``render_frame`` takes only spp/seed, so the
    loader it calls is wrapped for the duration."""
    from bench.pipeline.frames.frame import render_frame

    orig = scene.load
    scene.load = lambda source, **kw: orig(source, **{**kw, **overrides})
    try:
        return render_frame(src)
    finally:
        scene.load = orig


if __name__ == "__main__":
    main()
