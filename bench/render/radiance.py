"""Rendering radiance with Mitsuba: laser and ambient components of one frame.

The ``laser_split`` integrator writes two AOVs after the film's own channel(s); this module
returns them as float32 (H, W) maps in W/(mm²·sr). Dr.Jit launches kernels asynchronously, so
timings synchronise first.
"""

from __future__ import annotations

import time

import numpy as np

from bench.model.calibration import Calibration
from bench.model.sensor import SensorSettings


def render_radiance(
    loaded,
    *,
    spp: int | None = None,
    seed: int | None = None,
    band: tuple[int, int] | None = None,
    background_spp: int = 1,
    integrator=None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Render one frame of a loaded scene.

    Parameters
    ----------
    spp, seed : samples per pixel and Monte Carlo seed (default: the scene's).
    band : (row0, row1) or None
        Render rows [row0, row1) at ``spp`` and the rest of the frame (ambient light only, the
        laser cannot appear there) at ``background_spp`` (0: not at all, zeros). The background's
        ambient Monte Carlo noise is then higher than in a full render (visibility noise near
        occluders: at 1-4 spp cog read 13-23 % of shadowed columns as lines when searching whole
        columns), so a banded frame is only equivalent when extraction is restricted to the band.
        None renders the full frame at ``spp``.
    integrator : mitsuba.Integrator, optional
        Renders the frame (or the band) instead of the scene's own, e.g. a shallower
        ``laser_split`` when the scene's bounces were measured to add nothing.

    Returns
    -------
    laser, ambient : (H, W) float32, W/(mm² sr)
    seconds : float
        Wall time of the render (kernel compile included on a cold cache).
    """
    import drjit as dr
    import mitsuba as mi

    spp = loaded.spp if spp is None else int(spp)
    seed = loaded.seed if seed is None else int(seed)
    if spp <= 0:
        raise ValueError(f"spp must be > 0, got {spp}")
    start = time.perf_counter()
    if band is None or _band_sensor(loaded, band) is None:
        image = mi.render(loaded.scene, integrator=integrator, spp=spp, seed=_opaque_seed(seed))
        image = np.array(image, dtype=np.float32)
    else:
        row0, row1 = band
        H = loaded.camera.height
        ambient_only = _ambient_integrator(loaded)
        parts = [
            ((row0, row1), spp, seed, integrator or loaded.scene.integrator()),
            ((0, row0), background_spp, seed + 7919, ambient_only),
            ((row1, H), background_spp, seed + 7927, ambient_only),
        ]
        image = np.zeros((H, loaded.camera.width, 3), dtype=np.float32)
        for (a, b), n, s, integrator in parts:
            if b <= a or n == 0:
                continue
            sensor = _band_sensor(loaded, (a, b))
            part = mi.render(loaded.scene, sensor=sensor, integrator=integrator, spp=n, seed=_opaque_seed(s))
            # Flushed part by part: the rows never rendered are zeros already (a full-frame
            # flush cost ~3 ms a scan frame whose band is 66 of 480 rows).
            part = flush_negligible(np.array(part, dtype=np.float32))
            if image.shape[2] != part.shape[2]:
                image = np.zeros((H, loaded.camera.width, part.shape[2]), dtype=np.float32)
            image[a:b] = part
    dr.sync_thread()
    seconds = time.perf_counter() - start
    if band is None or _band_sensor(loaded, band) is None:  # the banded parts are flushed above
        flush_negligible(image)
    # AOVs come last: (..., laser, ambient).
    return image[..., -2].copy(), image[..., -1].copy(), seconds


#: Rows past a true line where its light can still fall, px: the line's width, defocus and
#: speckle. The band (``laser_band``) uses it; on profile_target 8 already hold all but 2e-7 of the
#: laser light, 10 all but 1e-10.
LASER_MARGIN_PX = 10
#: The laser core of a scan frame (``render_windowed``): rows and columns past a truth crossing
#: traced at the scene's spp. On profile_target 1e-4 of the laser light falls outside it, at most
#: 1 count of 255 in any pixel (``tests/render/test_pixel_render.py`` checks the fraction).
LASER_CORE_ROWS = 6
LASER_CORE_COLS = 3
#: Camera samples per pixel outside the core within LASER_MARGIN_PX of a crossing, or in a
#: lineless column: the laser's tail there is a fraction of a count and the ambient light, whose
#: noise is the environment's visibility, gets its own directions.
OUTER_CAMERA_SPP = 2
#: Camera samples per pixel in the far tier (lit columns, beyond LASER_MARGIN_PX of every
#: crossing): no laser light is traced there, so they only place the ambient's hits in the pixel.
#: One against two left profile_target's scores as they were (mean |err| 0.0933 mm, coverage
#: 0.9948, 638 vs 639 false holes, no filled hole) for 2-3 ms less a frame.
FAR_CAMERA_SPP = 1
#: Ambient directions per pixel outside the core, as a fraction of the scene's spp.
AMBIENT_SPP_FRACTION = 0.5


def ambient_spp(spp: int) -> int:
    """The ambient directions per pixel a windowed frame of ``spp`` traces outside its core."""
    return max(1, int(round(spp * AMBIENT_SPP_FRACTION)))


def outer_sampling(spp: int, lineless: bool = False) -> tuple[int, int]:
    """``(camera samples, ambient directions per camera sample)`` outside a windowed frame's core:
    in the far tier :data:`FAR_CAMERA_SPP` and :func:`ambient_spp` directions per pixel; with
    ``lineless`` (near a crossing or in a lineless column, see :func:`render_windowed`)
    :data:`OUTER_CAMERA_SPP` and ``spp`` directions."""
    camera = min(OUTER_CAMERA_SPP if lineless else FAR_CAMERA_SPP, spp)
    return camera, max(1, -(-(spp if lineless else ambient_spp(spp)) // camera))


def render_signature(spp: int) -> str:
    """How :func:`render_windowed` traces a frame of ``spp``, for cache keys: a change here is a
    change of every frame's noise."""
    far = "x".join(map(str, outer_sampling(spp)))
    near = "x".join(map(str, outer_sampling(spp, lineless=True)))
    # "unlit": the far tier (beyond LASER_MARGIN_PX of every crossing) traces no laser light.
    return f"tiered:{LASER_CORE_ROWS}x{LASER_CORE_COLS}:{far}:{near}@{LASER_MARGIN_PX}:unlit"


def can_render_windowed(loaded, integrator=None) -> bool:
    """True when a scan frame may be rendered by :func:`render_windowed`: direct light only from
    a ``laser_split`` integrator (light can then fall only near the truth's crossings) and a box
    pixel filter (the estimate ``pixel_render`` reproduces, with any sampler the scene has)."""
    from bench.render.plugins.laser_split import LaserSplitIntegrator

    chosen = integrator or loaded.scene.integrator()
    return (
        isinstance(chosen, LaserSplitIntegrator)
        and chosen.max_depth == 1
        and chosen.gather_laser
        and loaded.scene.sensors()[0].film().rfilter().class_name() == "BoxFilter"
    )


def render_windowed(
    loaded, truth, band: tuple[int, int], *, seed: int, integrator=None, on_launched=None
) -> tuple[np.ndarray, np.ndarray, float]:
    """One scan frame of the band: the laser's core at the scene's spp, the rest with fewer camera
    samples and the ambient light with its own directions.

    Every pixel of the band is traced with ``integrator`` (default: the scene's; see
    :func:`can_render_windowed`), laser and ambient, with the estimators ``mi.render`` uses (box
    filter, the scene's sampler kind) and other random numbers:

    * the core (``pixel_render.laser_window`` with :data:`LASER_CORE_ROWS` x
      :data:`LASER_CORE_COLS`: every truth crossing widened; ~20 % of profile_target's band) at
      the scene's spp, as a band render traces it;
    * every other pixel (the line's far tail, below one count, and the background) with
      :func:`outer_sampling`'s camera samples and :func:`ambient_spp` ambient directions
      (``pixel_render.render_pixels_split``): the laser tail is noisier there, in fractions of
      a count, and the ambient's noise that of :func:`ambient_spp` samples; within
      :data:`LASER_MARGIN_PX` of a crossing (where the line's flanks and the background under
      them are read) and in a column where no line is lit and seen
      (``pixel_render.lineless_columns``: nothing but the ambient's noise can make a line there)
      the ambient gets ``spp`` directions, as in the core. Beyond :data:`LASER_MARGIN_PX` of
      every crossing no laser light is traced (the rule ``laser_band`` bounds the band by: on
      profile_target that light is below 4e-6 counts a pixel, 7e-5 a frame).

    The three tiers are launched back to back and waited for once: the next tier is traced while
    the previous one runs. ``on_launched()``, if given, is called once all are launched (the
    tracing, which holds the interpreter lock, is done) and before the wait.

    Returns
    -------
    laser, ambient : (row1 - row0, W) float32, W/(mm² sr)
    seconds : float, wall time of both renders
    """
    import drjit as dr

    from bench.render import pixel_render

    start = time.perf_counter()
    row0, row1 = band
    chosen = integrator or loaded.scene.integrator()
    core = laser_core(loaded, truth, band)
    # Each tier's kernels are launched without waiting for them (lazy), so the next tier is traced
    # while the previous one runs; the frame waits once, when the means are copied out below.
    rr, cc = np.nonzero(core)
    means = pixel_render.render_pixels(
        loaded, rr + row0, cc, spp=loaded.spp, seed=seed, integrator=chosen, lazy=True
    )
    tiers = [(rr, cc, means)]
    # Full ambient count near the line (the old laser windows) and in lineless columns.
    full = pixel_render.laser_window(truth, band, loaded.camera.width, LASER_MARGIN_PX)
    full |= pixel_render.lineless_columns(truth, loaded.camera.width)[None, :]
    for dark in (False, True):
        rr, cc = np.nonzero(~core & (full == dark))
        camera, per_sample = outer_sampling(loaded.spp, lineless=dark)
        means = pixel_render.render_pixels_split(
            loaded,
            rr + row0,
            cc,
            spp=camera,
            ambient_per_sample=per_sample,
            seed=seed + (104729 if dark else 1299709),
            integrator=chosen,
            # Beyond LASER_MARGIN_PX of every crossing no laser light falls (the band's own rule).
            laser=dark,
            lazy=True,
        )
        tiers.append((rr, cc, means))
    if on_launched is not None:
        on_launched()
    laser = np.zeros(core.shape, dtype=np.float32)
    ambient = np.zeros(core.shape, dtype=np.float32)
    for rr, cc, (tier_laser, tier_ambient) in tiers:
        laser[rr, cc] = np.array(tier_laser, dtype=np.float32)
        ambient[rr, cc] = np.array(tier_ambient, dtype=np.float32)
    dr.sync_thread()
    seconds = time.perf_counter() - start
    return flush_negligible(laser), flush_negligible(ambient), seconds


def laser_core(loaded, truth, band: tuple[int, int]) -> np.ndarray:
    """(row1 - row0, W) bool: the band's pixels :func:`render_windowed` traces at the scene's spp."""
    from bench.render import pixel_render

    return pixel_render.laser_window(truth, band, loaded.camera.width, LASER_CORE_ROWS, LASER_CORE_COLS)


def render_laser_core(loaded, truth, band: tuple[int, int], *, seed: int, integrator=None) -> np.ndarray:
    """The laser radiance of a frame's core alone, traced as :func:`render_windowed` traces it
    (the scene's spp, ``integrator`` or the scene's): every pixel of the line brighter than its
    far tail. (N,) float32, W/(mm² sr), the core's pixels in row-major order."""
    from bench.render import pixel_render

    rr, cc = np.nonzero(laser_core(loaded, truth, band))
    chosen = integrator or loaded.scene.integrator()
    laser, _ = pixel_render.render_pixels(
        loaded, rr + band[0], cc, spp=loaded.spp, seed=seed, integrator=chosen
    )
    return flush_negligible(np.array(laser, dtype=np.float32))


#: Radiance below this is zero, W/(mm² sr): ~1e-21 photo-electrons in any exposure the sensor
#: model accepts.
NEGLIGIBLE_RADIANCE = 1e-30


def flush_negligible(image: np.ndarray) -> np.ndarray:
    """Set |radiance| < :data:`NEGLIGIBLE_RADIANCE` to zero, in place; returns ``image``.

    Far Gaussian tails of the laser come out as 0 or as ~1e-38 depending on Dr.Jit's thread count
    (measured, same scene, spp and seed: max difference 1.4e-38 between 1 and 2 threads). Both are
    zero photons, but the sensor's Poisson draw consumes a random number for a mean > 0 and none
    for 0, so one such pixel shifted the noise of every later pixel (up to 10 counts at spp 4).
    Flushed, a frame is the same whatever the thread count of the process that renders it (a
    sweep worker renders with one thread, ``laserbench run`` on all cores). The noise of frames
    rendered before the flush existed differs (other zero pixels), not their statistics.
    """
    image[np.abs(image) < NEGLIGIBLE_RADIANCE] = 0.0
    return image


def _band_sensor(loaded, band):
    """The scene camera restricted to ``band`` rows, cached on the loaded scene."""
    if band not in loaded.band_sensors:
        loaded.band_sensors[band] = loaded.scene.sensors()[0].band_sensor(*band)
    return loaded.band_sensors[band]


def _opaque_seed(seed: int):
    """The seed as an opaque Dr.Jit value: a Python int would be baked into the kernel, and every
    new seed (every scan frame) would recompile it."""
    import drjit as dr
    import mitsuba as mi

    return dr.opaque(mi.UInt32, seed)


def _ambient_integrator(loaded):
    """A ``laser_split`` that skips laser next-event estimation (rows outside the laser band)."""
    import mitsuba as mi

    if loaded.ambient_integrator is None:
        loaded.ambient_integrator = mi.load_dict(
            {"type": "laser_split", "max_depth": loaded.max_depth, "laser": False}
        )
    return loaded.ambient_integrator


def laser_band(
    loaded, margin_px: int = LASER_MARGIN_PX, sweeps: dict | None = None, max_depth: int | None = None
) -> tuple[int, int] | None:
    """Rows where the laser line, its glints and their blur can appear; None = render everything.

    The band is the image of the laser plane's sections with the scene's visible surfaces (every
    lit point lies on one; see ``truth._row_band``), over the whole travel of the shapes in
    ``sweeps`` (shape id -> (y0, y1) mm of a scan), widened by ``margin_px`` for the line's own
    width, defocus and speckle (on the bench scenes less than 1e-7 of the laser light falls more
    than 10 rows from its true row). A scene that renders interreflections or subsurface
    scattering (``max_depth`` > 1; ``max_depth`` overrides the scene's) can show light anywhere:
    no band.
    """
    if (loaded.max_depth if max_depth is None else max_depth) > 1:
        return None
    from bench.render.truth import LaserPlane, _row_band

    lo, hi = _row_band(loaded.scene, loaded.camera, LaserPlane(loaded.lasers[0]), sweeps)
    H = loaded.camera.height
    row0, row1 = max(int(np.floor(lo)) - margin_px, 0), min(int(np.ceil(hi)) + margin_px + 1, H)
    return None if row1 - row0 >= 0.8 * H else (row0, row1)


def sensor_settings(loaded) -> SensorSettings:
    """The scene's sensor electronics as :class:`bench.model.sensor.SensorSettings`."""
    e = loaded.electronics
    cam = loaded.camera
    f_number = cam.f_number if cam.f_number > 0 else e["radiometric_f_number"]
    return SensorSettings(
        exposure_time_us=e["exposure_time_us"],
        quantum_efficiency=e["quantum_efficiency"],
        pixel_pitch_um=cam.pixel_pitch_um,
        f_number=f_number,
        wavelength_nm=loaded.lasers[0]["wavelength_nm"],
        full_well_e=e["full_well_e"],
        read_noise_e=e["read_noise_e"],
        gain_counts_per_e=e["gain_counts_per_e"] or None,
        black_level_counts=e["black_level_counts"],
        bits=int(e["bits"]),
        speckle_contrast=e["speckle_contrast"],
        magnification=cam.magnification,
        seed=loaded.seed,
    )


def laser_plane_calibration(camera, laser_geometry: dict) -> Calibration:
    """Image <-> laser-plane homography from the camera model (exact for chief rays).

    The plane coordinates are world x and height z above the belt (mm). Fitted on a grid of
    plane points projected through the float64 camera model.
    """
    m = np.asarray(laser_geometry["to_world"], dtype=np.float64)
    origin, normal = m[:3, 3], m[:3, 1] / np.linalg.norm(m[:3, 1])
    if abs(normal[1]) < 1e-9:
        raise ValueError("the laser sheet contains the scan direction: heights cannot be triangulated")
    xs, zs = np.meshgrid(np.linspace(-150, 150, 7), np.linspace(-20, 150, 7))
    ys = (normal @ origin - normal[0] * xs - normal[2] * zs) / normal[1]
    pts = np.stack([xs, ys, zs], -1).reshape(-1, 3)
    cols, rows = camera.project(pts)
    ok = np.isfinite(cols) & np.isfinite(rows)
    if ok.sum() < 0.5 * ok.size:
        raise ValueError("the laser sheet is mostly behind the camera: no image <-> sheet calibration")
    # The sheet must image to a 2-D region, not a line (camera centre in the sheet's plane).
    spread = np.linalg.svd(
        np.column_stack([cols[ok], rows[ok]]) - [cols[ok].mean(), rows[ok].mean()], compute_uv=False
    )
    if spread[1] < 1e-3 * max(spread[0], 1e-12):
        raise ValueError("the camera looks along the laser sheet: heights cannot be triangulated")
    calibration = Calibration.fit(cols[ok], rows[ok], xs.ravel()[ok], zs.ravel()[ok])
    back_x, back_z = calibration.to_plane(cols[ok], rows[ok])
    residual = np.max(np.hypot(back_x - xs.ravel()[ok], back_z - zs.ravel()[ok]))
    if not np.isfinite(residual) or residual > 1e-3:
        raise ValueError(f"image <-> sheet homography is ill-conditioned (residual {residual:.3g} mm)")
    return calibration


def height_sensitivity(calibration: Calibration, col: float, row: float) -> float:
    """d(row)/d(height) in px/mm at an image point (negative: higher is up in the image)."""
    x, h = calibration.to_plane(col, row)
    _, r1 = calibration.to_image(x, h + 0.5)
    _, r0 = calibration.to_image(x, h - 0.5)
    return float(r1 - r0)
