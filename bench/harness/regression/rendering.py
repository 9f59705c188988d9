"""Producing what a golden or a check compares: the case's window scene (optionally mutated),
its independent Monte Carlo passes, their noise-free expected counts, the noisy textbook frames,
and the rows the extractors find in them."""

from __future__ import annotations

import numpy as np

from bench.harness.regression.cases import ROOT, AnalyticCase, RenderCase


def _load_scene_module(case: RenderCase):
    from bench.render.scene import load_module

    return load_module(ROOT / case.scene_file)


def scene_dict(case: RenderCase, *, laser_shift_mm: float = 0.0, power_scale: float = 1.0) -> dict:
    """The case's scene dictionary restricted to its window, optionally mutated.

    Parameters
    ----------
    laser_shift_mm : float
        Translate the laser along its sheet normal (mm): moves the line in the image.
    power_scale : float
        Multiply the laser power.
    """
    d = _load_scene_module(case).scene(**case.params)
    row0, row1, col0, col1 = case.window
    d["sensor"]["film"].update(
        {"crop_offset_x": col0, "crop_offset_y": row0, "crop_width": col1 - col0, "crop_height": row1 - row0}
    )
    if laser_shift_mm or power_scale != 1.0:
        import mitsuba as mi

        key = next(k for k, v in d.items() if isinstance(v, dict) and v.get("type") == "laser_sheet")
        laser = dict(d[key])
        m = np.array(laser["to_world"].matrix, dtype=np.float64).reshape(4, 4)
        normal = m[:3, 1] / np.linalg.norm(m[:3, 1])
        m[:3, 3] += float(laser_shift_mm) * normal
        laser["to_world"] = mi.ScalarTransform4f(m)
        laser["power"] = float(laser["power"]) * float(power_scale)
        d[key] = laser
    return d


def load_case(case: RenderCase, **mutations):
    """Load the case's window scene as a :class:`bench.render.scene.LoadedScene` (variant must be set)."""
    import mitsuba as mi

    from bench.render.plugins.laser_sheet import LaserSheet
    from bench.render.scene import LoadedScene, resolve

    scene = mi.load_dict(scene_dict(case, **mutations))
    sensor = scene.sensors()[0]
    module = _load_scene_module(case)
    params = {**getattr(module, "DEFAULTS", {}), **case.params}
    return LoadedScene(
        source=resolve(ROOT / case.scene_file),
        scene=scene,
        params=params,
        camera=sensor.camera_model(),
        electronics=dict(sensor.electronics),
        lasers=[e.geometry() for e in scene.emitters() if isinstance(e, LaserSheet)],
        max_depth=int(getattr(scene.integrator(), "max_depth", 1)),
    )


def render_passes(loaded, spp: int, seeds) -> np.ndarray:
    """Independent renders of a loaded window scene.

    Returns
    -------
    (K, 2, h, w) float64
        Channels ``laser``, ``ambient`` (W/(mm² sr)) of each pass (K = len(seeds)).
    """
    import drjit as dr
    import mitsuba as mi

    out = []
    for s in seeds:
        # Opaque seed: one compiled kernel serves every pass.
        img = mi.render(loaded.scene, spp=int(spp), seed=dr.opaque(mi.UInt32, int(s)))
        img = np.array(img, dtype=np.float64)
        out.append(np.stack([img[..., -2], img[..., -1]]))
    dr.sync_thread()
    return np.stack(out)


def expected_frames(passes: np.ndarray, loaded) -> np.ndarray:
    """Noise-free expected counts of each pass, (K, h, w) float64 (``bench.model.sensor.expected_counts``)."""
    from bench.model import sensor
    from bench.render import radiance as render

    settings = render.sensor_settings(loaded)
    return np.stack([sensor.expected_counts(p[0], p[1], settings) for p in passes])


def extract_rows(images: np.ndarray, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Rows per column of every image with every named extractor.

    Parameters
    ----------
    images : (K, h, w) float
    Returns
    -------
    dict name -> (K, w) float64 rows in window coordinates, NaN where no line.
    """
    from extractors import registry

    out = {}
    for name in names:
        ext = registry.load(name)
        out[name] = np.stack(
            [np.asarray(ext.extract(np.asarray(im)).rows, dtype=np.float64) for im in images]
        )
    return out


def textbook_module():
    """``scenes/textbook_profile.py`` (the analytic frame and its ``GENERATOR_VERSION``)."""
    from bench.render.scene import load_module

    return load_module(ROOT / "scenes" / "textbook_profile.py")


def textbook_frames(case: AnalyticCase, seeds) -> tuple[np.ndarray, np.ndarray]:
    """Noisy textbook frames in the window, (K, 1, h, w) float64 counts, and the noise-free
    expected counts (1, h, w) float64."""
    module = textbook_module()
    r0, r1, c0, c1 = case.window
    frames, expected = [], None
    for s in seeds:
        tf = module.render(seed=int(s))
        frames.append(tf.frame[r0:r1, c0:c1].astype(np.float64)[None])
        if expected is None:
            expected = tf.expected[r0:r1, c0:c1][None]
    return np.stack(frames), expected


def laser_shift_for_rows(camera, laser_geometry: dict, rows_px: float, col: float | None = None) -> float:
    """Translation (mm) of the laser along its sheet normal that moves the belt line by ``rows_px``.

    The belt line is the laser plane ∩ z = 0; it is followed at the world x that images at column
    ``col`` (default: the image centre), and moves linearly with the plane offset, so one finite
    difference of the projected row gives the rate (px per mm of offset).
    """
    m = np.asarray(laser_geometry["to_world"], dtype=np.float64)
    n = m[:3, 1] / np.linalg.norm(m[:3, 1])
    o = m[:3, 3]
    if abs(n[1]) < 1e-9:
        raise ValueError("the laser sheet contains the scan direction: the belt line does not move")
    col = (camera.width - 1) / 2 if col is None else float(col)

    def row_at(offset: float) -> float:
        # World x imaging at `col` on the belt: solve along the belt line by two projections.
        xs = np.array([-100.0, 100.0])
        ys = (n @ o + offset - n[0] * xs) / n[1]
        cols, rows = camera.project(np.column_stack([xs, ys, np.zeros(2)]))
        return float(rows[0] + (col - cols[0]) * (rows[1] - rows[0]) / (cols[1] - cols[0]))

    rate = row_at(1.0) - row_at(0.0)
    return float(rows_px) / rate
