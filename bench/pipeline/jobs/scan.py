"""Scanning under motion: one profile per frame while the belt carries the objects along +y.

Every shape whose id does not contain ``belt`` rides the belt: between frames its vertices move
by the scan step through ``mitsuba.traverse`` (no reload, no recompile; the seed is an opaque
value, so a new seed per frame compiles nothing either). Each frame is rendered only in the band
of rows where the laser can appear (``render.laser_band``; a scene with interreflections renders
in full), and inside the band at the scene's spp only in the laser's core around the frame's true
crossings, the rest with fewer camera samples and the ambient's own directions
(``render.render_windowed``); it is then exposed, extracted
inside that band, converted to heights through the calibration and stacked into a range image.
The ray-cast truth of the same frame, cast before its render, gives the truth range image.
Tracing (truth, render) runs on the calling thread; exposure, cache store, extraction and the
frame's measurements run on one writer thread, frame k's while frame k+1 renders
(:mod:`bench.pipeline.jobs.render_gate`).

Frames are cached (band-sized, uncompressed) under the render cache, keyed by everything that
changes their pixels, so an interrupted scan resumes where it stopped and a re-run with another
extractor renders nothing. Outputs are written only at the end, each atomically.

A scan always completes: frames where the extractor fails, crashes or returns garbage are
invalid rows of the range image (counted in ``scan_scores.json`` ``"extractor_failures"``), a
scan with no valid point writes an empty cloud. Bad arguments fail in one line before anything
is rendered or written (:func:`check_scan_args`); the outputs are staged beside ``out_dir`` and
moved in together, so one folder never mixes two scans.

Outputs in ``out_dir``: ``range.png`` + ``range.json`` (uint16 raw, resolutions/offsets, 0 =
invalid), ``range.exr`` (float32 heights, NaN invalid), ``truth_range.exr``, ``cloud.ply``
(valid points only), ``scan_scores.json``, ``truth_states.png`` (uint8 per pixel: the index of its
truth state in ``scan_truth.STATE_ORDER``: 0 edge, 1 valid, 2 laser_shadow, 3 camera_occluded,
4 no_target).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from bench.errors import UserInputError
from bench.metrics import point_sigma, scan_truth
from bench.metrics.partial_lines import cut_lines
from bench.metrics.range_scores import compare
from bench.metrics.rangeimage import (
    SCAN_OFFSET_Z_MM,
    SCAN_RESOLUTION_Z_MM,
    RangeImage,
    representable,
    scan_range_image,
)
from bench.metrics.rectify import DEFAULT_RULE, RULES, rectify
from bench.metrics.scan_geometry import LaserPlane, ScanMotion, measuring_grid, scan_points
from bench.model import exposure, sensor
from bench.pipeline.frames import cached_frames
from bench.pipeline.frames import render_cache as cache
from bench.pipeline.frames.frame import Frame, FrameRequest
from bench.pipeline.jobs import scan_metric
from bench.pipeline.jobs.render_gate import RenderGate
from bench.pipeline.jobs.scan_files import write_scan  # noqa: F401 (callers know it as scan.write_scan)
from bench.render.truth_batches import ScanTruths


@dataclasses.dataclass
class ScanResult:
    """A finished scan.

    Attributes
    ----------
    heights : (F, W) float64, mm, NaN where the extractor reported no line (native grid)
    truth : (F, W) float64, mm, NaN where the truth has no valid crossing (native grid)
    range_image : RangeImage
        The rectified range image: uniform metric x and y in the world frame, motion undone
        (``bench.metrics.scan_geometry``).
    scores : dict (see ``bench.metrics.range_scores.compare``), on the rectified grid
    timings : dict of seconds (render, truth, extract, total) and cache hits
    states : (F, W) int64 or None, index into ``scan_truth.STATE_ORDER`` per pixel (native grid)
    native : RangeImage or None
        The per-column image: row k is frame k, column c is image column c.
    truth_rectified : (H, W') float64 or None, the truth on the rectified grid
    points : dict of (N,) arrays or None
        The measured points (``bench.metrics.point_cloud`` fields, plus ``sigma_mm``: the
        predicted 1-sigma height uncertainty, NaN where the model does not hold).
    sigma_rectified : (H, W') float64 or None, mm: the sigma of the point each rectified cell holds
    """

    heights: np.ndarray
    truth: np.ndarray
    range_image: RangeImage
    scores: dict
    timings: dict
    states: np.ndarray | None = None
    native: RangeImage | None = None
    truth_rectified: np.ndarray | None = None
    points: dict | None = None
    sigma_rectified: np.ndarray | None = None


def _move(params, moving: dict, shift: float) -> None:
    """Put every riding shape at its rest position shifted by ``shift`` mm along y."""
    for name, v0 in moving.items():
        params[name] = (v0 + np.array([0.0, shift, 0.0])).astype(np.float32).ravel()
    params.update()


#: Frames whose row bounds the writer thread computes in one call (one frame a call cost 1.0 s
#: of CPU over a 200-frame scan, the whole scan at once 0.6 s).
SIGMA_FRAMES = 25
#: The largest belt step (and x spacing) a scan takes, mm: beyond it a range image is no image.
MAX_STEP_MM = 1000.0


class ScanError(UserInputError):
    """Bad scan input (one line)."""


def check_scan_args(
    *,
    frames: int,
    step_mm: float | None = None,
    start_mm: float | None = None,
    threshold: float | None = None,
    x_spacing_mm: float | None = None,
    rule: str = DEFAULT_RULE,
) -> None:
    """ScanError (one line) unless every scan argument is usable; checked before any work."""
    if frames <= 0:
        raise ScanError(f"--frames must be > 0, got {frames}")
    if step_mm is not None and not (math.isfinite(step_mm) and 0 < step_mm <= MAX_STEP_MM):
        raise ScanError(f"--step must be a positive number of mm up to {MAX_STEP_MM:g}, got {step_mm}")
    if x_spacing_mm is not None and not (math.isfinite(x_spacing_mm) and 1e-3 <= x_spacing_mm <= MAX_STEP_MM):
        raise ScanError(
            f"--x-spacing must be a number of mm from 0.001 to {MAX_STEP_MM:g}, got {x_spacing_mm}"
        )
    if rule not in RULES:
        raise ScanError(f"--grid-rule must be one of {', '.join(RULES)}, got {rule!r}")
    if start_mm is not None and not math.isfinite(start_mm):
        raise ScanError(f"--start must be a finite number of mm, got {start_mm}")
    if threshold is not None and not (math.isfinite(threshold) and threshold >= 0):
        raise ScanError(f"--threshold must be a finite number of counts >= 0, got {threshold}")


def _moving_shapes(loaded):
    """{traverse key: (N, 3) float64 initial vertex positions} of the shapes riding the belt."""
    import mitsuba as mi

    params = mi.traverse(loaded.scene)
    moving = {}
    for key in params.keys():
        if key.endswith(".vertex_positions") and "belt" not in key.split(".")[0]:
            moving[key] = np.array(params[key], dtype=np.float64).reshape(-1, 3)
    return params, moving


def _preload_extractor(name: str) -> threading.Thread | None:
    """Start importing a built-in extractor on a daemon thread (None for a plugin: those are
    only ever imported in their worker). A failure there is left for the runner to report."""
    from extractors import registry

    def load():
        try:
            registry.load(name)
        except Exception:  # noqa: BLE001 - the runner loads it again and says what is wrong
            pass

    try:
        if not registry.is_trusted(name):
            return None
    except Exception:  # noqa: BLE001 - an unknown name is the runner's one-line error
        return None
    thread = threading.Thread(target=load, name="extractor-preload", daemon=True)
    thread.start()
    return thread


def run_scan(
    source,
    *,
    frames: int,
    step_mm: float | None,
    extractor: str,
    start_mm: float | None = None,
    threshold: float | None = None,
    variant: str | None = None,
    spp: int | None = None,
    cache_root=None,
    full_frame: bool = False,
    progress: Callable[[int, int], None] | None = None,
    params: dict | None = None,
    calibration=None,
    x_spacing_mm: float | None = None,
    rule: str = DEFAULT_RULE,
) -> ScanResult:
    """Scan ``frames`` frames, moving the objects ``step_mm`` along +y between them.

    ``threshold`` (counts above background) is passed to extractors that declare it: the frames
    carry ambient-lit edges (a lit object top over its darker, occluded surroundings) that a
    noise-level threshold reads as lines.
    ``start_mm`` is the objects' shift along y at the first frame (default: the scan is centred on
    them). Entering objects occlude the line partially (the sheet has a thickness): the extractors
    then report the visible half of the line where the ray-cast truth (chief ray of the line
    centre) says occluded, a real edge artefact of triangulation sensors.
    ``full_frame=True`` is the naive path (whole frame at full spp, no band, no cache) used by
    the benchmark to measure what the skips save. ``params``: scene parameter overrides
    (``bench.render.scene.parse_overrides``), part of every frame's cache key.
    ``calibration``: measure with this image <-> laser-plane map (e.g. one fitted by
    ``laserbench calibrate``) in place of the scene's true one; the truth stays the ray caster's.
    ``x_spacing_mm`` and ``rule``: the rectified grid (``bench.metrics.rectify``; default spacing:
    the finest mm per pixel over the measuring range).
    """
    check_scan_args(
        frames=frames,
        step_mm=step_mm,
        start_mm=start_mm,
        threshold=threshold,
        x_spacing_mm=x_spacing_mm,
        rule=rule,
    )
    # A built-in extractor's module (numba and its kernels, ~0.5 s) imports on a helper thread
    # while the scene loads and the probe renders (Dr.Jit releases the GIL while it traces).
    preload = _preload_extractor(extractor)
    from bench.pipeline.frames import interreflection
    from bench.pipeline.isolation.runner import ExtractorRunner
    from bench.render import param_check, scene
    from bench.render import radiance as render

    t_start = time.perf_counter()
    overrides = dict(params or {})  # `params` is reused below for Mitsuba's scene parameters
    loaded = scene.load(source, variant=variant, **scene.load_overrides(overrides, spp=spp))
    param_check.warn_mismatches(loaded)  # before the band sensors change what it renders
    step = float(step_mm if step_mm is not None else loaded.electronics["scan_step_mm"])
    params, moving = _moving_shapes(loaded)
    rest_meshes = scan_truth.scene_meshes(params)  # as loaded: before any motion (auto exposure moves)
    if not moving:
        raise ScanError(f"{source.path}: no shape rides the belt (every shape id contains 'belt')")
    if start_mm is None:
        # Centre the scanned travel on the objects (their entry and exit need --start).
        y_mid = (
            min(v[:, 1].min() for v in moving.values()) + max(v[:, 1].max() for v in moving.values())
        ) / 2
        start = -y_mid - (frames - 1) * step / 2
    else:
        start = float(start_mm)
    travel = (start, start + (frames - 1) * step)
    sweeps = {name.split(".")[0]: travel for name in moving}
    # The direct-lighting skip, measured: bounces that add nothing a pixel records are dropped. A
    # scene declaring direct light only is rendered so whatever the probe finds (it can only warn):
    # its probe runs after the frames, beside the single-core scoring (`probe_after`).
    probe_after = not full_frame and loaded.max_depth == 1
    probe = None
    if not (full_frame or probe_after):
        probe = interreflection.probe(loaded, source, variant=variant, cache_root=cache_root)
    depth = loaded.max_depth if probe is None else probe["depth"]
    integrator = None
    if depth < loaded.max_depth:
        import mitsuba as mi

        integrator = mi.load_dict({"type": "laser_split", "max_depth": depth})
    band = None if full_frame else render.laser_band(loaded, sweeps=sweeps, max_depth=depth)
    row0, row1 = band or (0, loaded.camera.height)
    windowed = band is not None and render.can_render_windowed(loaded, integrator)
    # Every crossing of the whole travel lies in the band: the truth searches it instead of
    # recomputing the rows from the surfaces each frame.
    truth_rows = (float(row0), float(row1 - 1)) if band else None
    truths = ScanTruths(
        loaded,
        rest_meshes,
        {key.split(".")[0] for key in moving},
        start + step * np.arange(frames),
        truth_rows,
    )
    settings = render.sensor_settings(loaded)
    exposure_used = None
    if loaded.electronics.get("auto_exposure"):
        # One exposure for the whole scan (a sensor does not re-expose per profile), chosen on
        # the middle frame.
        _move(params, moving, start + (frames // 2) * step)
        laser, ambient, _ = render.render_radiance(
            loaded, seed=loaded.seed, band=band, background_spp=0, integrator=integrator
        )
        settings, exposure_used = exposure.resolve(settings, laser, ambient, auto=True)
    # The renderer's Monte Carlo noise at this spp, a relative std of a line pixel's laser light:
    # the middle frame rendered with two seeds (bench.metrics.point_sigma adds it to the bound).
    # A windowed scan traces its line in the laser core only: that core, as the frames trace it
    # (2 x ~20 ms against 2 x ~115 ms for the band on profile_target).
    mid = frames // 2
    _move(params, moving, start + mid * step)
    seeds = (loaded.seed + 7919, loaded.seed + 7920)
    t_peek = 0.0
    if windowed:
        t0 = time.perf_counter()
        mid_truth = truths.peek(mid)  # cast in the batch the scan casts anyway (its time is truth_s's)
        t_peek = time.perf_counter() - t0
        mc = [render.render_laser_core(loaded, mid_truth, band, seed=s, integrator=integrator) for s in seeds]
    else:
        mc = [
            render.render_radiance(loaded, seed=s, band=band, background_spp=0, integrator=integrator)[0][
                row0:row1
            ]
            for s in seeds
        ]
    render_noise = point_sigma.render_noise(*mc)
    true_calibration = render.laser_plane_calibration(loaded.camera, loaded.lasers[0])
    measure = true_calibration if calibration is None else calibration
    W = loaded.camera.width
    heights = np.full((frames, W), np.nan)
    line_rows = np.full((frames, W), np.nan)  # measured subpixel rows (full-image px)
    peaks = np.full((frames, W), np.nan)
    # The line model of every measured point (bench.metrics.point_sigma): peak above background
    # (counts), width (px), background (counts) and why the model fails (flag bits).
    # row_sigma_px: the Cramér-Rao bound on each line's row, computed on the writer thread while
    # later frames render (rather than after the scan), SIGMA_FRAMES frames at a time.
    line_model = {
        name: np.full((frames, W), np.nan) for name in ("peak", "width", "background", "row_sigma_px")
    }
    line_flags = np.zeros((frames, W), dtype=np.int64)
    truth_line_rows = np.full((frames, W), np.nan)
    truth_heights = np.full((frames, W), np.nan)
    edge = np.zeros((frames, W), dtype=bool)
    states = np.zeros((frames, W), dtype=np.int64)
    riding = {key.split(".")[0] for key in moving}
    plane = LaserPlane.from_pose(loaded.lasers[0]["to_world"])
    motion = ScanMotion(start, step, frames)
    # Cloud-to-mesh distances are measured frame by frame on the writer thread, while the next
    # frame renders (Dr.Jit and the distance kernel both release the GIL): the same numbers as
    # measuring them after the scan, without the wait (~3 ms a profile_target frame).
    c2m: dict = {}
    t_c2m = [0.0]

    def c2m_start():
        t0 = time.perf_counter()
        c2m["d"] = scan_truth.CloudToMesh(
            [m for name, m in rest_meshes.items() if name not in riding],
            [m for name, m in rest_meshes.items() if name in riding],
        )
        t_c2m[0] += time.perf_counter() - t0

    def c2m_frame(cols, rows, height, shift):
        t0 = time.perf_counter()
        x, z = measure.to_plane(cols, rows)
        y = plane.y_of(x, z)
        measured = representable(height)  # out of the range image's span: no measurement
        c2m["d"].add(np.column_stack([x, y, z])[measured], shift)
        t_c2m[0] += time.perf_counter() - t0

    t_render = t_extract = 0.0
    t_truth = t_peek
    hits = 0
    # One request for the whole scan: the scene is read and hashed once, not once per frame.
    request = FrameRequest(source, variant=variant, spp=loaded.spp, band=True, params=overrides)
    from extractors import registry

    extract_params = {}
    if threshold is not None and registry.is_trusted(extractor):
        extract_params["threshold"] = float(threshold)
        # A parameter the extractor rejects is the user's one-line error, not one per frame.
        registry.load(extractor).resolve_params(extract_params)
    failures: dict[str, int] = {}
    first_failure = ""
    from concurrent.futures import ThreadPoolExecutor

    # Cache writes overlap the next frame's render (Dr.Jit releases the GIL while it runs).
    writer = ThreadPoolExecutor(max_workers=1)  # one thread: its jobs run in submission order
    pending = [writer.submit(c2m_start)]
    stopped = threading.Event()  # set when the scan is interrupted: queued measurements skip
    exposure_failed = threading.Event()  # queued cache stores skip (an interrupt still stores)
    gate = RenderGate()  # frame k's writer jobs wait for frame k+1's render (bench.pipeline.jobs.render_gate)

    def expose_frame(k: int, frame: Frame, seed: int) -> None:
        """Fill in frame ``k``'s counts from its radiance (writer thread)."""
        gate.wait(k)
        try:
            frame.frame = sensor.expose(frame.laser, frame.ambient, settings, seed=seed)
        except BaseException:
            exposure_failed.set()  # nothing queued after it may store or measure the frame
            stopped.set()
            raise

    def measure_frame(runner, k: int, frame: Frame, shift: float) -> None:
        """Extract frame ``k`` and record its line, line model and truth (writer thread)."""
        nonlocal t_extract, first_failure
        gate.wait(k)
        if stopped.is_set():
            return
        t3 = time.perf_counter()
        outcome = runner.run(
            extractor, frame.frame, saturation_level=sensor.full_scale(settings), params=extract_params
        )
        t_extract += time.perf_counter() - t3
        if outcome.status == "ok":
            rows = outcome.result.rows + row0
            cols = np.arange(W, dtype=np.float64)
            heights[k] = measure.height_mm(cols, rows)
            line_rows[k] = rows
            peaks[k] = outcome.result.peak
            model = point_sigma.frame_line_model(
                frame.frame, outcome.result.rows, outcome.result.width, outcome.result.saturated
            )
            for name in ("peak", "width", "background"):
                line_model[name][k] = model[name]
            line_flags[k] = model["flags"]
            c2m_frame(cols, rows, heights[k].copy(), shift)
        else:  # the frame's profile stays invalid (NaN): missing data stays missing
            failures[outcome.status] = failures.get(outcome.status, 0) + 1
            first_failure = first_failure or outcome.message
        truth_heights[k], edge[k], states[k] = scan_truth.frame_truth(frame.truth, W)
        truth_line_rows[k] = scan_truth.truth_rows(frame.truth, W, truth_heights[k])
        if (k + 1) % SIGMA_FRAMES == 0 or k == frames - 1:
            done = slice(k - k % SIGMA_FRAMES, k + 1)  # this frame and the ones since the last call
            line_model["row_sigma_px"][done] = point_sigma.row_sigma_px(
                *(line_model[name][done] for name in ("peak", "width", "background")), settings, render_noise
            )

    if preload is not None:
        preload.join()
    with writer, ExtractorRunner([extractor]) as runner:
        try:
            for k in range(frames):
                shift = start + k * step
                seed = loaded.seed + k

                def build(k=k, shift=shift, seed=seed):
                    nonlocal t_render, t_truth
                    _move(params, moving, shift)
                    t0 = time.perf_counter()
                    # The truth first: the windowed render traces the laser around its crossings.
                    table = truths.table(k)
                    t1 = time.perf_counter()
                    if windowed:  # the laser only where the truth says it can fall
                        # The writer takes up frame k-1 once this frame's kernels are launched.
                        laser, ambient, _ = render.render_windowed(
                            loaded,
                            table,
                            band,
                            seed=seed,
                            integrator=integrator,
                            on_launched=lambda: gate.begin(k),
                        )
                    else:  # only the band is exposed and searched: rows outside it are not rendered
                        gate.begin(k)  # the writer takes up frame k-1 while this render runs
                        laser, ambient, _ = render.render_radiance(
                            loaded, seed=seed, band=band, background_spp=0, integrator=integrator
                        )
                        laser, ambient = laser[row0:row1], ambient[row0:row1]
                    t2 = time.perf_counter()
                    t_truth += t1 - t0
                    t_render += t2 - t1
                    meta = {
                        "scene": source.name,
                        "scan_shift_mm": shift,
                        "band_rows": [row0, row1],
                        "seed": seed,
                        "inputs": loaded.inputs,
                    }
                    unexposed = np.zeros((0, 0), dtype=np.uint8)
                    built = Frame(unexposed, laser, ambient, table, true_calibration, settings, meta)
                    # The exposure (numpy: speckle, photon and read noise) is this frame's first job
                    # on the writer thread, while this thread traces the next frame; the cache store
                    # and the measurements queued after it see the counts.
                    pending.append(writer.submit(expose_frame, k, built, seed))
                    return built

                if full_frame:
                    frame = build()
                else:
                    key = request.key_for(
                        seed=seed,
                        extra={
                            "scan_shift_mm": f"{shift:.9g}",
                            "band": f"{row0}:{row1}",
                            "max_depth": depth,
                            "exposure_time_us": f"{settings.exposure_time_us:.9g}",
                            # How the frame was traced: laser windows and the ambient's own spp.
                            "render": render.render_signature(loaded.spp) if windowed else "band",
                        },
                    )

                    def store_async(fn, *args, **kwargs):
                        def store():
                            if not exposure_failed.is_set():  # a frame without counts is never stored
                                fn(*args, **kwargs)

                        pending.append(writer.submit(store))

                    frame, _, hit = cached_frames.obtain(
                        source.path,
                        key,
                        build,
                        root=cache.cache_dir(cache_root),
                        store_async=store_async,
                    )
                    hits += hit
                gate.begin(k)  # a cached frame: nothing renders, nothing to wait for
                # Extraction and the frame's measurements run on the writer thread, in frame order,
                # while this thread renders the next frame.
                pending.append(writer.submit(measure_frame, runner, k, frame, shift))
                if progress:
                    progress(k + 1, frames)
            gate.open_all()
            for job in pending:
                # Surface a bench bug in the writer's jobs (an unusable cache only warns).
                job.result()
        except BaseException:
            stopped.set()
            gate.open_all()
            raise
    probing = None
    if probe_after:
        _move(params, moving, 0.0)  # the scene as loaded, as the probe's cache key says
        probing = ThreadPoolExecutor(max_workers=1, thread_name_prefix="probe")
        probed = probing.submit(interreflection.probe, loaded, source, variant=variant, cache_root=cache_root)
    # A height the range image cannot hold is invalid, never clipped; the column grid is the
    # sensor's, placed on the belt plane at the band's last row.
    # A line cut by a shadow or occlusion boundary is no measurement (bench.metrics.partial_lines),
    # judged by the extractor's peak and by the brightest recorded pixel at the line.
    cut = cut_lines(line_rows, peaks, line_model["peak"])
    heights[cut] = np.nan
    native, heights, out_of_range = scan_range_image(
        heights, measure, step_mm=-step, row=row1 - 1.0, offset_y=-start
    )
    native.meta.update(grid="native", **scan_metric.native_note(row1 - 1.0))
    grid = measuring_grid(
        measure, plane, width=W, band_rows=(row0, row1 - 1.0), motion=motion, x_spacing_mm=x_spacing_mm
    )
    points = scan_points(measure, plane, line_rows, motion, keep=np.isfinite(heights))
    points["peak"] = peaks[points["frame"], points["col"]]
    points["sigma_mm"], point_flags = scan_metric.point_sigmas(
        points, measure, line_rows, line_model, line_flags, cut, heights, settings, extractor, render_noise
    )
    rectified, source_index = rectify(points["x_mm"], points["y_mm"], points["z_mm"], grid, rule=rule)
    truth_grid, truth_edge = scan_metric.rectified_truth(
        true_calibration, plane, motion, grid, rule, points, truth_line_rows, truth_heights, edge
    )
    image = RangeImage.from_heights(
        rectified,
        resolution_z=SCAN_RESOLUTION_Z_MM,
        offset_z=SCAN_OFFSET_Z_MM,
        **grid.geometry(),
    )
    image.meta.update(grid="rectified", rule=rule, x_spacing_mm=grid.resolution_x, scan=motion.record())
    # Pixel scores on the native grid, where a hole is a pixel the sensor measured nothing in; the
    # same on the rectified grid against the truth rectified alike.
    scores = compare(native, truth_heights, edge)
    scores["rectified"] = compare(image, truth_grid, truth_edge)
    sigma_of = np.append(points["sigma_mm"], np.nan)  # index -1 (an empty cell) reads NaN
    sigma_grid = sigma_of[source_index]
    scores["uncertainty"] = point_sigma.summary(
        image.heights_mm, truth_grid, sigma_grid, point_flags, extractor=extractor
    )
    scores["uncertainty"]["render_noise"] = render_noise
    scores["grid"] = {
        "rectified": {**grid.geometry(), "width": grid.width, "height": grid.height, "rule": rule}
    }
    scores["scan"] = motion.record()
    if calibration is not None:
        # The same measured rows through the scene's true map: the calibration's share of the
        # error, with no extra render (bench.metrics.calibration_budget).
        from bench.metrics.calibration_budget import budget

        cols = np.broadcast_to(np.arange(W, dtype=np.float64), line_rows.shape)
        true_map = np.asarray(true_calibration.height_mm(cols, line_rows), dtype=np.float64)
        true_map[~np.isfinite(heights)] = np.nan  # the same points: cut and out-of-range ones too
        scores["calibration_budget"] = budget(heights, true_map, truth_heights, edge)
    scores["out_of_range"] = int(out_of_range.sum())
    scores["cut_lines"] = int(cut.sum())
    scores["truth_states"] = scan_truth.truth_states(states)
    scores["cloud_to_mesh_mm"] = c2m["d"].summary()
    scores["objects"] = scan_metric.object_tops(native, truth_heights, moving, edge)
    if probing is not None:
        with probing:
            probe = probed.result()
    scores["interreflection"] = probe
    scores["scene_inputs"] = loaded.inputs
    scores["extractor_failures"] = {"by_status": failures, "first_message": first_failure}
    scores["exposure"] = exposure_used or {"mode": "fixed", "exposure_time_us": settings.exposure_time_us}
    timings = {
        "total_s": time.perf_counter() - t_start,
        "render_s": t_render,
        "truth_s": t_truth,
        "extract_s": t_extract,
        "cloud_to_mesh_s": t_c2m[0],  # on the writer thread, overlapping the renders
        "cache_hits": hits,
        "frames": frames,
        "band_rows": [row0, row1],
        "full_frame": full_frame,
        # windowed: laser windows from the truth (render.render_windowed); band: the band render
        "render_mode": "windowed" if windowed else ("full_frame" if full_frame else "band"),
    }
    return ScanResult(
        heights, truth_heights, image, scores, timings, states, native, truth_grid, points, sigma_grid
    )
