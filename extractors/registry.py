"""Extractor registry: every extractor, built-in or third-party, is an entry point.

Group ``laserbench.extractors``. Our own ``pyproject.toml`` registers the built-ins in the same
table a plugin package uses, e.g. ``cog = "extractors.cog:CentreOfGravity"``. An entry point may
resolve to an :class:`~extractors.base.Extractor` subclass (instantiated), an instance, or a plain
``f(image) -> rows`` function (wrapped in :class:`~extractors.base.FunctionExtractor`).

Listing (:func:`available`, :func:`is_trusted`, :func:`resolve_list`) never imports plugin code;
only :func:`load` and :func:`describe_all` do. :func:`load` works from a fresh interpreter given
only the name, which is how the isolated runner loads untrusted plugins in a child process.

Everywhere a name is accepted, so is an *extractor spec* (:func:`parse_spec`):

``cog[half_width=3,policy=nearest]``
    An installed extractor with parameters bound; it is its own extractor, named as written
    (rows, scores, caches). Values are typed from the parameter's default.
``path/to/file.py:function``
    An ad-hoc plugin: a plain ``f(image) -> rows`` function (or an Extractor class) in a Python
    file, no packaging needed. Never trusted: it runs isolated like a third-party plugin.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import importlib.util
import inspect
import math
import re
import sys
import warnings
from pathlib import Path
from typing import Any

from bench.errors import UserInputError
from extractors.base import Extractor, ExtractorInputError, FunctionExtractor

GROUP = "laserbench.extractors"
#: Distribution that ships the built-ins.
BUILTIN_DIST = "laserbench"
BUILTIN_PREFIX = "extractors."


class UnknownExtractorError(UserInputError):
    """No installed extractor has this name."""


class BrokenExtractorError(RuntimeError):
    """An installed extractor failed to import or does not satisfy the contract."""


@dataclasses.dataclass(frozen=True)
class EntryPointInfo:
    """One registered extractor, as declared (nothing imported).

    Attributes
    ----------
    name : str
        Registry name (the entry point's name).
    value : str
        ``"module:attr"`` target.
    dist : str
        Name of the distribution that declares it ("" if unknown).
    builtin : bool
        Shipped by laserbench itself (module under ``extractors.``); built-ins are trusted.
    """

    name: str
    value: str
    dist: str
    builtin: bool


def _entry_points() -> list[importlib.metadata.EntryPoint]:
    """Entry points of the group (separate so tests can substitute fake installations)."""
    return list(importlib.metadata.entry_points(group=GROUP))


def _dist_name(ep: importlib.metadata.EntryPoint, known: dict[str, str]) -> str:
    """Name of the distribution that declares ``ep`` ("" if unknown). ``known`` memoises names
    by metadata location: each read parses the distribution's METADATA file (~1 ms)."""
    dist = getattr(ep, "dist", None)
    if dist is None:
        return ""
    where = str(getattr(dist, "_path", id(dist)))
    if where not in known:
        known[where] = dist.metadata["Name"] or ""
    return known[where]


def _is_builtin(value: str, dist: str) -> bool:
    # Both conditions: a third-party package cannot claim trust by naming a module "extractors.x".
    normalized = dist.lower().replace("_", "-")
    return value.startswith(BUILTIN_PREFIX) and normalized in (BUILTIN_DIST, "")


#: What an entry-point name may look like: it is written in extractor specs, where ``[``, ``]``,
#: ``,``, ``=`` and ``:`` have meanings of their own.
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")


def _by_name() -> dict[str, importlib.metadata.EntryPoint]:
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in _entry_points():
        if not _NAME_RE.match(ep.name):
            # One bad plugin must not break the listing or every default run: skip it, say so.
            warnings.warn(
                f"extractor entry point {ep.name!r} ({ep.value}) is skipped: a name may hold only "
                "letters, digits and _ . + -",
                stacklevel=3,
            )
            continue
        if ep.name in found and found[ep.name].value != ep.value:
            warnings.warn(
                f"extractor {ep.name!r} is registered twice ({found[ep.name].value} and {ep.value}); "
                f"using {found[ep.name].value}",
                stacklevel=3,
            )
            continue
        found.setdefault(ep.name, ep)
    return found


def available() -> dict[str, EntryPointInfo]:
    """Installed extractors by name, sorted, without importing any of them."""
    out = {}
    known: dict[str, str] = {}
    for name, ep in sorted(_by_name().items()):
        dist = _dist_name(ep, known)
        out[name] = EntryPointInfo(name=name, value=ep.value, dist=dist, builtin=_is_builtin(ep.value, dist))
    return out


def builtin_names() -> list[str]:
    """Names of the bench's own extractors, sorted (what the built-in contract tests cover; a
    third-party plugin installed beside them is tested through the plugin contract only)."""
    return [name for name, info in available().items() if info.builtin]


def _unknown(name: str, installed: dict[str, Any]) -> UnknownExtractorError:
    names = ", ".join(sorted(installed)) or "(none)"
    return UnknownExtractorError(f"unknown extractor {name!r}; installed: {names}")


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _instantiate(obj: Any, name: str, value: str) -> Extractor:
    if inspect.isclass(obj):
        if not issubclass(obj, Extractor):
            raise BrokenExtractorError(
                f"extractor {name!r} ({value}) is a class but not an Extractor subclass"
            )
        try:
            ext = obj()
        except Exception as exc:
            raise BrokenExtractorError(
                f"extractor {name!r} ({value}) failed to instantiate: {_one_line(exc)}"
            ) from exc
    elif isinstance(obj, Extractor):
        ext = obj
    elif callable(obj):
        return FunctionExtractor(obj, name)
    else:
        raise BrokenExtractorError(
            f"extractor {name!r} ({value}) is a {type(obj).__name__}, not an Extractor or a function"
        )
    if ext.name != name:
        # The registry name is what runs and reports are keyed by.
        ext.name = name
    return ext


def load(name: str) -> Extractor:
    """Import and return the extractor registered as ``name``.

    Raises
    ------
    UnknownExtractorError
        No such name; the message lists the installed names.
    BrokenExtractorError
        The plugin's import (or instantiation) failed; one-line reason.
    """
    base, params = parse_spec(name)
    if is_file_spec(base):
        ext = _load_file(base, name)
    else:
        eps = _by_name()
        if base not in eps:
            raise _unknown(base, eps)
        ep = eps[base]
        try:
            obj = ep.load()
        except Exception as exc:
            raise BrokenExtractorError(
                f"extractor {base!r} ({ep.value}) failed to import: {_one_line(exc)}"
            ) from exc
        ext = _instantiate(obj, base, ep.value)
    if not params and base == name:
        return ext
    return BoundExtractor(ext, name, bind_params(ext, params, spec=name))


def is_trusted(name: str) -> bool:
    """True for built-ins (may run in-process); third-party plugins run isolated in a child process."""
    base, _ = parse_spec(name)
    if is_file_spec(base):
        return False  # ad-hoc code is never trusted
    info = available()
    if base not in info:
        raise _unknown(base, info)
    return info[base].builtin


def describe_all() -> list[dict[str, Any]]:
    """One dict per installed extractor for the ``laserbench extractors`` listing.

    Keys: ``name``, ``description``, ``reference``, ``builtin``, ``error`` (None, or the one-line
    reason a broken plugin could not be loaded; such a plugin also triggers a warning, never a crash),
    ``parameters`` (list of ``{name, default, type, doc}``; empty for a broken plugin).
    """
    rows = []
    for name, info in available().items():
        entry = {"name": name, "description": "", "reference": "", "builtin": info.builtin, "error": None}
        try:
            ext = load(name)
        except BrokenExtractorError as exc:
            warnings.warn(str(exc), stacklevel=2)
            entry["error"] = str(exc)
        else:
            entry["description"] = str(ext.description)
            entry["reference"] = str(ext.reference)
            entry["parameters"] = [
                {"name": p.name, "default": p.default, "type": _type_name(p.default), "doc": p.doc}
                for p in getattr(ext, "parameters", ())
            ]
        entry.setdefault("parameters", [])
        rows.append(entry)
    return rows


def check_spec(name: str, installed: dict[str, EntryPointInfo] | None = None) -> None:
    """Check one extractor spec as far as possible without running plugin code.

    The name must be installed (or the ad-hoc file exist); a built-in's parameters are bound
    now (names, types, values: :func:`bind_params`). A third-party plugin's parameters are
    checked when its isolated worker loads it (importing it here would run untrusted code).

    Raises
    ------
    UnknownExtractorError
        One line naming the spec: malformed, unknown name, unknown parameter or bad value.
    """
    info = available() if installed is None else installed
    base, params = parse_spec(name)
    if is_file_spec(base):
        _check_file_spec(base)
    elif base not in info:
        raise _unknown(base, info)
    elif params and info[base].builtin:
        try:
            load(name)  # trusted code: bind (and so check) the parameters now, not mid-run
        except BrokenExtractorError as exc:
            raise UnknownExtractorError(str(exc)) from None


def resolve_list(spec: str) -> list[str]:
    """Validate a comma-separated list of names (``"cog, gaussian"``); order kept, duplicates dropped.

    Raises
    ------
    UnknownExtractorError
        For the first unknown name (message lists the installed ones) or an empty list.
    """
    names = list(dict.fromkeys(split_specs(spec)))
    info = available()
    if not names:
        raise UnknownExtractorError(
            f"no extractor named in {spec!r}; installed: {', '.join(sorted(info)) or '(none)'}"
        )
    for name in names:
        check_spec(name, info)
    return names


# ------------------------------------------------------------------------- extractor specs

_SPEC = re.compile(r"^(?P<base>[^\[\]]+?)\s*(?:\[(?P<params>[^\[\]]*)\])?$")
_FILE_SPEC = re.compile(r"^(?P<path>.+\.py):(?P<func>[A-Za-z_]\w*)$")


def split_specs(text: str) -> list[str]:
    """Split a comma-separated list of specs; commas inside ``[...]`` belong to a spec."""
    out, depth, current = [], 0, []
    for ch in str(text):
        if ch == "," and depth == 0:
            out.append("".join(current).strip())
            current = []
            continue
        depth += ch == "["
        depth -= ch == "]"
        current.append(ch)
    out.append("".join(current).strip())
    return [part for part in out if part]


def parse_spec(text: str) -> tuple[str, dict[str, str]]:
    """Split an extractor spec into its base name and parameters.

    ``"cog"`` -> ``("cog", {})``; ``"cog[half_width=3, floor=0.01]"`` ->
    ``("cog", {"half_width": "3", "floor": "0.01"})``; ``"dir/f.py:func"`` -> ``("dir/f.py:func", {})``.
    Values stay text here: they are typed from the extractor's parameter defaults when it is
    loaded (:func:`bind_params`), because reading those defaults imports the plugin.

    Raises
    ------
    UnknownExtractorError
        Unbalanced brackets or a parameter without ``=`` (one line).
    """
    spec = str(text).strip()
    match = _SPEC.match(spec)
    if not match:
        raise UnknownExtractorError(
            f"extractor spec {spec!r} is malformed; write name or name[key=value,...]"
        )
    base, raw = match.group("base").strip(), match.group("params")
    params: dict[str, str] = {}
    for item in (raw or "").split(","):
        if not item.strip():
            continue
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UnknownExtractorError(f"extractor spec {spec!r}: {item.strip()!r} is not key=value")
        params[key.strip()] = value.strip()
    return base, params


def is_runnable(name: str, installed: dict | None = None) -> bool:
    """True when ``name`` (a name or spec) names an installed extractor or an existing ad-hoc file."""
    try:
        base, _ = parse_spec(name)
    except UnknownExtractorError:
        return False
    if is_file_spec(base):
        return Path(_FILE_SPEC.match(base).group("path")).is_file()
    return base in (available() if installed is None else installed)


def is_file_spec(base: str) -> bool:
    """True for an ad-hoc ``path/to/file.py:function`` plugin."""
    return _FILE_SPEC.match(base) is not None


def _check_file_spec(base: str) -> Path:
    path = Path(_FILE_SPEC.match(base).group("path"))
    if not path.is_file():
        raise UnknownExtractorError(f"ad-hoc extractor {base!r}: no such file {str(path)!r}")
    return path


#: At most this many files are hashed for one ad-hoc plugin (its own modules, not a library).
ADHOC_MAX_FILES = 256


def _library_roots() -> tuple[str, ...]:
    """Folders of installed code (stdlib, site-packages): an ad-hoc plugin's imports from there are
    libraries, keyed by their versions elsewhere, not hashed file by file."""
    import site
    import sysconfig

    roots = {sysconfig.get_paths().get(k) for k in ("stdlib", "platstdlib", "purelib", "platlib")}
    roots |= set(getattr(site, "getsitepackages", list)()) | {site.getusersitepackages()}
    return tuple(str(Path(r).resolve()) + "/" for r in roots if r)


def _module_file(name: str, search: list[str]) -> Path | None:
    """The source file of module ``name`` (``a.b.c``) found on ``search`` without importing
    anything (each package level is looked up in its parent's folder). None when not a source file."""
    from importlib.machinery import PathFinder

    path, found = search, None
    for part in name.split("."):
        found = PathFinder.find_spec(part, path)
        if found is None:
            return None
        path = list(found.submodule_search_locations or [])
        if not path and part != name.split(".")[-1]:
            return None  # a module, not a package, in the middle of a dotted name
    origin = getattr(found, "origin", None)
    return Path(origin) if origin and origin.endswith(".py") and Path(origin).is_file() else None


#: file -> ((mtime_ns, size), absolute module names it imports): a key is asked for per cell.
_imports_memo: dict[Path, tuple[tuple[int, int], frozenset]] = {}


def _absolute_imports(path: Path) -> frozenset:
    """Absolute module names a source file imports (``from x import y`` adds ``x`` and ``x.y``)."""
    import ast

    try:
        st = path.stat()
        stamp = (st.st_mtime_ns, st.st_size)
        memo = _imports_memo.get(path)
        if memo is not None and memo[0] == stamp:
            return memo[1]
        tree = ast.parse(path.read_bytes())
    except (OSError, SyntaxError, ValueError):
        return frozenset()  # the import will fail in the worker and say why
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)  # may be submodules
    _imports_memo[path] = (stamp, frozenset(names))
    return _imports_memo[path][1]


