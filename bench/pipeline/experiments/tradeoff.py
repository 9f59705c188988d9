"""The ``tradeoff`` experiment: the triangulation angle against coverage and height resolution.

For each angle the sensor is designed from the same datasheet figures and part
(:func:`bench.pipeline.jobs.design.design`, into ``OUT/designs/angle_<A>/``) and the part is scanned
with the ray-cast truth alone (:func:`bench.render.truth.compute_truth` per frame while the part
moves along +y, as ``scan`` does; nothing is rendered). Each angle is one cell of the sweep engine
(:func:`bench.pipeline.sweep.engine.run_cells`), so a fine angle grid spreads over Dask workers.

Coverage (the part's *top surface* measured)
    The top surface is the part as seen from straight above: an (x, y) grid over the part's
    footprint, ``x`` cells :data:`CELLS_PER_COLUMN` columns wide at the belt (the widest column
    spacing, so every cell gets a column), ``y`` the scan positions; a cell belongs to it where a
    vertical ray from above first hits the part (not the belt), at that hit's height. A cell is
    *measured* when, at its scan position, a ``valid`` truth crossing (laser reaches it, camera sees
    it) falls in its x range within :func:`height_tolerance` of its top height. ``coverage`` =
    measured cells / top-surface cells: what laser shadow and camera occlusion leave of the top.
Predicted uncertainty at mid-range (``sigma_z_mm``)
    :func:`bench.model.uncertainty.sigma_z_mm` for the line the auto exposure aims for
    (:mod:`bench.model.exposure`: its peak at ``TARGET_FRACTION`` of full scale over the speckle
    highs; the design's exposure estimate puts a matte part's line at mid-range there), its width
    the sheet's waist seen by the camera (sigma = waist/2 · M · cos(angle) / pitch, px), over the
    ambient light a matte part reflects; divided by the design's sensitivity, in quadrature with
    the speckle limit at the scene's contrast.

``render_angles`` adds a rendered scan (:func:`bench.pipeline.jobs.scan.run_scan`, written to
``OUT/scans/angle_<A>/``) at those angles, for measured errors beside the prediction.

Writes ``tradeoff.csv`` (:data:`TRADEOFF_COLUMNS`), ``tradeoff.md`` and ``tradeoff.png`` (coverage
and sigma_z against the angle).
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio
from bench.errors import UserInputError, one_line
from bench.model import exposure, sensor, uncertainty
from bench.pipeline.experiments.cells import markdown_table

__all__ = [
    "TRADEOFF_COLUMNS",
    "TradeoffError",
    "coverage_scan",
    "midrange_sigma",
    "parse_angles",
    "run_tradeoff",
    "tradeoff_cell",
]

TRADEOFF_COLUMNS = (
    "angle_deg",
    "coverage",
    "sensitivity_px_per_mm",
    "range_mm",
    "mm_per_px_x",
    "sigma_z_mm",
    "sigma_z_noise_mm",
    "sigma_z_speckle_mm",
    "dof_mm",
    "top_cells",
    "measured_median_abs_error_mm",
    "measured_coverage",
)
#: Width of a coverage cell along x, in sensor columns at the belt (> 1: no cell falls between two).
CELLS_PER_COLUMN = 2.0
#: A vertical ray's hit above this height (mm) lies on the part, not on the belt (z = 0).
PART_MIN_HEIGHT_MM = 1e-3
#: Scan positions across the part's footprint when no step is given.
DEFAULT_POSITIONS = 200
#: Matte part under the constant ambient light, when the design module does not say otherwise.
PART_ALBEDO = 0.5


class TradeoffError(UserInputError):
    """Bad trade-off input, or no angle that admits a design (one line)."""


def parse_angles(text: str | Sequence[float]) -> list[float]:
    """Angles (deg) from ``"15,25,35,45"`` or a sequence; unique, in the order given."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out = []
    for item in items:
        try:
            value = float(item)
        except (TypeError, ValueError):
            raise TradeoffError(f"--angles: {str(item).strip()!r} is not a number of degrees") from None
        if not (math.isfinite(value) and 0 < value < 90):
            raise TradeoffError(f"--angles: {value:g} is not an angle in (0, 90) deg")
        out.append(value)
    if not out:
        raise TradeoffError("--angles: give at least one angle, e.g. 15,25,35,45")
    return list(dict.fromkeys(out))


