"""Rendered-image regression: low-spp renders compared statistically with stored goldens.

A render is Monte Carlo, so it is never compared pixel for pixel. A golden stores, for a small
window around the laser band of a scene (film crop window, so the geometry of the image is the
full frame's):

* the reference mean per pixel and channel (``laser``, ``ambient`` AOVs, W/(mm² sr)) from
  ``reference_passes`` independent passes at a high spp, with the variance of that mean (the
  reference is itself Monte Carlo);
* the variance of one pass at the *test* spp per pixel, from ``variance_passes`` independent
  passes (stratified samplers do not scale as 1/spp, so it is measured at the spp the test uses);
* the rows that ``cog`` and ``gaussian`` extract from the noise-free expected frame of the
  reference mean, and the per-column Monte Carlo std of those rows at the test spp;
* provenance: Mitsuba/Dr.Jit versions, variant, spp, seeds, window, scene hash.

A check renders ``test_passes`` passes at the test spp with seeds the golden did not use and
applies Welch's t-test per pixel: the test mean's variance (the golden's per-pass variance pooled
with the test's own sample variance, divided by the pass count) and the reference mean's variance
both enter, with Welch-Satterthwaite degrees of freedom. A variance floor relative to the
channel's signal scale keeps pixels that are exactly zero in both (outside the laser) from
dividing by zero. A pixel fails when its two-sided p-value is below the Šidák-corrected level
``1 - (1 - alpha)^(1/N)`` (N pixels in the channel); a channel passes when at least
``pass_fraction`` of its pixels pass (Mitsuba's own render tests use the same scheme). The
cheaper second gate compares the extracted rows with the stored ones within ``rows_sigmas``
times their Monte Carlo std.

The analytic ``textbook_profile`` has no Monte Carlo render: its golden holds the noise-free
expected counts (deterministic, compared to float32 precision) and the sensor-noise ensemble's
mean and variance per pixel over many seeds, tested the same way over a few other seeds.

Regenerate (after an intended change of the scenes, plugins or sensor model)::

    laserbench regression regenerate [NAME ...]
    LASERBENCH_REGEN_GOLDENS=1 pytest -m regression

``laserbench regression check`` and ``sensitivity`` print the verdicts and the measured
sensitivity to a 0.1 px laser shift and a 2 % power change. Goldens live in
``$LASERBENCH_GOLDENS`` when set, else in the checkout's ``tests/data/goldens``.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
#: Where goldens are read and written: ``$LASERBENCH_GOLDENS``, else the checkout's test data.
GOLDENS_ENV = "LASERBENCH_GOLDENS"
GOLDEN_DIR = Path(os.environ.get(GOLDENS_ENV) or ROOT / "tests" / "data" / "goldens")
REGEN_ENV = "LASERBENCH_REGEN_GOLDENS"
CHANNELS = ("laser", "ambient")
GOLDEN_FORMAT = 1
#: Golden passes use seeds from here on; test seeds are small, so the two never overlap.
REFERENCE_SEED_BASE = 1_000_000
VARIANCE_SEED_BASE = 2_000_000


@dataclasses.dataclass(frozen=True)
class RenderCase:
    """A Mitsuba scene window under regression.

    Attributes
    ----------
    name : str
        Golden file stem.
    scene_file : str
        Python scene (``DEFAULTS`` + ``scene(**params)``), relative to the repository root.
    window : (row0, row1, col0, col1)
        Half-open pixel window of the full film rendered through the film's crop window.
    params : dict
        Scene parameter overrides.
    test_spp, test_passes : int
        Samples per pixel of one test pass and the number of independent passes a check renders.
    variance_passes : int
        Passes at ``test_spp`` that measure the per-pass variance at golden generation.
    reference_spp, reference_passes : int
        The reference mean's passes.
    extractors : tuple of str
        Extractors of the rows gate.
    """

    name: str
    scene_file: str
    window: tuple[int, int, int, int]
    params: dict = dataclasses.field(default_factory=dict)
    test_spp: int = 16
    test_passes: int = 8
    variance_passes: int = 64
    reference_spp: int = 256
    reference_passes: int = 16
    extractors: tuple[str, ...] = ("cog", "gaussian")


@dataclasses.dataclass(frozen=True)
class AnalyticCase:
    """The analytic textbook frame under regression (sensor-noise ensemble).

    Attributes
    ----------
    name : str
    window : (row0, row1, col0, col1)
    test_passes : int
        Noise seeds a check draws.
    variance_passes : int
        Noise seeds of the golden ensemble.
    extractors : tuple of str
    """

    name: str
    window: tuple[int, int, int, int]
    test_passes: int = 16
    variance_passes: int = 128
    extractors: tuple[str, ...] = ("cog", "gaussian")


CASES: dict[str, RenderCase | AnalyticCase] = {
    # Belt, bump, prism and its clipped glint: rows 312..367 hold the whole line.
    "profile_target": RenderCase("profile_target", "scenes/profile_target.py", (312, 368, 0, 640)),
    # The glossy flank's glint and the matte flank, 400 columns around the wedge.
    "glossy_wedge": RenderCase("glossy_wedge", "tests/data/scenes/glossy_wedge.py", (336, 368, 120, 520)),
    # Apex plateau (row ~320) down to the belt (row 360) with the line's tails.
    "textbook_profile": AnalyticCase("textbook_profile", (306, 372, 0, 640)),
}


# ----------------------------------------------------------------------------------- statistics


def sidak_alpha(alpha: float, n: int) -> float:
    """Per-test level ``1 - (1 - alpha)^(1/n)`` so that n independent tests keep family level alpha."""
    if not 0 < alpha < 1:
        raise ValueError(f"sidak_alpha: alpha must be in (0, 1), got {alpha!r}")
    if n < 1:
        raise ValueError(f"sidak_alpha: n must be >= 1, got {n!r}")
    return float(-np.expm1(np.log1p(-alpha) / n))


def welch_t(
    mean_a: np.ndarray,
    var_mean_a: np.ndarray,
    dof_a: float | np.ndarray,
    mean_b: np.ndarray,
    var_mean_b: np.ndarray,
    dof_b: float | np.ndarray,
    var_floor: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Welch's t-test of two Monte Carlo means per pixel.

    Parameters
    ----------
    mean_a, mean_b : (...) float
        The two means.
    var_mean_a, var_mean_b : (...) float
        Estimated variances *of the means* (sample variance / count).
    dof_a, dof_b : float
        Degrees of freedom of those variance estimates (count - 1).
    var_floor : float
        Added to the denominator (known, infinite dof): keeps exactly deterministic pixels finite.

    Returns
    -------
    t : (...) float64
        ``(mean_a - mean_b) / sqrt(var_mean_a + var_mean_b + var_floor)``; 0 where both are 0.
    dof : (...) float64
        Welch-Satterthwaite degrees of freedom.
    p : (...) float64
        Two-sided p-value.
    """
    from scipy import stats

    a = np.asarray(var_mean_a, dtype=np.float64)
    b = np.asarray(var_mean_b, dtype=np.float64)
    total = a + b + float(var_floor)
    diff = np.asarray(mean_a, dtype=np.float64) - np.asarray(mean_b, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(total > 0, diff / np.sqrt(total), np.where(diff == 0, 0.0, np.inf))
        denom = a * a / np.asarray(dof_a, dtype=np.float64) + b * b / np.asarray(dof_b, dtype=np.float64)
        dof = np.where(denom > 0, total * total / denom, np.inf)
    dof = np.maximum(dof, 1.0)
    p = 2.0 * stats.t.sf(np.abs(t), dof)
    return t, dof, p


@dataclasses.dataclass
class ChannelVerdict:
    """Outcome of the per-pixel test on one channel.

    Attributes
    ----------
    channel : str
    n_pixels, n_failed : int
    alpha_pixel : float
        Šidák-corrected per-pixel level.
    pass_fraction, required_fraction : float
    t_map, p_map : (h, w) float64
    passed : bool
    """

    channel: str
    n_pixels: int
    n_failed: int
    alpha_pixel: float
    pass_fraction: float
    required_fraction: float
    t_map: np.ndarray
    p_map: np.ndarray
    passed: bool

    def summary(self) -> str:
        return (
            f"{self.channel}: {self.n_failed}/{self.n_pixels} pixels below p={self.alpha_pixel:.2e} "
            f"(pass fraction {self.pass_fraction:.4f}, need {self.required_fraction}), "
            f"max |t| {np.max(np.abs(self.t_map)):.1f}"
        )


def compare_means(
    test_mean: np.ndarray,
    test_var_mean: np.ndarray,
    test_dof: float | np.ndarray,
    ref_mean: np.ndarray,
    ref_var_mean: np.ndarray,
    ref_dof: float | np.ndarray,
    *,
    channels: tuple[str, ...] = CHANNELS,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    floor_fraction: float = 1e-3,
) -> list[ChannelVerdict]:
    """Per-pixel Welch test with a Šidák-corrected level and a pass fraction, per channel.

    Parameters
    ----------
    test_mean, test_var_mean, ref_mean, ref_var_mean : (C, h, w) float
        Means and variances of the means (radiance², counts², ...).
    test_dof, ref_dof : float or (C, h, w)
        Degrees of freedom of the variance estimates.
    channels : names of the C channels.
    alpha : family-wise level per channel.
    pass_fraction : share of pixels that must pass.
    floor_fraction : the variance floor is ``(floor_fraction * scale)²`` with ``scale`` the mean of
        ``|ref_mean|`` over the channel's window (its signal scale).

    Returns
    -------
    list of ChannelVerdict, one per channel.
    """
    out = []
    for c, name in enumerate(channels):
        scale = float(np.mean(np.abs(ref_mean[c]), dtype=np.float64))
        floor = (floor_fraction * scale) ** 2 if scale > 0 else np.finfo(np.float64).tiny
        dof_t = test_dof if np.ndim(test_dof) == 0 else test_dof[c]
        dof_r = ref_dof if np.ndim(ref_dof) == 0 else ref_dof[c]
        t, _, p = welch_t(test_mean[c], test_var_mean[c], dof_t, ref_mean[c], ref_var_mean[c], dof_r, floor)
        n = int(t.size)
        level = sidak_alpha(alpha, n)
        failed = int(np.count_nonzero(p < level))
        frac = 1.0 - failed / n
        out.append(ChannelVerdict(name, n, failed, level, frac, pass_fraction, t, p, frac >= pass_fraction))
    return out


# ------------------------------------------------------------------------------------ rendering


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


# -------------------------------------------------------------------------------------- goldens


@dataclasses.dataclass
class Golden:
    """Stored reference of one case (see module docstring).

    Attributes
    ----------
    mean : (C, h, w) float32
        Reference mean (radiance for renders, counts for the analytic scene).
    mean_var : (C, h, w) float32
        Variance of ``mean``.
    mean_dof : int
        Degrees of freedom of ``mean_var``.
    pass_var : (C, h, w) float32
        Variance of one pass at the test spp (one noisy frame for the analytic scene).
    pass_dof : int
    rows : dict name -> (w,) float64
        Extracted rows of the reference (window coordinates).
    rows_pass_std, rows_ref_std : dict name -> (w,) float64
        Per-column Monte Carlo std of the rows of one test pass, and of the reference rows.
    extra : dict name -> ndarray
        Case-specific arrays (``expected`` noise-free counts for the analytic scene).
    provenance : dict
    """

    mean: np.ndarray
    mean_var: np.ndarray
    mean_dof: int
    pass_var: np.ndarray
    pass_dof: int
    rows: dict
    rows_pass_std: dict
    rows_ref_std: dict
    extra: dict
    provenance: dict

    def save(self, path: str | Path) -> Path:
        """Write ``path`` (.npz, compressed) and a ``.json`` sidecar with the provenance."""
        from bench.fileio import _write_bytes_atomic, write_json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {
            "mean": self.mean.astype(np.float32),
            "mean_var": self.mean_var.astype(np.float32),
            "mean_dof": np.int64(self.mean_dof),
            "pass_var": self.pass_var.astype(np.float32),
            "pass_dof": np.int64(self.pass_dof),
            "provenance": np.array(json.dumps(self.provenance, sort_keys=True)),
        }
        for name in self.rows:
            arrays[f"rows__{name}"] = self.rows[name]
            arrays[f"rows_pass_std__{name}"] = self.rows_pass_std[name]
            arrays[f"rows_ref_std__{name}"] = self.rows_ref_std[name]
        for name, value in self.extra.items():
            arrays[f"extra__{name}"] = value
        import io

        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        _write_bytes_atomic(path, buf.getvalue())
        write_json(path.with_suffix(".json"), self.provenance)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Golden:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"golden {str(path)!r} is missing; regenerate with 'laserbench regression regenerate'"
            )
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        rows, pass_std, ref_std, extra = {}, {}, {}, {}
        for key, value in data.items():
            prefix, _, name = key.partition("__")
            target = {"rows": rows, "rows_pass_std": pass_std, "rows_ref_std": ref_std, "extra": extra}
            if name and prefix in target:
                target[prefix][name] = value
        return cls(
            mean=data["mean"],
            mean_var=data["mean_var"],
            mean_dof=int(data["mean_dof"]),
            pass_var=data["pass_var"],
            pass_dof=int(data["pass_dof"]),
            rows=rows,
            rows_pass_std=pass_std,
            rows_ref_std=ref_std,
            extra=extra,
            provenance=json.loads(str(data["provenance"])),
        )


