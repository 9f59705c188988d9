"""Finding, hashing and loading scenes (Mitsuba XML, Python, or analytic).

A scene is named by a path to ``.xml``/``.py`` or by a name under ``scenes/`` (``profile_target``
resolves to ``scenes/profile_target.xml`` first, then ``.py``). Python scenes define
``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``; analytic scenes (no
Mitsuba, e.g. ``textbook_profile``) set ``SCENE_KIND = "analytic"`` and provide ``render``.

Loading errors become :class:`SceneError` with one line that keeps Mitsuba's file/line/column.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"


class SceneError(ValueError):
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
        candidates = [SCENES_DIR / f"{spec_str}.xml", SCENES_DIR / f"{spec_str}.py", Path(spec_str)]
    for path in candidates:
        if path.is_file():
            path = path.resolve()
            if path.suffix == ".xml":
                return SceneSource(path.stem, path, "xml")
            if path.suffix == ".py":
                kind = "analytic" if 'SCENE_KIND = "analytic"' in path.read_text() else "python"
                return SceneSource(path.stem, path, kind)
    if spec_str.endswith((".xml", ".py")):
        raise SceneError(f"scene file not found: {spec_str}")
    known = sorted(
        {p.stem for p in SCENES_DIR.glob("*.xml")} | {p.stem for p in SCENES_DIR.glob("*.py")} - {"__init__"}
    )
    raise SceneError(f"unknown scene '{spec_str}'; available: {', '.join(known)}")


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


def load_module(path: Path):
    """Import a scene module from its file path (as ``laserbench_scene_<stem>``)."""
    name = f"laserbench_scene_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise SceneError(f"{path}: cannot import as a Python scene")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except (Exception, SystemExit) as exc:  # a broken scene file is the user's error, not ours
        raise SceneError(f"{path}: {type(exc).__name__}: {one_line(str(exc))}") from None
    return module


def one_line(message: str) -> str:
    """Mitsuba errors span lines and carry '[file.cpp:123]' tags: keep the content on one line."""
    message = re.sub(r"\[[\w./]+\.(cpp|h|py):\d+\]\s*", "", message)
    parts = [p.strip(" -") for p in message.splitlines() if p.strip()]
    # A Python plugin's exception arrives with its traceback inlined: keep only the message.
    parts = [p for p in parts if not p.startswith(("Traceback (most recent call last)", 'File "'))]
    parts = [p.replace("Traceback (most recent call last):", "").strip() for p in parts]
    return "; ".join(p for p in parts if p and not p.startswith("^"))


def scene_hash(source: SceneSource, params: dict[str, Any] | None = None) -> str:
    """Content hash of a scene: its file, the mesh files it references, and the parameters."""
    h = hashlib.sha256()
    h.update(source.path.read_bytes())
    if source.kind == "xml":
        for match in re.finditer(rb'name="filename"\s+value="([^"]+)"', source.path.read_bytes()):
            mesh = source.path.parent / match.group(1).decode()
            if mesh.is_file():
                h.update(mesh.read_bytes())
    if source.kind in ("python", "analytic"):
        # Python scenes build meshes with the bench's geometry code and may build on sibling
        # scene modules (e.g. a variant of profile_target): include all of them.
        h.update((Path(__file__).parent / "geometry.py").read_bytes())
        for sibling in sorted(source.path.parent.glob("*.py")):
            h.update(sibling.name.encode() + sibling.read_bytes())
    h.update(json.dumps(params or {}, sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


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
    band_sensors: dict = dataclasses.field(default_factory=dict)
    ambient_integrator: Any = None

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
    import mitsuba as mi

    from bench.render.plugins.laser_sheet import LaserSheet
    from bench.render.plugins.scheimpflug import ScheimpflugSensor

    overrides = {k: v for k, v in overrides.items() if v is not None}
    _check_render_params(source, overrides)
    if source.kind == "xml":
        defaults = xml_defaults(source.path)
        _check_overrides(source, overrides, defaults)
        _check_render_params(source, {**defaults, **overrides})
        params = {**defaults, **{k: str(v) for k, v in overrides.items()}}
        try:
            # optimize=False keeps every shape (and its id) separate: Mitsuba would otherwise merge
            # meshes that share a material, and scans move shapes by id.
            scene = mi.load_file(
                str(source.path), optimize=False, **{k: str(v) for k, v in overrides.items()}
            )
        except Exception as exc:
            raise SceneError(one_line(str(exc))) from None
    elif source.kind == "python":
        module = load_module(source.path)
        defaults = getattr(module, "DEFAULTS", {})
        _check_overrides(source, overrides, defaults)
        params = {**defaults, **overrides}
        try:
            scene = mi.load_dict(module.scene(**overrides))
        except Exception as exc:
            raise SceneError(f"{source.path}: {one_line(str(exc))}") from None
    else:
        raise SceneError(f"{source.path}: an analytic scene has no Mitsuba form")
    params.setdefault("spp", scene.sensors()[0].sampler().sample_count())
    params.setdefault("seed", 0)
    sensors = [s for s in scene.sensors() if isinstance(s, ScheimpflugSensor)]
    if not sensors:
        raise SceneError(f"{source.path}: the scene needs a 'scheimpflug' sensor")
    lasers = [e.geometry() for e in scene.emitters() if isinstance(e, LaserSheet)]
    if not lasers:
        raise SceneError(f"{source.path}: the scene needs at least one 'laser_sheet' emitter")
    integrator = scene.integrator()
    return LoadedScene(
        source=source,
        scene=scene,
        params={k: _number(v) for k, v in params.items()},
        camera=sensors[0].camera_model(),
        electronics=dict(sensors[0].electronics),
        lasers=lasers,
        max_depth=int(getattr(integrator, "max_depth", 1)),
    )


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


def scene_defaults(source: SceneSource) -> dict[str, Any]:
    """The parameters a scene declares, with their default values typed (int, float, bool, str).

    XML: the ``<default>`` entries; Python: ``DEFAULTS``; analytic: the keyword defaults of the
    module's ``render`` (``seed`` excluded: it is passed on its own).
    """
    if source.kind == "xml":
        return {k: _number(v) for k, v in xml_defaults(source.path).items()}
    module = load_module(source.path)
    if source.kind == "python":
        return dict(getattr(module, "DEFAULTS", {}))
    import inspect

    signature = inspect.signature(module.render)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if name != "seed" and p.default is not inspect.Parameter.empty
    }


def _typed(source: SceneSource, key: str, value: Any, default: Any) -> Any:
    """``value`` as the type of ``default``; a TOML/--set value that cannot be that type is an error."""

    def bad(why: str):
        return SceneError(f"{source.path}: parameter '{key}' {why}, got {value!r}")

    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in ("true", "1", "yes", "on"):
            return True
        if text in ("false", "0", "no", "off"):
            return False
        raise bad("must be true or false")
    if isinstance(default, int):
        if isinstance(value, bool) or isinstance(value, float) and not value.is_integer():
            raise bad("must be an integer")
        try:
            return int(value) if not isinstance(value, str) else int(value.strip())
        except ValueError:
            raise bad("must be an integer") from None
    if isinstance(default, float):
        if isinstance(value, bool):
            raise bad("must be a number")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise bad("must be a number") from None
        if number != number or number in (float("inf"), float("-inf")):
            raise bad("must be a finite number")
        return number
    if isinstance(value, bool | int | float | str):
        return str(value) if isinstance(default, str) else value
    raise bad("must be a number, a boolean or a string")


def typed_overrides(source: SceneSource, overrides: dict[str, Any]) -> dict[str, Any]:
    """Check parameter overrides against the scene's declared parameters and type each value
    from its default; SceneError (one line listing the scene's parameters) otherwise."""
    defaults = scene_defaults(source)
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise SceneError(
            f"{source.path}: unknown scene parameter(s) {', '.join(unknown)}; "
            f"the scene declares: {', '.join(sorted(defaults)) or '(none)'}"
        )
    return {k: _typed(source, k, v, defaults[k]) for k, v in overrides.items()}


def parse_overrides(source: SceneSource, pairs: list[str]) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` (as given to ``--set``) into typed overrides for ``source``.

    Each value takes the type of the scene's default for that key. SceneError (one line) on a
    pair without ``=``, an unknown key (the message lists the scene's parameters) or a bad value.
    """
    raw: dict[str, str] = {}
    for pair in pairs:
        key, sep, value = str(pair).partition("=")
        if not sep or not key.strip():
            raise SceneError(f"{source.path}: expected KEY=VALUE, got {pair!r}")
        raw[key.strip()] = value.strip()
    return typed_overrides(source, raw)
