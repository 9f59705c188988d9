"""Physical-limit measurements of the performance harness: the Cramér–Rao bound of the row on flat
belt columns, each extractor's efficiency against it, and the speckle-limited depth uncertainty."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from bench.harness.perf_common import (
    FIRST_SEED,
    FIT_HALF_WINDOW,
    PerfParams,
    _num,
)
from bench.model import crlb, sensor

# ----------------------------------------------------------------------------------------- crlb


def column_bounds(frame, cols: np.ndarray, settings: sensor.SensorSettings) -> dict[str, np.ndarray]:
    """Fit the line model to the noise-free flat columns and compute their bounds.

    Parameters
    ----------
    frame : bench.pipeline.frames.frame.Frame
    cols : (N,) int
        Columns with exactly one valid crossing.
    settings : SensorSettings
        Sensor whose noise model applies (speckle ignored).

    Returns
    -------
    dict
        ``params`` (N, 4) fitted ``(a, r0, c, b)`` in counts/px; ``estimated`` / ``known`` (N,)
        bound variances, px²; ``residual`` (N,) rms fit residual over the amplitude;
        ``true_rows`` (N,) px.
    """
    laser_e, ambient_e = sensor.mean_electrons(frame.laser, frame.ambient, frame.settings)
    expected = sensor.expected_counts_from_electrons(laser_e[:, cols], ambient_e[:, cols], settings)
    true_rows, _ = frame.truth.valid_crossings()
    truth = np.nanmin(true_rows[cols], axis=1)
    H = expected.shape[0]
    start = np.clip(np.rint(truth).astype(np.int64) - FIT_HALF_WINDOW, 0, H - 2 * FIT_HALF_WINDOW - 1)
    local = np.arange(2 * FIT_HALF_WINDOW + 1)
    profiles = expected[start[:, None] + local[None, :], np.arange(cols.size)[:, None]]
    fit = crlb.fit_line(local.astype(np.float64), profiles)
    model = crlb.line_mean(local.astype(np.float64), np.nan_to_num(fit))
    residual = np.sqrt(np.mean((model - profiles) ** 2, axis=1)) / np.abs(fit[:, 0])
    glob = fit.copy()
    glob[:, 1] += start
    noise = crlb.NoiseModel.from_settings(settings)
    bounds = crlb.row_crlb(np.nan_to_num(glob, nan=1.0), noise, rows=start[:, None] + local[None, :])
    bad = ~np.all(np.isfinite(fit), axis=1)
    for key in bounds:
        bounds[key] = np.where(bad, np.nan, bounds[key])
    return {**bounds, "params": glob, "residual": residual, "true_rows": truth}


def _speckle_limits(frame, cols: np.ndarray, loaded=None) -> dict[str, Any]:
    """Speckle-limited row (px) and depth (mm) uncertainty of a frame's sensor and geometry.

    The image-side bound needs only N, M, pitch and lambda; the depth bound divides it by the
    height sensitivity at the flat columns. With a loaded Mitsuba scene the object-side
    ``C lambda / (2 pi sin u sin theta)`` is also evaluated from the geometry (u: lens aperture
    radius over the distance to the laser-plane point; theta: angle between the chief ray and
    the laser sheet).
    """
    from bench.render.radiance import height_sensitivity

    s = frame.settings
    c = float(s.speckle_contrast)
    if loaded is not None:
        cam = loaded.camera
        f_number, magnification, pitch = cam.f_number, cam.magnification, cam.pixel_pitch_um
    else:
        f_number, magnification, pitch = s.f_number, s.magnification, s.pixel_pitch_um
    out: dict[str, Any] = {
        "speckle_contrast": c,
        "wavelength_nm": float(s.wavelength_nm),
        "f_number": float(f_number),
        "magnification": float(magnification),
    }
    true_rows, _ = frame.truth.valid_crossings()
    col = float(np.median(cols))
    row = float(np.nanmedian(np.nanmin(true_rows[cols], axis=1)))
    sens = abs(height_sensitivity(frame.calibration, col, row))
    out["height_sensitivity_px_per_mm"] = sens
    row_px = crlb.speckle_row_limit_px(c, s.wavelength_nm, f_number, magnification, pitch)
    out["speckle_row_px"] = row_px
    out["speckle_depth_mm"] = row_px / sens if sens > 0 else None
    if loaded is not None:
        origin, direction = cam.chief_rays(col, row)
        m = np.asarray(loaded.lasers[0]["to_world"], dtype=np.float64)
        normal = m[:3, 1] / np.linalg.norm(m[:3, 1])
        t = float(normal @ (m[:3, 3] - origin)) / float(normal @ direction)
        sin_theta = abs(float(normal @ direction))
        sin_u = cam.aperture_radius / t
        out.update(
            {
                "sin_u": sin_u,
                "sin_theta": sin_theta,
                "theta_deg": math.degrees(math.asin(sin_theta)),
                "speckle_depth_geometric_mm": crlb.speckle_depth_limit_mm(
                    c, s.wavelength_nm, sin_u, sin_theta
                )
                if c > 0
                else 0.0,
            }
        )
    return out


def measure_crlb(
    frames: Mapping[str, Any], names: Sequence[str], runner, params: PerfParams, loaded: Mapping[str, Any]
) -> dict[str, Any]:
    """Efficiency of every extractor against the Cramér–Rao bound, per scene.

    On up to ``crlb_columns`` flat belt columns
    (:func:`bench.pipeline.experiments.repeatability.flat_columns`) the frame's radiance is
    re-exposed ``crlb_seeds`` times with speckle off (shot and read noise only, geometry frozen).
    ``ratio`` = sqrt(mean over columns of the row's variance over seeds) / sqrt(mean bound);
    ``ratio_rms_truth`` uses the rms error against the true row instead (bias included). With
    speckle on (a fresh pattern per seed) the same std is reported beside the
    speckle-limited uncertainty.
    """
    from bench.pipeline.experiments.repeatability import flat_columns

    out = {}
    for scene_name, frame in frames.items():
        cols = flat_columns(frame, params.crlb_columns)
        if cols.size == 0:
            out[scene_name] = {"skipped": "no flat unsaturated belt columns"}
            continue
        quiet = dataclasses.replace(frame.settings, speckle_contrast=0.0)
        bounds = column_bounds(frame, cols, quiet)
        laser_e, ambient_e = sensor.mean_electrons(frame.laser, frame.ambient, frame.settings)
        level = sensor.full_scale(quiet)
        speckled = frame.settings.speckle_contrast > 0
        modes = (("quiet", quiet), ("speckle", frame.settings)) if speckled else (("quiet", quiet),)
        rows = {(m, n): np.full((params.crlb_seeds, cols.size), np.nan) for m, _ in modes for n in names}
        for mode, settings in modes:
            for i in range(params.crlb_seeds):
                image = sensor.apply_electrons(laser_e, ambient_e, settings, seed=FIRST_SEED + i)
                for name in names:
                    outcome = runner.run(name, image, saturation_level=level)
                    if outcome.status == "ok":
                        rows[(mode, name)][i] = outcome.result.rows[cols]
        est = bounds["estimated"]
        ok_cols = np.isfinite(est)
        bound_std = math.sqrt(float(np.mean(est[ok_cols])))
        limits = _speckle_limits(frame, cols, loaded.get(scene_name))
        per = []
        for name in names:
            q = rows[("quiet", name)][:, ok_cols]
            enough = np.isfinite(q).sum(axis=0) >= 2
            std = (
                math.sqrt(float(np.mean(np.nanvar(q[:, enough], axis=0, ddof=1))))
                if enough.any()
                else math.nan
            )
            err = q - bounds["true_rows"][ok_cols][None, :]
            rms = math.sqrt(float(np.nanmean(err * err))) if np.isfinite(err).any() else math.nan
            finite = q[np.isfinite(q)]
            # An estimator that locks to pixel centres has no variance but up to 0.5 px of bias the
            # bound (for unbiased estimators) says nothing about: not rated.
            locked = bool(finite.size and np.mean(np.abs(finite - np.rint(finite)) < 1e-9) > 0.9)
            entry = {
                "extractor": name,
                "std_px": std,
                "rms_truth_px": rms,
                "ratio": None if locked else std / bound_std,
                "ratio_rms_truth": None if locked else rms / bound_std,
                "pixel_locked": locked,
                "detect_rate": float(np.isfinite(q).mean()),
            }
            if speckled:
                s = rows[("speckle", name)][:, ok_cols]
                enough = np.isfinite(s).sum(axis=0) >= 2
                entry["speckle_std_px"] = (
                    math.sqrt(float(np.mean(np.nanvar(s[:, enough], axis=0, ddof=1))))
                    if enough.any()
                    else math.nan
                )
            per.append({k: (_num(v) if isinstance(v, float) else v) for k, v in entry.items()})
        p = bounds["params"][ok_cols]
        out[scene_name] = {
            "columns": int(ok_cols.sum()),
            "seeds": params.crlb_seeds,
            "crlb_std_px": bound_std,
            "crlb_known_std_px": math.sqrt(float(np.mean(bounds["known"][ok_cols]))),
            "line_amplitude_counts": float(np.median(p[:, 0])),
            "line_sigma_px": float(np.median(p[:, 2])),
            "background_counts": float(np.median(p[:, 3])),
            "fit_residual": float(np.median(bounds["residual"][ok_cols])),
            "noise": dataclasses.asdict(crlb.NoiseModel.from_settings(quiet)),
            **limits,
            "extractors": per,
        }
    return out