def adhoc_files(path: Path) -> list[Path]:
    """An ad-hoc plugin file and every module file it imports, transitively, that is not installed
    library code (the standard library, site-packages): sorted, the plugin first.

    Read from the source with ``ast`` (nothing is imported), resolved as the worker's import would:
    the plugin's folder, then ``sys.path`` (``PYTHONPATH`` included). So ``from helper import
    OFFSET`` beside the plugin (or on ``PYTHONPATH``) makes ``helper.py`` part of the key.
    """
    path = Path(path).resolve()
    libraries = _library_roots()
    search = [str(path.parent), *(p for p in sys.path if p)]
    todo, seen, files = [path], set(), []
    while todo and len(files) < ADHOC_MAX_FILES:
        current = todo.pop()
        if current in seen:
            continue
        seen.add(current)
        files.append(current)
        names = _absolute_imports(current)
        local = [str(current.parent), *search]
        for module in sorted(names):
            try:
                found = _module_file(module, local)
            except (ImportError, ValueError, OSError):
                continue
            if found is None:
                continue
            found = found.resolve()
            if not str(found).startswith(libraries):
                todo.append(found)
    return [path, *sorted(f for f in files if f != path)]


def file_spec_digest(base: str) -> str | None:
    """Hash of an ad-hoc plugin's file and of the local modules it imports (:func:`adhoc_files`),
    None if unreadable: an edited file, or an edited helper it imports, is a new extractor."""
    try:
        path = _check_file_spec(base)
        h = hashlib.sha256()
        for f in adhoc_files(path):
            h.update(str(f).encode() + b"\0" + hashlib.sha256(f.read_bytes()).digest())
        return h.hexdigest()
    except (UnknownExtractorError, OSError):
        return None