def golden_path(name: str, folder: str | Path | None = None) -> Path:
    return Path(folder or GOLDEN_DIR) / f"{name}.npz"


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _provenance(case, **extra) -> dict:
    from bench.pipeline.frames.frame import versions

    out = {
        "format": GOLDEN_FORMAT,
        "case": case.name,
        "window_rows_cols": list(case.window),
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": versions(),
        "test_passes": case.test_passes,
        "variance_passes": case.variance_passes,
        "extractors": list(case.extractors),
    }
    out.update(extra)
    return out


def _rows_stats(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-column mean and std (ddof 1) of (K, w) rows over the passes that found a line."""
    with np.errstate(invalid="ignore"), warnings_ignored():
        return np.nanmean(rows, axis=0), np.nanstd(rows, axis=0, ddof=1)


class warnings_ignored:
    """Context manager silencing numpy's all-NaN-slice RuntimeWarnings (columns with no line)."""

    def __enter__(self):
        import warnings

        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def generate_render_golden(case: RenderCase, progress=None) -> Golden:
    """Render the reference and variance passes of a Mitsuba case (tens of seconds)."""
    import mitsuba as mi

    loaded = load_case(case)
    ref_seeds = range(REFERENCE_SEED_BASE, REFERENCE_SEED_BASE + case.reference_passes)
    var_seeds = range(VARIANCE_SEED_BASE, VARIANCE_SEED_BASE + case.variance_passes)
    if progress:
        progress(f"{case.name}: {case.reference_passes} reference passes at {case.reference_spp} spp")
    ref = render_passes(loaded, case.reference_spp, ref_seeds)
    if progress:
        progress(f"{case.name}: {case.variance_passes} variance passes at {case.test_spp} spp")
    var = render_passes(loaded, case.test_spp, var_seeds)
    mean = ref.mean(axis=0)
    ref_rows = extract_rows(expected_frames(ref, loaded), case.extractors)
    var_rows = extract_rows(expected_frames(var, loaded), case.extractors)
    golden_rows = extract_rows(expected_frames(mean[None], loaded), case.extractors)
    rows, pass_std, ref_std = {}, {}, {}
    for name in case.extractors:
        rows[name] = golden_rows[name][0]
        pass_std[name] = _rows_stats(var_rows[name])[1]
        ref_std[name] = _rows_stats(ref_rows[name])[1] / math.sqrt(case.reference_passes)
    scene_file = ROOT / case.scene_file
    prov = _provenance(
        case,
        kind="render",
        variant=mi.variant(),
        scene_file=case.scene_file,
        scene_file_sha256_16=_file_hash(scene_file),
        params=case.params,
        reference_spp=case.reference_spp,
        reference_passes=case.reference_passes,
        reference_seeds=[ref_seeds.start, ref_seeds.stop],
        test_spp=case.test_spp,
        variance_seeds=[var_seeds.start, var_seeds.stop],
        channels=list(CHANNELS),
        units="W/(mm^2 sr)",
        sampler=loaded.scene.sensors()[0].sampler().class_name(),
    )
    return Golden(
        mean=mean,
        mean_var=ref.var(axis=0, ddof=1) / case.reference_passes,
        mean_dof=case.reference_passes - 1,
        pass_var=var.var(axis=0, ddof=1),
        pass_dof=case.variance_passes - 1,
        rows=rows,
        rows_pass_std=pass_std,
        rows_ref_std=ref_std,
        extra={},
        provenance=prov,
    )


def _textbook_module():
    from bench.render.scene import load_module

    return load_module(ROOT / "scenes" / "textbook_profile.py")


def textbook_frames(case: AnalyticCase, seeds) -> tuple[np.ndarray, np.ndarray]:
    """Noisy textbook frames in the window, (K, 1, h, w) float64 counts, and the noise-free
    expected counts (1, h, w) float64."""
    module = _textbook_module()
    r0, r1, c0, c1 = case.window
    frames, expected = [], None
    for s in seeds:
        tf = module.render(seed=int(s))
        frames.append(tf.frame[r0:r1, c0:c1].astype(np.float64)[None])
        if expected is None:
            expected = tf.expected[r0:r1, c0:c1][None]
    return np.stack(frames), expected


def generate_textbook_golden(case: AnalyticCase, progress=None) -> Golden:
    """The textbook frame's noise-free counts and its noise ensemble (a few seconds)."""
    seeds = range(VARIANCE_SEED_BASE, VARIANCE_SEED_BASE + case.variance_passes)
    if progress:
        progress(f"{case.name}: {case.variance_passes} noise seeds")
    frames, expected = textbook_frames(case, seeds)
    mean = frames.mean(axis=0)
    frame_rows = extract_rows(frames[:, 0], case.extractors)
    mean_rows = extract_rows(mean, case.extractors)
    rows, pass_std, ref_std = {}, {}, {}
    for name in case.extractors:
        rows[name] = mean_rows[name][0]
        pass_std[name] = _rows_stats(frame_rows[name])[1]
        ref_std[name] = pass_std[name] / math.sqrt(case.variance_passes)
    module = _textbook_module()
    noise_free_rows = extract_rows(expected[0][None], case.extractors)
    extra = {"expected": expected.astype(np.float32)}
    extra.update({f"noise_free_rows_{k}": v[0] for k, v in noise_free_rows.items()})
    prov = _provenance(
        case,
        kind="analytic",
        generator="scenes.textbook_profile",
        generator_version=module.GENERATOR_VERSION,
        scene_file_sha256_16=_file_hash(ROOT / "scenes" / "textbook_profile.py"),
        noise_seeds=[seeds.start, seeds.stop],
        channels=["counts"],
        units="counts",
    )
    var = frames.var(axis=0, ddof=1)
    return Golden(
        mean=mean,
        mean_var=var / case.variance_passes,
        mean_dof=case.variance_passes - 1,
        pass_var=var,
        pass_dof=case.variance_passes - 1,
        rows=rows,
        rows_pass_std=pass_std,
        rows_ref_std=ref_std,
        extra=extra,
        provenance=prov,
    )


def generate(name: str, progress=None) -> Golden:
    """Generate the golden of a case by name."""
    case = CASES[name]
    if isinstance(case, AnalyticCase):
        return generate_textbook_golden(case, progress)
    return generate_render_golden(case, progress)


def regenerate(names=None, folder: str | Path | None = None, progress=None) -> list[Path]:
    """Regenerate and write goldens (all cases by default); returns the written paths."""
    names = list(names or CASES)
    unknown = sorted(set(names) - set(CASES))
    if unknown:
        raise ValueError(f"unknown regression case(s) {unknown}; known: {sorted(CASES)}")
    if any(isinstance(CASES[n], RenderCase) for n in names):
        from bench.render.mitsuba_env import DEFAULT_CPU_VARIANT, ensure_variant

        ensure_variant(DEFAULT_CPU_VARIANT)
    return [generate(n, progress).save(golden_path(n, folder)) for n in names]


# --------------------------------------------------------------------------------------- checks


@dataclasses.dataclass
class RowsVerdict:
    """Outcome of the rows gate for one extractor.

    Attributes
    ----------
    extractor : str
    rows, reference, tolerance : (w,) float64
    n_columns : int
        Columns with a line in both.
    n_outside : int
        Of those, how many differ by more than ``tolerance``.
    n_nan_mismatch : int
        Columns with a line in exactly one of the two.
    passed : bool
    """

    extractor: str
    rows: np.ndarray
    reference: np.ndarray
    tolerance: np.ndarray
    n_columns: int
    n_outside: int
    n_nan_mismatch: int
    passed: bool

    def summary(self) -> str:
        d = np.abs(self.rows - self.reference)
        worst = float(np.nanmax(d / self.tolerance)) if self.n_columns else float("nan")
        return (
            f"rows[{self.extractor}]: {self.n_outside}/{self.n_columns} columns outside tolerance, "
            f"{self.n_nan_mismatch} NaN mismatches, worst |diff|/tol {worst:.2f}, "
            f"median |diff| {float(np.nanmedian(d)):.4f} px"
        )


def rows_gate(
    rows: np.ndarray,
    golden: Golden,
    name: str,
    passes: int,
    *,
    sigmas: float = 5.0,
    floor_px: float = 1e-4,
    allowed_fraction: float = 0.005,
) -> RowsVerdict:
    """Compare rows extracted from the test mean with the golden's.

    Tolerance per column: ``sigmas * sqrt(pass_std² / passes + ref_std²) + floor_px``. Passes when
    at most ``allowed_fraction`` of the columns are outside it or change between line / no line.
    """
    ref = golden.rows[name]
    std = np.sqrt(
        np.nan_to_num(golden.rows_pass_std[name]) ** 2 / passes
        + np.nan_to_num(golden.rows_ref_std[name]) ** 2
    )
    tol = sigmas * std + floor_px
    both = np.isfinite(rows) & np.isfinite(ref)
    mismatch = int(np.count_nonzero(np.isfinite(rows) != np.isfinite(ref)))
    outside = int(np.count_nonzero(np.abs(rows[both] - ref[both]) > tol[both]))
    limit = allowed_fraction * rows.size
    return RowsVerdict(name, rows, ref, tol, int(both.sum()), outside, mismatch, outside + mismatch <= limit)


@dataclasses.dataclass
class CaseResult:
    """A full check of one case: per-channel verdicts, rows gates, and the test mean."""

    name: str
    channels: list
    rows: list
    test_mean: np.ndarray
    golden: Golden
    diagnostics: Path | None = None

    @property
    def images_passed(self) -> bool:
        return all(v.passed for v in self.channels)

    @property
    def rows_passed(self) -> bool:
        return all(v.passed for v in self.rows)

    @property
    def passed(self) -> bool:
        return self.images_passed and self.rows_passed

    def summary(self) -> str:
        parts = [v.summary() for v in self.channels] + [v.summary() for v in self.rows]
        where = f"; diagnostics in {self.diagnostics}" if self.diagnostics else ""
        return f"{self.name}: " + " | ".join(parts) + where


def check_render_case(
    case: RenderCase,
    golden: Golden,
    seeds,
    *,
    alpha: float = 0.01,
    pass_fraction: float = 0.9975,
    **mutations,
) -> CaseResult:
    """Render ``len(seeds)`` passes of a case (optionally mutated, see :func:`scene_dict`) and test
    them against ``golden``."""
    if golden.provenance.get("test_spp") != case.test_spp:
        raise ValueError(
            f"golden {case.name} measured its variance at spp {golden.provenance.get('test_spp')}, "
            f"the case tests at {case.test_spp}: regenerate it"
        )
    loaded = load_case(case, **mutations)
    passes = render_passes(loaded, case.test_spp, seeds)
    verdicts = _image_verdicts(passes, golden, alpha, pass_fraction)
    mean = passes.mean(axis=0)
    rows = extract_rows(expected_frames(mean[None], loaded), case.extractors)
    gates = [rows_gate(rows[n][0], golden, n, len(seeds)) for n in case.extractors]
    return CaseResult(case.name, verdicts, gates, mean, golden)


def check_textbook_case(
    case: AnalyticCase, golden: Golden, seeds, *, alpha: float = 0.01, pass_fraction: float = 0.9975
) -> CaseResult:
    """Test noisy textbook frames of ``seeds`` against the golden ensemble, plus the noise-free
    counts (deterministic: equal to float32 precision) as an extra channel verdict."""
    frames, expected = textbook_frames(case, seeds)
    verdicts = _image_verdicts(frames, golden, alpha, pass_fraction, channels=("counts",))
    stored = golden.extra["expected"].astype(np.float64)
    diff = np.abs(expected - stored)
    ok = diff <= 1e-6 * np.maximum(np.abs(stored), 1.0)
    n = int(ok.size)
    verdicts.append(
        ChannelVerdict(
            "noise_free_counts",
            n,
            n - int(ok.sum()),
            0.0,
            float(ok.mean()),
            1.0,
            (expected - stored)[0],
            ok[0].astype(np.float64),
            bool(ok.all()),
        )
    )
    mean = frames.mean(axis=0)
    rows = extract_rows(mean, case.extractors)
    gates = [rows_gate(rows[n][0], golden, n, len(seeds)) for n in case.extractors]
    return CaseResult(case.name, verdicts, gates, mean, golden)


def _image_verdicts(passes, golden, alpha, pass_fraction, channels=CHANNELS) -> list[ChannelVerdict]:
    k = passes.shape[0]
    test_mean = passes.mean(axis=0)
    # Under the null hypothesis the test passes and the golden's variance passes share one
    # per-pass variance: pool them (the golden's many passes dominate the estimate).
    if k > 1:
        pooled = ((k - 1) * passes.var(axis=0, ddof=1) + golden.pass_dof * golden.pass_var) / (
            k - 1 + golden.pass_dof
        )
        dof = k - 1 + golden.pass_dof
    else:
        pooled, dof = golden.pass_var.astype(np.float64), golden.pass_dof
    return compare_means(
        test_mean,
        pooled / k,
        dof,
        golden.mean,
        golden.mean_var,
        golden.mean_dof,
        channels=channels,
        alpha=alpha,
        pass_fraction=pass_fraction,
    )


def check(name: str, seeds=None, golden: Golden | None = None, **kwargs) -> CaseResult:
    """Check a case by name against its stored golden (seeds default to 0 .. test_passes-1)."""
    case = CASES[name]
    golden = golden or Golden.load(golden_path(name))
    seeds = list(range(case.test_passes)) if seeds is None else list(seeds)
    if isinstance(case, AnalyticCase):
        return check_textbook_case(case, golden, seeds, **kwargs)
    return check_render_case(case, golden, seeds, **kwargs)


# --------------------------------------------------------------------------------- mutations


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


# ----------------------------------------------------------------------------------- diagnostics


def _to_rgb_diverging(t: np.ndarray, limit: float) -> np.ndarray:
    """(h, w) -> (h, w, 3) uint8: blue negative, white 0, red positive, saturating at ``limit``."""
    x = np.clip(np.nan_to_num(t) / limit, -1, 1)
    rgb = np.ones(t.shape + (3,))
    rgb[..., 1] -= np.abs(x)
    rgb[..., 2] -= np.clip(x, 0, 1)
    rgb[..., 0] -= np.clip(-x, 0, 1)
    return (rgb * 255).round().astype(np.uint8)


def _to_gray(img: np.ndarray, scale: float) -> np.ndarray:
    return (
        (np.clip(np.nan_to_num(img) / scale, 0, 1) * 255).round().astype(np.uint8)
        if scale > 0
        else (np.zeros(img.shape, np.uint8))
    )


def write_diagnostics(result: CaseResult, folder: str | Path) -> Path:
    """Write the render mean, the reference, the t-map (PNG per channel, EXR with everything) and a
    summary; returns the folder (also stored on ``result.diagnostics``)."""
    from PIL import Image

    from bench.fileio import write_exr, write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    exr = {}
    for c, verdict in enumerate(result.channels):
        if c >= result.test_mean.shape[0]:
            exr[f"{verdict.channel}.t"] = verdict.t_map.astype(np.float32)
            continue
        render, ref = result.test_mean[c], result.golden.mean[c].astype(np.float64)
        scale = float(np.percentile(ref, 99.9)) or float(ref.max())
        Image.fromarray(_to_gray(render, scale)).save(folder / f"{verdict.channel}_render.png")
        Image.fromarray(_to_gray(ref, scale)).save(folder / f"{verdict.channel}_reference.png")
        Image.fromarray(_to_rgb_diverging(verdict.t_map, 8.0)).save(folder / f"{verdict.channel}_t.png")
        exr[f"{verdict.channel}.render"] = render.astype(np.float32)
        exr[f"{verdict.channel}.reference"] = ref.astype(np.float32)
        exr[f"{verdict.channel}.t"] = verdict.t_map.astype(np.float32)
    write_exr(folder / "diagnostics.exr", exr)
    write_text(folder / "summary.txt", result.summary() + "\n")
    result.diagnostics = folder
    return folder


# ----------------------------------------------------------------------------------------- CLI


def sensitivity(name: str = "profile_target", shift_px: float = 0.1, power: float = 1.02) -> dict[str, Any]:
    """Verdicts of the case for another seed, a laser shift of ``shift_px`` and a power factor."""
    case = CASES[name]
    golden = Golden.load(golden_path(name))
    base = load_case(case)
    shift_mm = laser_shift_for_rows(base.camera, base.lasers[0], shift_px)
    seeds = list(range(500, 500 + case.test_passes))
    out = {}
    for label, mutation in (
        ("another seed", {}),
        (f"shift {shift_px} px ({shift_mm:.4f} mm)", {"laser_shift_mm": shift_mm}),
        (f"power x{power}", {"power_scale": power}),
    ):
        out[label] = check_render_case(case, golden, seeds, **mutation)
    return out
