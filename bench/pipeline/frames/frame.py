"""One frame end to end: render radiance, cast ground truth, expose the sensor, write the files.

Output folder (every file written to a temporary name, then renamed):

``frame.png``       sensor counts, 8- or 16-bit grayscale
``radiance.exr``    float32 channels ``laser`` and ``ambient``, W/(mm² sr)
``truth.csv``       ``col,row,height_mm,state,saturated``, one line per crossing
``calibration.json`` image <-> laser-plane homography
``meta.json``       scene, hash, variant, versions, spp, seed, timings

One request, one trip: a :class:`FrameRequest` (scene, render settings, overrides) is built once
and passed down; its cache key reads the scene file and its declared defaults once, and the frame
it builds records its inputs manifest once (while the scene loads) and hashes it once
(``meta["scene_hash"]``). :func:`produce_frame`, :func:`render_frame`, :func:`analytic_frame` and
:func:`frame_key` are the same paths for callers that hold no request.
"""

from __future__ import annotations

import dataclasses
import functools
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio
from bench.model import exposure, sensor
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable


@dataclasses.dataclass
class Frame:
    """A rendered frame with its ground truth.

    Attributes
    ----------
    frame : (H, W) uint8 or uint16 counts
    laser, ambient : (H, W) float32 radiance, W/(mm² sr)
    truth : TruthTable
    calibration : Calibration
    settings : bench.model.sensor.SensorSettings
    meta : dict
    """

    frame: np.ndarray
    laser: np.ndarray
    ambient: np.ndarray
    truth: TruthTable
    calibration: Calibration
    settings: sensor.SensorSettings
    meta: dict


@functools.cache
def _installed_versions() -> tuple:
    # importlib.metadata scans site-packages (~1.6 ms); scans ask once per frame.
    from importlib.metadata import PackageNotFoundError, version

    out = [("python", platform.python_version())]
    for name in ("laserbench", "mitsuba", "drjit", "numpy", "trimesh"):
        try:
            out.append((name, version(name)))
        except PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def versions() -> dict:
    """Versions of the packages that shape a result (looked up once per process)."""
    return dict(_installed_versions())


@dataclasses.dataclass(frozen=True)
class FrameRequest:
    """One frame as asked for: the scene, how to render it and its parameter overrides.

    A request is built once and passed down to the cache lookup and the builder, so the scene's
    declared defaults and its file hash are read once (:attr:`key`), however many keys derive from
    it (a scan's per-frame keys: :meth:`key_for`).

    Attributes
    ----------
    source : bench.render.scene.SceneSource
    variant : str or None
        Mitsuba variant (None: the default one; ignored for analytic scenes).
    spp, seed : int or None
        Samples per pixel and seed (None: the scene's; spp is ignored for analytic scenes).
    band : bool
        Render only the rows the laser can reach at full spp (``bench.render.radiance.laser_band``).
    params : dict
        Scene parameter overrides (``bench.render.scene.parse_overrides``), part of the key.
    """

    source: Any
    variant: str | None = None
    spp: int | None = None
    seed: int | None = None
    band: bool = False
    params: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "params", dict(self.params or {}))

    @functools.cached_property
    def _key_basis(self) -> tuple[str, dict]:
        """``(scene file hash, key parameters before seed and extras)``, read once per request."""
        from bench.render import scene

        source = self.source
        if source.kind == "xml":
            params = dict(scene.xml_defaults(source.path))
        elif source.kind == "python":
            params = dict(getattr(scene.load_module(source.path), "DEFAULTS", {}))
        else:
            params = {}
        params.update(self.params)
        if self.spp is not None:
            params["spp"] = self.spp
        if source.kind != "analytic":
            from bench.render.mitsuba_env import default_variant

            params["variant"] = self.variant or default_variant()
            params["band"] = bool(self.band)
        return scene.scene_hash(source), params

    @functools.cached_property
    def key(self) -> str:
        """Cache key of this frame (:func:`frame_key`), computed once."""
        return self.key_for(seed=self.seed)

    def key_for(self, *, seed: int | None, extra: dict | None = None) -> str:
        """Cache key of this request's frame with ``seed`` and ``extra`` key parameters (a scan's
        shift and band), computed without importing Mitsuba and without reading the scene again."""
        from bench.pipeline.frames import render_cache as cache

        scene_file_hash, base = self._key_basis
        params = dict(base)
        if seed is not None:  # after the overrides, as the render applies it
            params["seed"] = seed
        params.update(extra or {})
        vers = {**versions(), "render_code": render_code_hash()}
        seed_value = int(params.get("seed", 0))
        return cache.cache_key(scene_file_hash, {k: str(v) for k, v in params.items()}, vers, seed_value)


