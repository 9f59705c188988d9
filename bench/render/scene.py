"""Finding, hashing and loading scenes (Mitsuba XML, Python, or analytic).

A scene is named by a path to ``.xml``/``.py`` or by a name under ``scenes/`` (``profile_target``
resolves to ``scenes/profile_target.xml`` first, then ``.py``). Python scenes define
``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``; analytic scenes (no
Mitsuba, e.g. ``textbook_profile``) set ``SCENE_KIND = "analytic"`` and provide ``render``.

Loading errors become :class:`SceneError` with one line that keeps Mitsuba's file/line/column.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import importlib.util
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from bench import settings
from bench.errors import UserInputError, one_line
from bench.render import param_check, scene_checks

#: Extra folders searched for scene names before the bench's own (``os.pathsep``-separated).
SCENE_PATH_ENV = settings.SCENE_PATH


def _builtin_scenes_dir() -> Path:
    """The bench's own ``scenes/`` folder: package data of the ``scenes`` package, so it is found in
    a checkout, an editable install and a plain ``pip install`` alike."""
    import importlib.resources

    return Path(str(importlib.resources.files("scenes")))


SCENES_DIR = _builtin_scenes_dir()


def scene_search_path() -> list[Path]:
    """Folders searched for a scene given by name: ``$LASERBENCH_SCENE_PATH``, then the bench's own.

    A folder of the variable that cannot be searched (missing, not a folder, no permission) is
    skipped with one warning naming it: it must not block every lookup, built-ins included.
    """
    import os
    import warnings

    usable = []
    for folder in settings.scene_path():
        try:
            present = folder.exists() or folder.is_symlink()
            ok = not present or (folder.is_dir() and os.access(folder, os.R_OK | os.X_OK))
        except OSError:
            ok = False
        if ok:
            usable.append(folder)  # a missing folder finds nothing: harmless, kept
        else:
            warnings.warn(
                f"{settings.SCENE_PATH}: skipping {folder} (not a searchable folder: no permission, "
                "or not a folder)",
                stacklevel=2,
            )
    return [*usable, SCENES_DIR]


def _is_scene_file(path: Path) -> bool:
    """A real scene file: a regular file (links followed; dangling links and loops are not), not
    an editor's lock or backup file (``.#name.xml``, ``.~lock.name.xml#``, ``name.xml~``)."""
    name = path.name
    if name.startswith((".", "#", "~")) or name.endswith(("~", "#")) or not path.stem.strip("."):
        return False
    try:
        return path.is_file()
    except OSError:  # permission denied, a loop on an older Python
        return False


def _available_names() -> list[str]:
    """Scene names the search path offers, for messages: real scene files only."""
    names = set()
    for folder in scene_search_path():
        try:
            entries = [*folder.glob("*.xml"), *folder.glob("*.py")]
        except OSError:
            continue
        names |= {p.stem for p in entries if _is_scene_file(p)}
    return sorted(names - {"__init__"})


class SceneError(UserInputError):
    """A scene cannot be found, parsed or instantiated (message: one line)."""


@dataclasses.dataclass(frozen=True)
class SceneSource:
    """Where a scene comes from.

    Attributes
    ----------
    name : str
        Short name (file stem), used for output folders.
    path : Path
        The scene file.
    kind : str
        ``xml``, ``python`` or ``analytic``.
    """

    name: str
    path: Path
    kind: str


