"""Sheet-of-light calibration from one frame of a step target of known heights.

Like HALCON's ``calibrate_sheet_of_light`` fed one disparity image of a calibration object, the
image <-> laser-plane homography is fitted to the extracted laser line on a target of known
geometry. The target (e.g. ``scenes/calibration_steps.py``) declares its treads as
``CALIBRATION_TARGET = ((x_left_mm, x_right_mm, height_mm), ...)``; an XML target
(``calibration_steps.xml``) takes them from the Python scene of the same name beside it.

Pairing (the choice made here): every image column whose extracted row (gaussian extractor) lies
on a tread gets that tread's *known height*. Which tread a column sees, and the point's x along
the line, come from the camera model: the chief ray of (col, row) is intersected with the
tread's plane z = height, and the column is kept when that x lies inside the tread with
``EDGE_MARGIN_MM`` (or the target's ``CALIBRATION_MARGIN_MM``) to spare on both sides (columns
near step edges excluded: risers, occlusion and the line's blur mix two heights there). The
heights, which are what a sheet-of-light calibration must get right, are therefore pure
measurement + known geometry; x takes the lateral scale of the
camera's own calibration (insensitive to the row: 0.3 mm per px of x, but only ~0.01 mm of x per
px of row). The pairs are fitted with :meth:`bench.model.calibration.Calibration.fit`, outliers beyond
``OUTLIER_MM`` of a first fit are dropped and the fit repeated once.

Reported: back-projection error (rms and max of the fitted heights minus the known heights over
the pairs, mm) and agreement with the camera model's homography
(``bench.render.radiance.laser_plane_calibration``): the largest height difference over the calibrated
image area (the rows between the lowest and highest tread, all columns) and over the whole image.

Any designed sensor calibrates the same way: ``laserbench design DIR`` writes ``DIR/target.xml``
(the design's camera, laser and electronics over a staircase spanning the measuring range,
``bench.pipeline.jobs.design.target_treads``). The model is a plain homography, no per-column
residual polynomial: for chief rays through a thin lens the image <-> sheet map *is* a homography,
and on the designed thin-lens Scheimpflug camera (30 deg, 200 mm standoff, 120 mm field of view,
40 mm range, 16 spp, gaussian) the fit's per-tread mean residuals are within ±0.005 mm against an
rms of 0.023 mm (the extractor's per-column noise) and the fitted map agrees with the camera
model's to 0.0015 mm over the calibrated rows: there is no optical residual for a polynomial to
take up. ``calibration.json`` holds ``H`` and ``rms_mm``; read it back with
``bench.model.user_calibration.load_calibration``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bench import fileio
from bench.errors import UserInputError
from bench.model.calibration import Calibration

#: Columns whose tread x lies closer than this to a tread end are not used (mm).
EDGE_MARGIN_MM = 3.0
#: A pair whose height residual after the first fit exceeds this is an outlier (mm).
OUTLIER_MM = 1.0
#: Extractor used to find the line (clip-aware Gaussian fit).
EXTRACTOR = "gaussian"


class CalibrationError(UserInputError):
    """The scene or its line cannot calibrate (one line)."""


def _target_module(source):
    """The Python module that declares a target's ``CALIBRATION_TARGET`` (an XML scene's twin)."""
    from bench.render.scene import load_module

    path = Path(source.path)
    if source.kind == "xml":
        path = path.with_suffix(".py")
        if not path.is_file():
            raise CalibrationError(
                f"{source.path}: a calibration target needs CALIBRATION_TARGET in {path.name} beside it"
            )
    elif source.kind != "python":
        raise CalibrationError(
            f"{source.path}: a calibration target must be a Python scene with CALIBRATION_TARGET"
        )
    return path, load_module(path)


def target_treads(source) -> np.ndarray:
    """(K, 3) float64 treads (x_left, x_right, height) in mm declared by a scene's Python module.

    An XML scene cannot carry Python constants: its ``CALIBRATION_TARGET`` is read from the
    Python scene of the same name beside it (``calibration_steps.xml`` -> ``calibration_steps.py``).
    """
    path, module = _target_module(source)
    treads = getattr(module, "CALIBRATION_TARGET", None)
    if treads is None:
        raise CalibrationError(f"{path}: the scene declares no CALIBRATION_TARGET")
    treads = np.asarray(treads, dtype=np.float64)
    if treads.ndim != 2 or treads.shape[1] != 3 or not np.isfinite(treads).all():
        raise CalibrationError(f"{source.path}: CALIBRATION_TARGET must be rows of (x_left, x_right, height)")
    if len(np.unique(treads[:, 2])) < 3:
        raise CalibrationError(f"{source.path}: CALIBRATION_TARGET needs at least 3 distinct heights")
    return treads


def target_margin_mm(source) -> float:
    """The target's ``CALIBRATION_MARGIN_MM`` (columns this close to a tread's end are not used;
    a designed target scales it to its x resolution), else :data:`EDGE_MARGIN_MM`."""
    path, module = _target_module(source)
    margin = getattr(module, "CALIBRATION_MARGIN_MM", EDGE_MARGIN_MM)
    try:
        margin = float(margin)
    except (TypeError, ValueError):
        margin = float("nan")
    if not (np.isfinite(margin) and margin >= 0):
        raise CalibrationError(f"{path}: CALIBRATION_MARGIN_MM must be a number of mm >= 0, got {margin!r}")
    return margin


def pair_columns(camera, rows: np.ndarray, treads: np.ndarray, margin_mm: float = EDGE_MARGIN_MM):
    """Pair extracted rows with the known tread heights.

    Parameters
    ----------
    camera : bench.model.camera_model.CameraModel
    rows : (W,) float64 extracted row per column, NaN where no line.
    treads : (K, 3) float64 (x_left, x_right, height) mm.

    Returns
    -------
    cols, rows, x_mm, height_mm : (N,) float64 pairs; tread : (N,) int64 index into ``treads``.
    """
    cols = np.arange(len(rows), dtype=np.float64)
    found = np.isfinite(rows)
    origin, d = camera.chief_rays(cols[found], rows[found])
    # Chief ray ∩ plane z = h for every tread: (N, K) x positions.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (treads[None, :, 2] - origin[2]) / d[:, None, 2]
    x = origin[0] + t * d[:, None, 0]
    inside = (x >= treads[None, :, 0] + margin_mm) & (x <= treads[None, :, 1] - margin_mm) & (t > 0)
    # A column whose ray passes inside two treads (at different heights) is ambiguous: drop it.
    single = inside.sum(axis=1) == 1
    k = np.argmax(inside, axis=1)
    sel = np.flatnonzero(single)
    return (
        cols[found][sel],
        rows[found][sel],
        x[sel, k[sel]],
        treads[k[sel], 2],
        k[sel].astype(np.int64),
    )


def fit_pairs(cols, rows, x_mm, height_mm, outlier_mm: float = OUTLIER_MM):
    """Homography from pairs, refitted once without the pairs off by > ``outlier_mm`` (height).

    Returns (Calibration, keep (N,) bool).
    """
    if len(cols) < 8:
        raise CalibrationError(f"only {len(cols)} columns pair with a tread: the line was not found")
    cal = Calibration.fit(cols, rows, x_mm, height_mm)
    keep = np.abs(cal.height_mm(cols, rows) - height_mm) <= outlier_mm
    if keep.sum() < 8:
        raise CalibrationError(f"only {int(keep.sum())} columns agree with a homography to {outlier_mm} mm")
    return Calibration.fit(cols[keep], rows[keep], x_mm[keep], height_mm[keep]), keep


def height_difference(a: Calibration, b: Calibration, width: int, row_range, step_px: float = 4.0) -> float:
    """Largest |height_a - height_b| (mm) on a grid over all columns and ``row_range`` rows."""
    r0, r1 = row_range
    cc, rr = np.meshgrid(np.arange(0, width, step_px), np.arange(r0, r1 + 1e-9, step_px))
    cc = np.append(cc.ravel(), [width - 1, width - 1, 0, 0])
    rr = np.append(rr.ravel(), [r0, r1, r0, r1])
    return float(np.max(np.abs(a.height_mm(cc, rr) - b.height_mm(cc, rr))))


def calibrate_scene(
    source, out_dir, *, spp: int | None = None, seed: int | None = None, variant=None
) -> dict:
    """Render a step target, extract its line, fit the image <-> laser-plane homography.

    Parameters
    ----------
    source : str, Path or bench.render.scene.SceneSource
        The target scene (name under ``scenes/`` or path); it must declare ``CALIBRATION_TARGET``.
    out_dir : str or Path
        Folder (created) that receives ``calibration_fit.json`` (the result below) and the fitted
        homography as ``calibration.json`` (:func:`calibration_document`: the format
        ``Calibration.load`` and ``user_calibration.load_calibration`` read, with ``rms_mm``).
    spp, seed, variant : rendering overrides (default: the scene's).

    Returns
    -------
    dict
        ``H`` (3x3, image (col,row) -> (x_mm, height_mm)), ``model_H`` (the camera model's),
        ``n_pairs``, ``n_outliers``, ``rms_height_mm`` and ``max_height_mm`` (back-projection
        residuals at the pairs), ``per_tread`` (height, n, mean and rms residual),
        ``model_diff_calibrated_mm`` (max height difference fitted vs model over the rows spanned
        by the treads, all columns), ``model_diff_image_mm`` (same over the whole image),
        ``calibrated_rows``, and provenance (scene, extractor, spp, seed, variant).
    """
    from bench.pipeline.frames.frame import render_frame
    from bench.render import radiance as render
    from bench.render import scene
    from extractors import registry

    src = source if isinstance(source, scene.SceneSource) else scene.resolve(source)
    treads = target_treads(src)
    margin = target_margin_mm(src)
    frame = render_frame(src, spp=spp, seed=seed, variant=variant)
    loaded = scene.load(src, variant=variant)
    camera = loaded.camera
    line = registry.load(EXTRACTOR).extract(frame.frame, saturation_level=frame.meta["full_scale"])
    rows = np.asarray(line.rows, dtype=np.float64)
    cols, prow, px, ph, k = pair_columns(camera, rows, treads, margin)
    fitted, keep = fit_pairs(cols, prow, px, ph)
    residual = fitted.height_mm(cols[keep], prow[keep]) - ph[keep]
    model = render.laser_plane_calibration(camera, loaded.lasers[0])
    # Rows spanned by the treads: the image rows of the lowest and highest tread at the centre column.
    _, rows_lo = model.to_image(0.0, treads[:, 2].min())
    _, rows_hi = model.to_image(0.0, treads[:, 2].max())
    used = prow[keep]
    row_range = (float(min(used.min(), rows_lo, rows_hi)), float(max(used.max(), rows_lo, rows_hi)))
    per_tread = []
    for i, (_, _, h) in enumerate(treads):
        sel = k[keep] == i
        per_tread.append(
            {
                "height_mm": float(h),
                "n": int(sel.sum()),
                "mean_residual_mm": float(residual[sel].mean()) if sel.any() else None,
                "rms_residual_mm": float(np.sqrt(np.mean(residual[sel] ** 2))) if sel.any() else None,
            }
        )
    result = {
        "scene": src.name,
        "extractor": EXTRACTOR,
        "spp": frame.meta["spp"],
        "seed": frame.meta["seed"],
        "variant": frame.meta["variant"],
        "pairing": "known tread heights; x from the camera model's chief ray ∩ tread plane",
        "edge_margin_mm": margin,
        "H": fitted.H.tolist(),
        "model_H": model.H.tolist(),
        "n_pairs": int(keep.sum()),
        "n_outliers": int((~keep).sum()),
        "rms_height_mm": float(np.sqrt(np.mean(residual**2))),
        "max_height_mm": float(np.max(np.abs(residual))),
        "per_tread": per_tread,
        "calibrated_rows": list(row_range),
        "model_diff_calibrated_mm": height_difference(fitted, model, camera.width, row_range),
        "model_diff_image_mm": height_difference(fitted, model, camera.width, (0.0, camera.height - 1.0)),
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fileio.write_json(out / "calibration_fit.json", result)
    fileio.write_json(out / "calibration.json", calibration_document(fitted, result))
    return result


def calibration_document(fitted: Calibration, result: dict) -> dict:
    """``calibration.json``: the fitted homography (what ``Calibration.load`` and
    ``bench.model.user_calibration.load_calibration`` read) with its back-projection error."""
    return {
        **fitted.to_json(),
        "rms_mm": result["rms_height_mm"],
        "max_mm": result["max_height_mm"],
        "n_pairs": result["n_pairs"],
        "calibrated_rows": result["calibrated_rows"],
        "scene": result["scene"],
        "fit": "calibration_fit.json",
    }
