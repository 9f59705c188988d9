"""Goldens: the stored reference of each case, where they live, and their regeneration.

A golden (``<name>.npz`` + a ``<name>.json`` provenance sidecar) lives in ``$LASERBENCH_GOLDENS``
when set, else in the checkout's ``tests/data/goldens`` (:func:`golden_dir`, read at call time).
Regenerate after an intended change of the scenes, plugins or sensor model::

    laserbench regression regenerate [NAME ...]
    LASERBENCH_REGEN_GOLDENS=1 pytest -m regression
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from bench import settings
from bench.harness.regression.cases import (
    CASES,
    CHANNELS,
    REFERENCE_SEED_BASE,
    ROOT,
    VARIANCE_SEED_BASE,
    AnalyticCase,
    RenderCase,
)
from bench.harness.regression.rendering import (
    expected_frames,
    extract_rows,
    load_case,
    render_passes,
    textbook_frames,
    textbook_module,
)
from bench.harness.regression.stats import rows_mean_std

#: Version of the golden file layout.
GOLDEN_FORMAT = 1


def golden_dir() -> Path:
    """Where goldens are read and written: ``$LASERBENCH_GOLDENS``, else the checkout's test data."""
    return settings.goldens_dir() or ROOT / "tests" / "data" / "goldens"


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
    """The golden file of case ``name`` in ``folder`` (default :func:`golden_dir`)."""
    return Path(folder or golden_dir()) / f"{name}.npz"


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


def _provenance(case, **extra) -> dict:
    from bench.provenance import versions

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
        pass_std[name] = rows_mean_std(var_rows[name])[1]
        ref_std[name] = rows_mean_std(ref_rows[name])[1] / math.sqrt(case.reference_passes)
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
        pass_std[name] = rows_mean_std(frame_rows[name])[1]
        ref_std[name] = pass_std[name] / math.sqrt(case.variance_passes)
    module = textbook_module()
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