def _load_file(base: str, name: str) -> Extractor:
    """Import ``path.py`` as a module and wrap its ``function`` (or class / instance)."""
    match = _FILE_SPEC.match(base)
    path = _check_file_spec(base).resolve()
    module_name = "laserbench_adhoc_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    module = sys.modules.get(module_name)
    if module is None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        try:
            spec.loader.exec_module(module)
        except Exception as exc:
            raise BrokenExtractorError(
                f"ad-hoc extractor {base!r} failed to import: {_one_line(exc)}"
            ) from exc
        sys.modules[module_name] = module
    func = match.group("func")
    if not hasattr(module, func):
        raise BrokenExtractorError(f"ad-hoc extractor {base!r}: {path.name} defines no {func!r}")
    return _instantiate(getattr(module, func), name, base)


def _type_name(default: Any) -> str:
    if default is None:
        return "number or None"
    return type(default).__name__


def _typed(default: Any, text: str) -> Any:
    """``text`` typed like ``default`` (ValueError when it does not fit)."""
    low = text.strip().lower()
    if isinstance(default, bool):
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError("expected true or false")
    if isinstance(default, int):
        return int(text)
    if isinstance(default, float):
        return float(text)
    if default is None:
        if low == "none":
            return None
        try:
            return int(text)
        except ValueError:
            return float(text)
    return text.strip()