def _folder(angle: float) -> str:
    return f"angle_{angle:g}"


def _datasheet(fields: Mapping[str, Any], angle: float):
    """A ``Datasheet`` from the given figures (None: the design's default) at ``angle``."""
    from bench.pipeline.jobs.design import Datasheet

    known = {f.name for f in dataclasses.fields(Datasheet)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise TradeoffError(f"tradeoff: the design takes no {', '.join(unknown)}")
    given = {k: v for k, v in fields.items() if v is not None}
    if "name" in known and "name" not in given:
        # Each angle's design is its own scene: `run` on it writes results/<stem>_angle<A>/.
        stem = re.sub(r"[^A-Za-z0-9_.-]", "_", Path(given["part"]).stem).strip("._-") or "part"
        given["name"] = f"{stem}_angle{angle:g}"
    return Datasheet(**{**given, "angle_deg": float(angle)})


# ------------------------------------------------------------------------- truth-only coverage


def _riding(loaded) -> tuple[Any, dict[str, np.ndarray]]:
    """Mitsuba parameters and {key: (N, 3) rest vertices} of the shapes riding the belt (as ``scan``)."""
    import mitsuba as mi

    params = mi.traverse(loaded.scene)
    moving = {
        key: np.array(params[key], dtype=np.float64).reshape(-1, 3)
        for key in params.keys()
        if key.endswith(".vertex_positions") and "belt" not in key.split(".")[0]
    }
    return params, moving


def _shift(params, moving: Mapping[str, np.ndarray], dy: float) -> None:
    for key, v0 in moving.items():
        params[key] = (v0 + np.array([0.0, dy, 0.0])).astype(np.float32).ravel()
    params.update()


def _top_heights(scene, xs: np.ndarray, ys: np.ndarray, z_from: float) -> np.ndarray:
    """(len(ys), len(xs)) height of the first hit of a vertical ray down at each (x, y), NaN where
    it misses or lands on the belt: the part's top surface (parts at rest)."""
    import drjit as dr
    import mitsuba as mi

    gx, gy = np.meshgrid(xs, ys)
    n = gx.size
    origin = mi.Point3f(
        mi.Float(gx.ravel().astype(np.float32)),
        mi.Float(gy.ravel().astype(np.float32)),
        mi.Float(np.full(n, z_from, dtype=np.float32)),
    )
    si = scene.ray_intersect(mi.Ray3f(origin, mi.Vector3f(0.0, 0.0, -1.0)))
    valid, z = si.is_valid(), si.p.z
    dr.eval(valid, z)
    z = np.where(valid.numpy(), z.numpy().astype(np.float64), np.nan).reshape(gx.shape)
    return np.where(z > PART_MIN_HEIGHT_MM, z, np.nan)


def height_tolerance(cell_mm: float) -> float:
    """How far (mm) a crossing may lie from its cell's top height and still measure it: a quarter
    millimetre plus the rise of a 63° slope across two cells (sloped tops are sampled off-centre)."""
    return 0.25 + 4.0 * cell_mm


def coverage_scan(loaded, *, step_mm: float | None = None) -> dict[str, Any]:
    """Top-surface coverage of the loaded scene's riding parts by truth-only scanning.

    Parameters
    ----------
    loaded : bench.render.scene.LoadedScene
    step_mm : float or None
        Scan step (mm, the y cell size); None: the footprint's y extent / :data:`DEFAULT_POSITIONS`.

    Returns
    -------
    dict
        ``coverage`` (float, NaN when the part has no top cell), ``top_cells``, ``measured_cells``
        (int), ``frames``, ``cell_x_mm``, ``step_mm``, ``truth_s``.
    """
    from bench.render import radiance, truth

    params, moving = _riding(loaded)
    if not moving:
        raise TradeoffError(f"{loaded.source.path}: no shape rides the belt")
    verts = np.concatenate(list(moving.values()))
    (x0, y0, _), (x1, y1, z1) = verts.min(axis=0), verts.max(axis=0)
    step = float(step_mm) if step_mm else max((y1 - y0) / DEFAULT_POSITIONS, 1e-3)
    camera, laser = loaded.camera, loaded.lasers[0]
    (c_lo, c_hi), _ = camera.project(np.array([[-0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]))
    cell = CELLS_PER_COLUMN / abs(float(c_hi - c_lo))  # mm: columns are widest apart at the belt
    nx = max(int(math.ceil((x1 - x0) / cell)), 1)
    xs = x0 + (np.arange(nx) + 0.5) * cell
    ys = y0 + step / 2 + np.arange(max(int(math.floor((y1 - y0) / step)), 1)) * step
    top = _top_heights(loaded.scene, xs, ys, z1 + 10.0)
    present = np.isfinite(top)
    # The part point at y sits on the laser plane (y = 0) when shifted by -y.
    sweeps = {key.split(".")[0]: (float(-ys[-1]), float(-ys[0])) for key in moving}
    band = radiance.laser_band(loaded, sweeps=sweeps, max_depth=1)
    rows = (float(band[0]), float(band[1] - 1)) if band else None
    calibration = radiance.laser_plane_calibration(camera, laser)
    tol = height_tolerance(cell)
    measured = np.zeros_like(present)
    t0 = time.perf_counter()
    try:
        for j, y in enumerate(ys):
            if not present[j].any():
                continue
            _shift(params, moving, -float(y))
            # The centre plane's states only: valid vs shadowed vs occluded is what coverage asks.
            table = truth.compute_truth(loaded.scene, camera, laser, row_range=rows, step_edges=False)
            ok = (table.state == "valid") & np.isfinite(table.rows)
            x, z = calibration.to_plane(table.cols[ok].astype(np.float64), table.rows[ok])
            i = np.floor((np.asarray(x) - x0) / cell).astype(np.int64)
            inside = (i >= 0) & (i < nx)
            i, z = i[inside], np.asarray(z)[inside]
            hit = np.abs(z - top[j, i]) <= tol  # NaN top (no part): never
            measured[j, i[hit]] = True
    finally:
        _shift(params, moving, 0.0)
    top_cells, got = int(present.sum()), int((measured & present).sum())
    return {
        "coverage": got / top_cells if top_cells else math.nan,
        "top_cells": top_cells,
        "measured_cells": got,
        "frames": int(len(ys)),
        "cell_x_mm": cell,
        "step_mm": step,
        "truth_s": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------- predicted sigma_z


def _matte_part(loaded, sheet) -> tuple[float, float]:
    """(part albedo, ambient radiance W/(mm² sr)) of a design: the scene's declared values, else the
    datasheet's, else the design module's constants."""
    from bench.pipeline.jobs import design

    out = []
    for name, default in (("part_albedo", PART_ALBEDO), ("ambient_radiance", 0.0)):
        value = loaded.params.get(name, getattr(sheet, name, getattr(design, name.upper(), default)))
        out.append(float(value))
    return out[0], out[1]


def midrange_sigma(
    loaded,
    angle_deg: float,
    sensitivity_px_per_mm: float,
    *,
    part_albedo: float = PART_ALBEDO,
    ambient_radiance: float = 0.0,
    exposure_time_us: float | None = None,
    peak_scale: float = 1.0,
) -> dict[str, float]:
    """Predicted 1-sigma height uncertainty (mm) of a matte part's line at mid-range.

    The line (see the module docstring): ``peak_scale`` times the auto exposure's target peak
    (a fixed exposure: its ratio to the auto estimate), sigma ``waist/2 · M · cos(angle) / pitch``
    px, over the ambient light ``part_albedo · ambient_radiance`` a matte part reflects during
    ``exposure_time_us`` (None: the scene's; an auto-exposed scene's is a placeholder). Returns
    ``sigma_z_mm``, ``noise_mm``, ``speckle_mm``, ``peak_counts``, ``width_px``,
    ``background_counts``.
    """
    from bench.render import radiance

    settings = radiance.sensor_settings(loaded)
    if exposure_time_us is not None:
        settings = dataclasses.replace(settings, exposure_time_us=float(exposure_time_us))
    cam = loaded.camera
    gain = sensor.gain_counts_per_e(settings)
    reflected = part_albedo * ambient_radiance
    background = settings.black_level_counts + gain * sensor.electrons_per_radiance(settings) * reflected
    target = exposure.TARGET_FRACTION * sensor.full_scale(settings)
    target /= 1.0 + exposure.SPECKLE_SIGMAS * settings.speckle_contrast
    peak = max(peak_scale * target - background, 0.0)
    waist = float(loaded.lasers[0]["waist_mm"])
    width = (waist / 2) * cam.magnification * math.cos(math.radians(angle_deg)) / (cam.pixel_pitch_um * 1e-3)
    speckle = uncertainty.speckle_mm(
        settings.speckle_contrast,
        settings.wavelength_nm,
        settings.f_number,
        cam.magnification,
        cam.pixel_pitch_um,
        sensitivity_px_per_mm,
    )
    noise = float(uncertainty.sigma_z_mm(peak, width, background, settings, sensitivity_px_per_mm))
    return {
        "sigma_z_mm": math.hypot(noise, speckle),
        "noise_mm": noise,
        "speckle_mm": speckle,
        "peak_counts": peak,
        "width_px": width,
        "background_counts": background,
    }


# ------------------------------------------------------------------------------ the engine cell


def _rendered(source, out_dir: Path, opts: Mapping[str, Any]) -> dict[str, float]:
    """A rendered scan of the designed scene; median |measured - truth| (mm) over pixels valid in
    both (step edges left out) and the scan's coverage of the truth-valid pixels."""
    from bench.pipeline.jobs.scan import run_scan, write_scan

    frames, span = int(opts["frames"]), float(opts["span_mm"])
    step = span / max(frames - 1, 1)
    result = run_scan(source, frames=frames, step_mm=step, extractor=opts["extractor"], spp=opts["spp"])
    write_scan(result, out_dir, source=source, extractor=opts["extractor"], step_mm=step)
    edge = result.states == 0 if result.states is not None else np.zeros(result.truth.shape, bool)
    measured = result.heights  # (F, W) on the truth's grid (the range image is resampled in x)
    both = np.isfinite(measured) & np.isfinite(result.truth) & ~edge
    err = np.abs(measured - result.truth)[both]
    return {
        "measured_median_abs_error_mm": float(np.median(err)) if err.size else math.nan,
        "measured_coverage": float(result.scores.get("coverage", math.nan)),
    }


def tradeoff_cell(task: Mapping[str, Any], shared: Mapping[str, Any]) -> dict[str, Any]:
    """One angle: design, truth-only coverage scan, predicted sigma_z, optionally a rendered scan.

    ``task``: ``key``, ``angle``, ``render`` (bool). ``shared``: ``sheet`` (Datasheet figures),
    ``out`` (folder), ``step_mm``, ``render`` (scan options). Returns ``key``, ``status``
    (``ok`` or ``error`` with a one-line ``error``: an angle that admits no design), ``row``,
    ``warnings`` (the design's), ``timings_s``.
    """
    from bench.pipeline.jobs.design import design
    from bench.render import scene

    angle = float(task["angle"])
    t0 = time.perf_counter()
    folder = Path(shared["out"]) / "designs" / _folder(angle)
    try:
        sheet = _datasheet(shared["sheet"], angle)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            doc = design(sheet, folder)
    except UserInputError as exc:
        return {"key": task["key"], "status": "error", "error": one_line(str(exc)), "row": None}
    source = scene.resolve(str(folder / doc.get("files", {}).get("scene", "scene.xml")))
    loaded = scene.load(source)
    t1 = time.perf_counter()
    cover = coverage_scan(loaded, step_mm=shared.get("step_mm"))
    sens = float(doc["sensitivity_px_per_mm"])
    albedo, ambient = _matte_part(loaded, sheet)
    # The design's closed-form exposure puts the mid-range line at the auto target; a fixed
    # exposure scales that line by its ratio to the estimate.
    estimate = float(doc.get("exposure_time_us") or 0.0)
    fixed = float(loaded.electronics["exposure_time_us"])
    auto = bool(loaded.electronics.get("auto_exposure", True)) or estimate <= 0
    sigma = midrange_sigma(
        loaded,
        angle,
        sens,
        part_albedo=albedo,
        ambient_radiance=ambient,
        exposure_time_us=estimate if auto and estimate > 0 else fixed,
        peak_scale=1.0 if auto else fixed / estimate,
    )
    row = {
        "angle_deg": angle,
        "coverage": cover["coverage"],
        "sensitivity_px_per_mm": sens,
        "range_mm": float(doc["range_mm"][-1]),
        "mm_per_px_x": float(doc["mm_per_px_x"]),
        "sigma_z_mm": sigma["sigma_z_mm"],
        "sigma_z_noise_mm": sigma["noise_mm"],
        "sigma_z_speckle_mm": sigma["speckle_mm"],
        "dof_mm": float(doc["depth_of_field"]["dof_mm"]),
        "top_cells": cover["top_cells"],
        "measured_median_abs_error_mm": None,
        "measured_coverage": None,
    }
    t2 = time.perf_counter()
    if task.get("render"):
        row.update(_rendered(source, Path(shared["out"]) / "scans" / _folder(angle), shared["render"]))
    return {
        "key": task["key"],
        "status": "ok",
        "row": row,
        "line": {k: sigma[k] for k in ("peak_counts", "width_px", "background_counts")},
        "coverage_scan": cover,
        "warnings": [one_line(str(w.message)) for w in caught],
        "timings_s": {"design_load": t1 - t0, "truth": t2 - t1, "render": time.perf_counter() - t2},
    }


# ---------------------------------------------------------------------------------- the driver


def run_tradeoff(
    sheet: Mapping[str, Any],
    angles: Sequence[float],
    out_dir: str | Path,
    *,
    step_mm: float | None = None,
    render_angles: Sequence[float] = (),
    render_frames: int = 40,
    extractor: str = "cog",
    spp: int = 4,
    client=None,
) -> dict[str, Any]:
    """Run the trade-off and write ``tradeoff.csv``, ``tradeoff.md``, ``tradeoff.png``.

    Parameters
    ----------
    sheet : mapping
        ``Datasheet`` figures but the angle (``part`` and ``units`` required; None: the default).
    angles : sequence of float
        Triangulation angles, deg.
    out_dir : path
        Output folder; the designs go to ``designs/angle_<A>/``, rendered scans to ``scans/``.
    step_mm : float or None
        Truth scan step (mm); None: :data:`DEFAULT_POSITIONS` positions across the part.
    render_angles : sequence of float
        Angles (each one of ``angles``) that also get a rendered scan of ``render_frames`` frames
        across the part with ``extractor`` at ``spp``.
    client : distributed.Client or None
        Run the angles' cells on this Dask cluster; None: in this process.

    Returns
    -------
    dict: ``rows`` (by angle), ``failed`` ({angle: reason}), ``warnings`` (unique design warnings),
    ``seconds``.
    """
    from bench.pipeline.sweep.engine import run_cells
    from bench.render import user_mesh

    t0 = time.perf_counter()
    angles = parse_angles(angles)
    render = parse_angles(render_angles) if len(render_angles) else []
    missing = [a for a in render if a not in angles]
    if missing:
        raise TradeoffError(f"--render: {', '.join(f'{a:g}' for a in missing)} not among --angles")
    if step_mm is not None and not (math.isfinite(step_mm) and step_mm > 0):
        raise TradeoffError(f"--step must be a positive number of mm, got {step_mm}")
    if render and render_frames < 2:
        raise TradeoffError(f"--render-frames must be >= 2, got {render_frames}")
    part = user_mesh.load_part(sheet["part"], units=sheet["units"])  # a bad mesh fails here, once
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shared = {
        "sheet": dict(sheet),
        "out": str(out.resolve()),
        "step_mm": step_mm,
        "render": {
            "frames": render_frames,
            "span_mm": float(part.extents[1]),
            "extractor": extractor,
            "spp": spp,
        },
    }
    tasks = [{"key": _folder(a), "angle": a, "render": a in render} for a in angles]
    results = {r["key"]: r for r in run_cells(tasks, tradeoff_cell, client=client, shared=shared)}
    rows, failed, notes = [], {}, []
    for task in tasks:
        r = results[task["key"]]
        if r.get("status") == "ok":
            rows.append(r["row"])
            notes += [w for w in r.get("warnings", []) if w not in notes]
        elif r.get("status") == "error":  # the angle admits no design: the user's figures
            failed[task["angle"]] = r["error"]
        else:  # a cell that raised on a Dask worker: a bench bug, as it would be in-process
            raise RuntimeError(f"tradeoff at {task['angle']:g} deg failed: {r.get('error')}")
    if not rows:
        raise TradeoffError(
            f"tradeoff: no angle admits a design ({'; '.join(f'{a:g} deg: {e}' for a, e in failed.items())})"
        )
    fileio.write_csv_rows(out / "tradeoff.csv", TRADEOFF_COLUMNS, rows)
    fileio._write_bytes_atomic(out / "tradeoff.png", tradeoff_png(rows))  # as the report's figures
    lines = {task["angle"]: results[task["key"]].get("line") for task in tasks}
    fileio.write_text(out / "tradeoff.md", tradeoff_markdown(rows, failed, lines, Path(sheet["part"]).name))
    return {"rows": rows, "failed": failed, "warnings": notes, "seconds": time.perf_counter() - t0}


# ------------------------------------------------------------------------------ figure, Markdown


def tradeoff_png(rows: Sequence[Mapping[str, Any]]) -> bytes:
    """PNG bytes: coverage (left axis) and predicted sigma_z in µm (right axis, log) against the
    angle, the measured median |error| of rendered angles as points (matplotlib Agg, no pyplot)."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = sorted(rows, key=lambda r: r["angle_deg"])
    angle = [r["angle_deg"] for r in rows]

    def series(key):
        return [math.nan if r.get(key) is None else 1e3 * float(r[key]) for r in rows]

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot(angle, [100 * r["coverage"] for r in rows], "o-", color="#1f77b4", label="coverage of the top")
    ax.set_xlabel("triangulation angle (deg)")
    ax.set_ylabel("top surface measured (%)", color="#1f77b4")
    right = ax.twinx()
    right.plot(angle, series("sigma_z_mm"), "s-", color="#d62728", label="predicted σz at mid-range")
    right.plot(angle, series("sigma_z_speckle_mm"), ":", color="#d62728", label="speckle limit")
    measured = series("measured_median_abs_error_mm")
    if any(math.isfinite(v) for v in measured):
        right.plot(angle, measured, "D", color="#2ca02c", label="measured median |error|")
    right.set_yscale("log")
    right.set_ylabel("height uncertainty (µm)", color="#d62728")
    handles = ax.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="best", fontsize="small")
    ax.set_title("Triangulation angle: coverage against height resolution")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def tradeoff_markdown(
    rows: Sequence[Mapping[str, Any]],
    failed: Mapping[float, str],
    lines: Mapping[float, Mapping[str, float] | None],
    part_name: str,
) -> str:
    """``tradeoff.md``: the table, what each column means, the angles that admit no design."""
    table = [{k: math.nan if r[k] is None else r[k] for k in TRADEOFF_COLUMNS} for r in rows]
    digits = {"angle_deg": 1, "coverage": 4, "sigma_z_mm": 5, "sigma_z_noise_mm": 5, "sigma_z_speckle_mm": 5}
    first = next((lines[a] for a in lines if lines[a]), None)
    line_text = (
        f" (here a peak of {first['peak_counts']:.0f} counts over {first['background_counts']:.1f}, "
        f"sigma {first['width_px']:.2f} px at the first angle)"
        if first
        else ""
    )
    text = (
        f"# Triangulation angle trade-off: {part_name}\n\n"
        "Each angle is a sensor designed from the same figures (`designs/angle_<A>/`) and a scan "
        "of the part with the ray-cast truth only. `coverage` is the share of the part's top surface "
        "(an (x, y) grid over its footprint where a vertical ray first hits the part) that a valid "
        "truth crossing reaches: neither laser-shadowed nor camera-occluded. `sigma_z_mm` is the "
        "predicted 1-sigma height uncertainty at mid-range: the Cramér–Rao bound for the line the "
        f"auto exposure aims for{line_text} under shot, read and quantisation noise over the "
        "sensitivity (`sigma_z_noise_mm`), in quadrature with the speckle limit at the scene's "
        "contrast (`sigma_z_speckle_mm`). `measured_*` columns come from rendered scans "
        "(`scans/angle_<A>/`), empty where none was rendered.\n\n"
        + markdown_table(table, TRADEOFF_COLUMNS, digits)
    )
    if failed:
        text += "\nNo design at: " + "; ".join(f"{a:g} deg ({why})" for a, why in failed.items()) + ".\n"
    return text