def frame_key(source, *, variant=None, spp=None, seed=None, band=False, extra=None, params=None) -> str:
    """Cache key of the frame ``produce_frame`` would make, computed without importing Mitsuba.

    ``params`` are the scene overrides given to ``produce_frame`` (they replace the defaults).
    A caller that needs several keys of one scene builds one :class:`FrameRequest` instead.
    """
    request = FrameRequest(source, variant=variant, spp=spp, seed=seed, band=band, params=params)
    return request.key_for(seed=seed, extra=extra)


def build_frame(request: FrameRequest, *, progress=None) -> Frame:
    """Render any scene kind into a :class:`Frame` (``spp``/``variant`` ignored for analytic ones)."""
    if request.source.kind == "analytic":
        return _analytic(request)
    return _render(request, progress=progress)


def _scene_hash(source, params: dict, inputs: dict) -> str:
    """``meta["scene_hash"]`` (both scene kinds): the hash of every file the scene read (its inputs
    manifest, recorded once while loading) and of its effective parameters."""
    from bench.render.scene import scene_hash

    return scene_hash(source, params, inputs)


def _render(request: FrameRequest, *, progress=None) -> Frame:
    """Render a Mitsuba scene (XML or Python) into a :class:`Frame`."""
    from bench.render import param_check, scene, truth
    from bench.render import radiance as render

    source, overrides = request.source, request.params
    t0 = time.perf_counter()
    loaded = scene.load(
        source, variant=request.variant, **scene.load_overrides(overrides, spp=request.spp, seed=request.seed)
    )
    t_load = time.perf_counter() - t0
    # Sensor electronics and calibration are checked before anything is rendered.
    try:
        settings = render.sensor_settings(loaded)
        calibration = render.laser_plane_calibration(loaded.camera, loaded.lasers[0])
    except (ValueError, TypeError) as exc:
        raise scene.SceneError(f"{source.path}: {exc}") from None
    # Only a scene that will render is told which recorded parameters its sensor does not use.
    param_check.warn_mismatches(loaded)
    if progress:
        progress("rendering")
    band = render.laser_band(loaded) if request.band else None
    laser, ambient, t_render = render.render_radiance(loaded, band=band)
    if progress:
        progress("ground truth")
    t1 = time.perf_counter()
    table = truth.compute_truth(loaded.scene, loaded.camera, loaded.lasers[0])
    t_truth = time.perf_counter() - t1
    settings, exposure_used = exposure.resolve(
        settings, laser, ambient, auto=bool(loaded.electronics.get("auto_exposure"))
    )
    expected = sensor.expected_counts(laser, ambient, settings)
    table = truth.mark_saturated(table, expected, sensor.full_scale(settings))
    counts = sensor.expose(laser, ambient, settings, seed=loaded.seed)
    import mitsuba as mi

    meta = {
        "scene": source.name,
        "scene_file": source.path.name,
        "scene_hash": _scene_hash(
            source, {"spp": loaded.spp, "seed": loaded.seed, **overrides}, loaded.inputs
        ),
        "inputs": loaded.inputs,
        "kind": source.kind,
        "variant": mi.variant(),
        "spp": loaded.spp,
        "seed": loaded.seed,
        "band_rows": list(band) if band else None,
        "params": loaded.params,
        "overrides": dict(overrides),
        "width": int(counts.shape[1]),
        "height": int(counts.shape[0]),
        "bits": settings.bits,
        "full_scale": sensor.full_scale(settings),
        "sensor": dataclasses.asdict(settings),
        "exposure": exposure_used,
        "rendered": param_check.rendered_values(loaded),
        "camera": {
            "focal_length_mm": loaded.camera.focal_length,
            "f_number": loaded.camera.f_number,
            "focus_distance_mm": loaded.camera.focus_distance,
            "tilt_deg": loaded.camera.tilt_deg,
            "pixel_pitch_um": loaded.camera.pixel_pitch_um,
        },
        "versions": versions(),
        "timings_s": {"load": t_load, "render": t_render, "truth": t_truth},
    }
    return Frame(counts, laser, ambient, table, calibration, settings, meta)


