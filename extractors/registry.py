"""Extractor registry: every extractor, built-in or third-party, is an entry point.

Group ``laserbench.extractors``. Our own ``pyproject.toml`` registers the built-ins in the same
table a plugin package uses, e.g. ``cog = "extractors.cog:CentreOfGravity"``. An entry point may
resolve to an :class:`~extractors.base.Extractor` subclass (instantiated), an instance, or a plain
``f(image) -> rows`` function (wrapped in :class:`~extractors.base.FunctionExtractor`).

Listing (:func:`available`, :func:`is_trusted`, :func:`resolve_list`) never imports plugin code;
only :func:`load` and :func:`describe_all` do. :func:`load` works from a fresh interpreter given
only the name, which is how the isolated runner loads untrusted plugins in a child process.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
import warnings
from typing import Any

from extractors.base import Extractor, FunctionExtractor

GROUP = "laserbench.extractors"
#: Distribution that ships the built-ins.
BUILTIN_DIST = "laserbench"
BUILTIN_PREFIX = "extractors."


class UnknownExtractorError(ValueError):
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


def _by_name() -> dict[str, importlib.metadata.EntryPoint]:
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in _entry_points():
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
    eps = _by_name()
    if name not in eps:
        raise _unknown(name, eps)
    ep = eps[name]
    try:
        obj = ep.load()
    except Exception as exc:
        raise BrokenExtractorError(
            f"extractor {name!r} ({ep.value}) failed to import: {_one_line(exc)}"
        ) from exc
    return _instantiate(obj, name, ep.value)


def is_trusted(name: str) -> bool:
    """True for built-ins (may run in-process); third-party plugins run isolated in a child process."""
    info = available()
    if name not in info:
        raise _unknown(name, info)
    return info[name].builtin


def describe_all() -> list[dict[str, Any]]:
    """One dict per installed extractor for the ``laserbench extractors`` listing.

    Keys: ``name``, ``description``, ``reference``, ``builtin``, ``error`` (None, or the one-line
    reason a broken plugin could not be loaded; such a plugin also triggers a warning, never a crash).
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
        rows.append(entry)
    return rows


def resolve_list(spec: str) -> list[str]:
    """Validate a comma-separated list of names (``"cog, gaussian"``); order kept, duplicates dropped.

    Raises
    ------
    UnknownExtractorError
        For the first unknown name (message lists the installed ones) or an empty list.
    """
    names = list(dict.fromkeys(part.strip() for part in str(spec).split(",") if part.strip()))
    info = available()
    if not names:
        raise UnknownExtractorError(
            f"no extractor named in {spec!r}; installed: {', '.join(sorted(info)) or '(none)'}"
        )
    for name in names:
        if name not in info:
            raise _unknown(name, info)
    return names


def _spec_value(text: str) -> Any:
    """A ``k=v`` value: int, float, true/false, else the text itself."""
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_spec(text: str) -> tuple[str, dict[str, Any]]:
    """``"cog[half_width=4,threshold=10]"`` -> ``("cog", {"half_width": 4, "threshold": 10})``.

    A bare name has no parameters. Values are typed as int, float or bool where they read as one.
    The name is not checked against the installed extractors (see :func:`resolve_list`).

    Raises
    ------
    UnknownExtractorError
        Malformed text: empty name, unbalanced brackets, an entry without ``=``, a repeated key.
    """
    spec = str(text).strip()
    name, bracket, rest = spec.partition("[")
    name = name.strip()
    if not name or "]" in name or (bracket and not rest.endswith("]")):
        raise UnknownExtractorError(f"malformed extractor spec {text!r}; expected name or name[k=v,...]")
    params: dict[str, Any] = {}
    body = rest[:-1].strip() if bracket else ""
    for entry in filter(None, (e.strip() for e in body.split(","))):
        key, sep, value = entry.partition("=")
        key = key.strip()
        if not sep or not key or "[" in entry or "]" in entry:
            raise UnknownExtractorError(f"malformed extractor spec {text!r}: {entry!r} is not k=v")
        if key in params:
            raise UnknownExtractorError(f"extractor spec {text!r} sets {key!r} twice")
        params[key] = _spec_value(value.strip())
    return name, params