def resolve(spec: str | Path) -> SceneSource:
    """Turn a path or a scene name into a :class:`SceneSource` (SceneError if missing)."""
    spec_str = str(spec)
    candidates = [Path(spec_str)]
    if not spec_str.endswith((".xml", ".py")):
        candidates = [d / f"{spec_str}{ext}" for d in scene_search_path() for ext in (".xml", ".py")]
        candidates.append(Path(spec_str))
    elif Path(spec_str).name == spec_str:
        # A bare file name with its suffix (``textbook_profile.py``): the current folder first,
        # then the search path, as a name without a suffix is looked up.
        candidates += [d / spec_str for d in scene_search_path()]
    for path in candidates:
        try:
            found = path.is_file()
        except OSError:  # an unreadable folder on the way: not this candidate
            found = False
        if found:
            path = path.resolve()
            if not path.stem.strip("."):
                # The stem names the output folder: '...xml' would make it '..', outside --out.
                raise SceneError(
                    f"{spec_str}: a scene file needs a name before its suffix (got {path.name!r})"
                )
            if path.suffix == ".xml":
                return SceneSource(path.stem, path, "xml")
            if path.suffix == ".py":
                kind = "analytic" if 'SCENE_KIND = "analytic"' in path.read_text() else "python"
                return SceneSource(path.stem, path, kind)
    if spec_str.endswith((".xml", ".py")):
        target = Path(spec_str)
        if target.exists() or target.is_symlink():
            why = "not a regular file" if target.exists() else "a dangling link"
            raise SceneError(f"scene file {spec_str}: {why}")
        raise SceneError(f"scene file not found: {spec_str}")
    raise SceneError(f"unknown scene '{spec_str}'; available: {', '.join(_available_names())}")