def render_frame(
    source, *, spp=None, seed=None, variant=None, progress=None, band=False, params=None
) -> Frame:
    """Render a Mitsuba scene (XML or Python) into a :class:`Frame`.

    The whole frame is rendered at the scene's spp. ``band=True`` renders only the rows where the
    laser can appear at full spp and the rest at a few spp (see ``render.laser_band``): cheaper,
    for callers that then search only those rows (scans pass them as the extractors' ROI).
    ``params`` overrides scene parameters (``bench.render.scene.parse_overrides``).
    """
    request = FrameRequest(source, variant=variant, spp=spp, seed=seed, band=band, params=params)
    return _render(request, progress=progress)


#: Files :func:`write_frame` writes, and the record of what it last wrote (frame key + digests).
FRAME_FILES = ("radiance.exr", "truth.csv", "calibration.json", "frame.png", "meta.json")
WRITTEN_RECORD = ".frame_written.json"


def _digests(out: Path) -> dict[str, str] | None:
    import hashlib

    found = {}
    for name in FRAME_FILES[:-1]:  # meta.json is compared by content (it says hit or miss)
        try:
            found[name] = hashlib.sha256((out / name).read_bytes()).hexdigest()
        except OSError:
            return None
    return found


def _already_written(out: Path, key: str) -> bool:
    """True when ``out`` holds exactly the files of the frame with cache key ``key``."""
    import json

    try:
        record = json.loads((out / WRITTEN_RECORD).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and record.get("key") == key and record.get("sha256") == _digests(out)


def _write_meta_if_changed(path: Path, meta: dict) -> None:
    import json

    try:
        if json.loads(path.read_text()) == json.loads(json.dumps(fileio.to_jsonable(meta))):
            return
    except (OSError, ValueError):
        pass
    fileio.write_json(path, meta)


def write_frame(frame: Frame, out_dir: str | Path, *, key: str | None = None) -> Path:
    """Write a frame's files into ``out_dir`` (created if needed); returns the folder.

    With the frame's cache ``key``, a folder that already holds this frame's files, byte for byte
    (checked by digest, so an edited or damaged file is rewritten), is left as it is: a re-run
    from the cache writes nothing it does not have to.
    """
    out = Path(out_dir)
    if key is not None and _already_written(out, key):
        _write_meta_if_changed(out / "meta.json", frame.meta)
        return out
    out.mkdir(parents=True, exist_ok=True)
    (out / WRITTEN_RECORD).unlink(missing_ok=True)  # stale until every file is rewritten
    fileio.write_exr(out / "radiance.exr", {"laser": frame.laser, "ambient": frame.ambient})
    frame.truth.write(out / "truth.csv")
    fileio.write_json(out / "calibration.json", frame.calibration.to_json())
    fileio.write_png(out / "frame.png", frame.frame)
    fileio.write_json(out / "meta.json", frame.meta)
    if key is not None:
        fileio.write_json(out / WRITTEN_RECORD, {"key": key, "sha256": _digests(out)})
    return out


def _analytic(request: FrameRequest) -> Frame:
    """Render an analytic scene (no Mitsuba, e.g. ``textbook_profile``) into a :class:`Frame`."""
    from bench.render import scene_inputs
    from bench.render.scene import SceneError, inputs_manifest, load_module, scene_exception_line

    source = request.source
    overrides = dict(request.params)
    seed = request.seed
    if seed is None and "seed" in overrides:
        seed = overrides.pop("seed")
    overrides.pop("seed", None)
    seed = 0 if seed is None else int(seed)
    t0 = time.perf_counter()
    with scene_inputs.recording() as opened:
        module = load_module(source.path)
        try:
            tf = module.render(seed=seed, **overrides)
        except (ValueError, TypeError) as exc:  # a bad override value, reported by the scene itself
            raise SceneError(scene_exception_line(source.path, exc)) from exc
    inputs = inputs_manifest(source, opened)
    seconds = time.perf_counter() - t0
    k = sensor.electrons_per_radiance(tf.settings)
    meta = dict(tf.meta)
    meta.update(
        {
            "scene": source.name,
            "scene_file": source.path.name,
            "inputs": inputs,
            "kind": "analytic",
            "variant": None,
            "spp": None,
            "seed": seed,
            "params": {"seed": seed, **overrides},
            "overrides": dict(request.params),
            "width": int(tf.frame.shape[1]),
            "height": int(tf.frame.shape[0]),
            "bits": tf.settings.bits,
            "full_scale": sensor.full_scale(tf.settings),
            "versions": versions(),
            "timings_s": {"render": seconds},
        }
    )
    meta["scene_hash"] = _scene_hash(source, {"seed": seed, **overrides}, inputs)
    laser = (tf.laser_e / k).astype(np.float32)
    ambient = (np.broadcast_to(tf.ambient_e, tf.laser_e.shape) / k).astype(np.float32)
    return Frame(tf.frame, laser, ambient, tf.truth, tf.calibration, tf.settings, meta)


def analytic_frame(source, *, seed=None, params=None) -> Frame:
    """Render an analytic scene (no Mitsuba, e.g. ``textbook_profile``) into a :class:`Frame`;
    ``params`` are keyword overrides of its ``render`` function."""
    return _analytic(FrameRequest(source, seed=seed, params=params))


def produce_frame(
    source, *, spp=None, seed=None, variant=None, progress=None, band=False, params=None
) -> Frame:
    """Render any scene kind into a :class:`Frame` (``spp``/``variant`` ignored for analytic ones).

    ``params``: scene parameter overrides from ``bench.render.scene.parse_overrides`` (recorded in
    ``meta.json`` as ``overrides``; :func:`frame_key` takes the same dict).
    """
    request = FrameRequest(source, variant=variant, spp=spp, seed=seed, band=band, params=params)
    return build_frame(request, progress=progress)


#: Packages of the bench whose every module can change a rendered frame or its truth. Whole layers,
#: not a list of files, so a module added to one of them is covered the day it is added.
RENDER_LAYERS = ("model", "render")
#: The ``bench`` package folder (this module is ``bench/pipeline/frames/frame.py``).
_BENCH_ROOT = Path(__file__).resolve().parents[2]


def render_code_files() -> list[Path]:
    """The source files behind every frame: the model and render layers (plugins included), the
    leaf helpers at the package root, and this frame builder. Sorted, so the hash is stable."""
    files = [p for layer in RENDER_LAYERS for p in (_BENCH_ROOT / layer).rglob("*.py")]
    files += list(_BENCH_ROOT.glob("*.py")) + [Path(__file__).resolve()]
    return sorted(set(files))


@functools.cache
def render_code_hash() -> str:
    """Hash of the bench code that produces frames (so an edited plugin never hits a stale frame).

    Computed once per process: the sources do not change while a command runs.
    """
    import hashlib

    h = hashlib.sha256()
    for path in render_code_files():
        h.update(path.relative_to(_BENCH_ROOT).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()[:16]