def parameter_listing(ext: Extractor) -> str:
    """``half_width=6 (int), threshold=None (number or None), ...`` for error messages."""
    params = getattr(ext, "parameters", ())
    return ", ".join(f"{p.name}={p.default!r} ({_type_name(p.default)})" for p in params) or "(none)"


def bind_params(ext: Extractor, raw: dict[str, str], *, spec: str) -> dict[str, Any]:
    """Type the text values of a spec from the extractor's parameter defaults and check them.

    Raises
    ------
    UnknownExtractorError
        An unknown parameter or a bad value: one line naming the spec and listing the
        extractor's parameters with their defaults and types.
    """
    declared = {p.name: p.default for p in getattr(ext, "parameters", ())}
    listing = f"{ext.name} takes: {parameter_listing(ext)}"
    typed = {}
    for key, text in raw.items():
        if key not in declared:
            raise UnknownExtractorError(f"extractor {spec!r}: unknown parameter {key!r}; {listing}")
        try:
            typed[key] = _typed(declared[key], text)
            if isinstance(typed[key], float) and not math.isfinite(typed[key]):
                raise ValueError("not a finite number")
        except ValueError:
            raise UnknownExtractorError(
                f"extractor {spec!r}: {key}={text!r} is not a valid {_type_name(declared[key])}; {listing}"
            ) from None
    check = getattr(ext, "check_params", None)
    if callable(check):
        try:
            check(ext.resolve_params(typed))
        except ExtractorInputError as exc:
            raise UnknownExtractorError(f"extractor {spec!r}: {exc}; {listing}") from None
    return typed


class BoundExtractor(Extractor):
    """An extractor with parameters bound by a spec; named as written (``cog[half_width=3]``)."""

    def __init__(self, base: Extractor, name: str, params: dict[str, Any]):
        self.base = base
        self.name = name
        self.bound = dict(params)
        self.description = f"{base.description} ({', '.join(f'{k}={v!r}' for k, v in params.items())})"
        self.reference = base.reference
        self.parameters = tuple(getattr(base, "parameters", ()))

    def extract(self, image, *, roi=None, saturation_level=None, **params):
        return self.base.extract(
            image, roi=roi, saturation_level=saturation_level, **{**self.bound, **params}
        )