def xml_defaults(path: Path) -> dict[str, str]:
    """``<default name=... value=...>`` entries of an XML scene (SceneError on malformed XML)."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, col = exc.position
        raise SceneError(
            f"{path}: malformed XML (line {line}, col {col + 1}): {exc.msg if hasattr(exc, 'msg') else exc}"
        ) from None
    return {d.get("name"): d.get("value") for d in root.iter("default") if d.get("name")}


def _module_name(path: Path) -> str:
    return f"laserbench_scene_{Path(path).stem}"


def load_module(path: Path):
    """Import a scene module from its file path (as ``laserbench_scene_<stem>``).

    The scene's folder is on ``sys.path`` while it runs, so a scene can import helper modules
    that sit beside it (they become scene inputs, see ``bench.render.scene_inputs``).
    """
    path = Path(path)
    name = _module_name(path)
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SceneError(f"{path}: cannot import as a Python scene")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    folder = str(path.resolve().parent)
    added = folder not in sys.path
    if added:
        sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # a broken scene file is the user's error, not ours
        # Chained (not `from None`) so LASERBENCH_DEBUG=1 can show the scene's own traceback.
        raise SceneError(scene_exception_line(path, exc)) from exc
    finally:
        if added:
            with contextlib.suppress(ValueError):
                sys.path.remove(folder)
    return module


def scene_exception_line(path: Path, exc: BaseException) -> str:
    """One line for an exception raised by a user's Python scene: type, message and the file and
    line where it was raised (the deepest frame inside the scenes' folder, else the deepest)."""
    import traceback

    where = None
    if isinstance(exc, SyntaxError) and exc.filename:
        where = (exc.filename, exc.lineno)
    else:
        frames = traceback.extract_tb(exc.__traceback__)
        inside = [f for f in frames if Path(f.filename).resolve().parent == Path(path).resolve().parent]
        pick = (inside or frames)[-1:] if frames else []
        if pick:
            where = (pick[0].filename, pick[0].lineno)
    at = f" (at {where[0]}:{where[1]})" if where else ""
    text = one_line(str(exc))
    return f"{path}: {type(exc).__name__}{': ' + text if text else ''}{at}"


def scene_hash(source: SceneSource, params: dict[str, Any] | None = None, inputs: dict | None = None) -> str:
    """Content hash of a scene and its parameters.

    With ``inputs`` (the manifest recorded while loading, ``bench.render.scene_inputs``) it covers
    every file the scene read and nothing else; without, the scene file alone (the key a cache
    lookup starts from before anything is loaded; the entry's manifest is then checked).
    """
    from bench.render import scene_inputs

    h = hashlib.sha256()
    if inputs:
        h.update(scene_inputs.manifest_digest(inputs).encode())
    else:
        h.update(source.path.read_bytes())
    h.update(json.dumps(params or {}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def inputs_manifest(source: SceneSource, opened: set[str], scene_dict: dict | None = None) -> dict:
    """The manifest of every file ``source`` read while loading (see ``bench.render.scene_inputs``):
    the files opened inside ``scene_inputs.recording()``, an XML scene's includes and ``filename``
    properties, the user modules the scene module reaches, a Python dict's ``filename`` entries."""
    from bench.render import scene_inputs

    files = set(opened)
    if source.kind == "xml":
        files |= scene_inputs.xml_files(source.path)
    module = sys.modules.get(_module_name(source.path))
    if module is not None and source.kind != "xml":
        files |= scene_inputs.module_files(module)
    if scene_dict is not None:
        files |= scene_inputs.dict_filenames(scene_dict)
    return scene_inputs.manifest(source.path, files)


@dataclasses.dataclass
class LoadedScene:
    """A Mitsuba scene with the bench's view of it.

    Attributes
    ----------
    source : SceneSource
    scene : mitsuba.Scene
    params : dict
        Effective parameters (spp, seed, ...).
    camera : bench.model.camera_model.CameraModel
    electronics : dict
        Sensor-electronics settings read by the ``scheimpflug`` sensor.
    lasers : list[dict]
        Float64 geometry of every ``laser_sheet`` (see ``LaserSheet.geometry``).
    max_depth : int
        Integrator depth (1 = direct lighting only).
    inputs : dict
        Every file the scene read while loading, ``{path relative to the scene: sha256}``.
    band_sensors, ambient_integrator :
        Derived Mitsuba objects built on first use by ``bench.render.radiance`` (kept so repeated frames
        reuse them).
    """

    source: SceneSource
    scene: Any
    params: dict
    camera: Any
    electronics: dict
    lasers: list
    max_depth: int
    inputs: dict = dataclasses.field(default_factory=dict)
    band_sensors: dict = dataclasses.field(default_factory=dict)
    ambient_integrator: Any = None
    #: The scene-parameter overrides it was loaded with (spp and seed excluded), for cache keys.
    overrides: dict = dataclasses.field(default_factory=dict)

    @property
    def spp(self) -> int:
        return int(self.params["spp"])

    @property
    def seed(self) -> int:
        return int(self.params["seed"])


def load(source: SceneSource, *, variant: str | None = None, **overrides) -> LoadedScene:
    """Load an XML or Python scene into Mitsuba (SceneError with one line on failure).

    ``overrides`` (e.g. ``spp``, ``seed``) replace the scene's defaults; a name the scene does not
    declare is an error.
    """
    from bench.render.mitsuba_env import ensure_variant

    ensure_variant(variant)
    from bench.render import scene_inputs
    from bench.render.plugins.laser_sheet import LaserSheet
    from bench.render.plugins.scheimpflug import ScheimpflugSensor

    overrides = {k: v for k, v in overrides.items() if v is not None}
    _check_render_params(source, overrides)
    with scene_inputs.recording() as opened:
        scene, params, scene_dict = _load_mitsuba_scene(source, overrides)
    inputs = inputs_manifest(source, opened, scene_dict)
    params.setdefault("spp", scene.sensors()[0].sampler().sample_count())
    params.setdefault("seed", 0)
    sensors = [s for s in scene.sensors() if isinstance(s, ScheimpflugSensor)]
    if not sensors:
        raise SceneError(f"{source.path}: the scene needs a 'scheimpflug' sensor")
    lasers = [e.geometry() for e in scene.emitters() if isinstance(e, LaserSheet)]
    if not lasers:
        raise SceneError(f"{source.path}: the scene needs at least one 'laser_sheet' emitter")
    integrator = scene.integrator()
    camera = sensors[0].camera_model()
    _checked(scene_checks.check_loaded, str(source.path), scene, camera, params)
    loaded = LoadedScene(
        source=source,
        scene=scene,
        params={k: _number(v) for k, v in params.items()},
        camera=camera,
        electronics=dict(sensors[0].electronics),
        lasers=lasers,
        max_depth=int(getattr(integrator, "max_depth", 1)),
        inputs=inputs,
        overrides={k: v for k, v in overrides.items() if k not in ("spp", "seed")},
    )
    return loaded


def load_overrides(overrides: dict | None, *, spp: int | None = None, seed: int | None = None) -> dict:
    """The keyword overrides for :func:`load` from ``--set`` values and the ``--spp``/``--seed`` options.

    ``spp`` and ``seed`` are scene parameters too (``--set spp=N``), so a caller that passes both
    ``spp=`` and ``**overrides`` holding ``spp`` would call ``load`` with the keyword twice. Here
    they are merged: an option given beside an equal ``--set`` value is fine, two different
    values are a :class:`SceneError`. Call as ``load(source, **load_overrides(params, spp=...))``.
    """
    merged = dict(overrides or {})
    for name, value in (("spp", spp), ("seed", seed)):
        if value is None:
            continue
        if name in merged and merged[name] is not None and str(merged[name]) != str(value):
            raise SceneError(f"--{name} {value} and --set {name}={merged[name]} disagree; give one")
        merged[name] = value
    return merged


def _load_mitsuba_scene(source: SceneSource, overrides: dict):
    """``(mitsuba scene, parameters, the Python scene's dict or None)``; SceneError on failure."""
    import mitsuba as mi

    scene_dict = None
    if source.kind == "xml":
        defaults = xml_defaults(source.path)
        _check_overrides(source, overrides, defaults)
        _check_render_params(source, {**defaults, **overrides})
        params = {**defaults, **{k: str(v) for k, v in overrides.items()}}
        _checked(scene_checks.check_finite_params, str(source.path), params)
        _checked(param_check.check_ranges, str(source.path), params)
        _checked(scene_checks.check_xml_meshes, source.path, params)
        film = scene_checks.xml_film_size(source.path, params)
        if film is not None:
            _checked(scene_checks.check_film_size, str(source.path), *film)
        from bench.render.user_mesh import expand_xml

        expanded = expand_xml(source.path)  # <shape type="usermesh">: the user's own mesh file
        try:
            # optimize=False keeps every shape (and its id) separate: Mitsuba would otherwise merge
            # meshes that share a material, and scans move shapes by id.
            strings = {k: str(v) for k, v in overrides.items()}
            if expanded is None:
                scene = mi.load_file(str(source.path), optimize=False, **strings)
            else:
                scene = mi.load_string(expanded, optimize=False, **strings)
        except Exception as exc:
            raise SceneError(one_line(str(exc))) from None
    elif source.kind == "python":
        module = load_module(source.path)
        defaults = getattr(module, "DEFAULTS", {})
        _check_overrides(source, overrides, defaults)
        params = {**defaults, **overrides}
        _checked(scene_checks.check_finite_params, str(source.path), params)
        _checked(param_check.check_ranges, str(source.path), params)
        try:
            scene_dict = module.scene(**overrides)
        except Exception as exc:  # the user's scene code: type, file and line
            raise SceneError(scene_exception_line(source.path, exc)) from exc
        film = scene_checks.dict_film_size(scene_dict)
        if film is not None:
            _checked(scene_checks.check_film_size, str(source.path), *film)
        try:
            scene = mi.load_dict(scene_dict)
        except Exception as exc:
            raise SceneError(f"{source.path}: {one_line(str(exc))}") from None
    else:
        raise SceneError(f"{source.path}: an analytic scene has no Mitsuba form")
    return scene, params, scene_dict


def _checked(check, *args) -> None:
    """Run one of ``bench.render.scene_checks``; its ValueError is the scene's one-line error."""
    try:
        check(*args)
    except ValueError as exc:
        raise SceneError(str(exc)) from None


def _check_render_params(source: SceneSource, params: dict) -> None:
    """spp and seed must be usable before Mitsuba sees them (spp 0 crashes its sampler)."""
    for name, minimum in (("spp", 1), ("seed", 0)):
        if name not in params:
            continue
        try:
            value = int(str(params[name]))
        except ValueError:
            raise SceneError(
                f"{source.path}: parameter '{name}' must be an integer, got {params[name]!r}"
            ) from None
        if value < minimum:
            raise SceneError(f"{source.path}: parameter '{name}' must be >= {minimum}, got {value}")


def _check_overrides(source: SceneSource, overrides: dict, defaults: dict) -> None:
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise SceneError(
            f"{source.path}: unknown scene parameter(s) {unknown}; "
            f"the scene declares: {', '.join(sorted(defaults))}"
        )


def _number(value):
    if isinstance(value, str):
        for cast in (int, float):
            try:
                return cast(value)
            except ValueError:
                pass
    return value


def merged_params(scene_name: str, defaults: dict, params: dict) -> dict:
    """A Python scene's effective parameters; an undeclared name is a one-line ValueError."""
    unknown = set(params) - set(defaults)
    if unknown:
        raise ValueError(f"{scene_name}: unknown parameter(s) {sorted(unknown)}; known: {sorted(defaults)}")
    return {**defaults, **params}


# ------------------------------------------------------------------ parameter overrides (--set)


def scene_defaults(source: SceneSource) -> dict[str, Any]:
    """The parameters a scene declares, with their defaults: XML ``<default>`` values (str),
    a Python scene's ``DEFAULTS``, or the keyword defaults of an analytic scene's ``render``."""
    if source.kind == "xml":
        return dict(xml_defaults(source.path))
    module = load_module(source.path)
    if source.kind == "python" or hasattr(module, "DEFAULTS"):
        return dict(getattr(module, "DEFAULTS", {}))
    import inspect

    signature = inspect.signature(module.render)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if p.default is not inspect.Parameter.empty
    }


def _typed_value(default: Any, text: str, xml: bool) -> Any:
    """``text`` converted to the type of ``default`` (ValueError if it does not fit)."""
    text = text.strip()
    if isinstance(default, bool):
        if text.lower() in ("1", "true", "yes", "on"):
            return True
        if text.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError("expected true or false")
    if isinstance(default, str) and xml:
        # XML has no types: an integer-looking default takes an integer (or, as Mitsuba reads
        # most such values as floats, a number); a number-looking one a number; text anything.
        for cast in (int, float):
            try:
                cast(default)
            except ValueError:
                continue
            try:
                return int(text) if cast is int and text.lstrip("+-").isdigit() else float(text)
            except ValueError:
                raise ValueError("expected a number") from None
        return text
    if isinstance(default, int):
        try:
            return int(text)
        except ValueError:
            raise ValueError("expected an integer") from None
    if isinstance(default, float):
        try:
            return float(text)
        except ValueError:
            raise ValueError("expected a number") from None
    if default is None:  # untyped (e.g. "tilt": None = derived): a number if it reads as one
        value = _number(text)
        return None if text.lower() == "none" else value
    return text


def parse_overrides(source: SceneSource, pairs: list[str] | None) -> dict[str, Any]:
    """Parse ``--set KEY=VALUE`` pairs against a scene's declared parameters.

    Each value is typed from the scene's default (XML ``<default>``, Python ``DEFAULTS``, an
    analytic scene's ``render`` keywords). An unknown key, a pair without ``=`` or a value of the
    wrong type raises :class:`SceneError` with one line listing the scene's parameters.

    Returns
    -------
    dict
        ``{name: typed value}`` in the order given (a repeated key keeps the last value).
    """
    if not pairs:
        return {}
    defaults = scene_defaults(source)
    listing = ", ".join(f"{k}={v}" for k, v in defaults.items()) or "(none)"
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = str(pair).partition("=")
        key = key.strip()
        if not sep or not key:
            raise SceneError(f"--set {pair!r}: expected KEY=VALUE; {source.name} declares: {listing}")
        if key not in defaults:
            raise SceneError(f"--set: {source.name} has no parameter {key!r}; it declares: {listing}")
        try:
            out[key] = _typed_value(defaults[key], text, xml=source.kind == "xml")
        except ValueError as exc:
            raise SceneError(
                f"--set {key}={text!r}: {exc} (default {defaults[key]!r}); {source.name} declares: {listing}"
            ) from None
    return out
