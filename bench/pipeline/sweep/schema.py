"""The shape of a sweep spec, declared with msgspec, and one-line messages for what breaks it.

:class:`SpecDocument` says which keys a spec has and what each holds; :func:`convert` applies it
to the TOML document and turns msgspec's error into one line naming the key (and the axis of a
``[grid]``/``[zip]`` table). What a type cannot say (no repeated seed or axis value, a parameter
in one table only, equal ``[zip]`` lengths, installed extractors, values a scene accepts) is
checked by :mod:`bench.pipeline.sweep.spec` on the converted document.

Imported only when a spec is parsed, so only ``laserbench sweep`` pays for msgspec's import.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

import msgspec
from msgspec import Meta

#: A parameter value as TOML writes it.
Scalar = bool | int | float | str
#: A non-blank string (a scene name or an extractor spec).
Name = Annotated[str, Meta(pattern=r"\S")]
#: One ``[grid]``/``[zip]`` axis: its values, at least one.
Axis = Annotated[list[Scalar], Meta(min_length=1)]
#: A ``[grid]``/``[zip]`` table: parameter -> axis, at least one parameter when the table is written.
Axes = Annotated[dict[str, Axis], Meta(min_length=1)]


class SpecDocument(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    """A spec's TOML document, typed (keys in the order the error messages list them).

    ``grid`` and ``zip`` default to no axes and are only checked for emptiness when written;
    ``seeds`` defaults to one seed, 0.
    """

    scenes: Annotated[list[Name], Meta(min_length=1)]
    extractors: Annotated[list[Name], Meta(min_length=1)]
    seeds: Annotated[list[Annotated[int, Meta(ge=0)]], Meta(min_length=1)] = msgspec.field(
        default_factory=lambda: [0]
    )
    set: dict[str, Scalar] = msgspec.field(default_factory=dict)
    grid: Axes = msgspec.field(default_factory=dict)
    zip: Axes = msgspec.field(default_factory=dict)


#: Top-level keys a spec may have.
KEYS = SpecDocument.__struct_fields__

#: msgspec names the failing value by a path such as ``$.seeds[1]`` or ``$.grid[...][0]``.
_AT_RE = re.compile(r" - at `\$\.(\w+)(.*)`$")
_FIELD_RE = re.compile(r"(?:missing required|unknown) field `([^`]*)`")


def convert(doc: dict[str, Any]) -> SpecDocument:
    """``doc`` as a :class:`SpecDocument`; ValueError with one line naming the key otherwise."""
    try:
        return msgspec.convert(doc, SpecDocument)
    except msgspec.ValidationError as exc:
        raise ValueError(_message(doc, str(exc))) from None


def _message(doc: dict[str, Any], error: str) -> str:
    """The user's message for msgspec's ``error`` about ``doc``."""
    unknown = [k for k in doc if k not in KEYS]
    if unknown:
        return f"unknown key(s) {', '.join(unknown)}; a spec has: {', '.join(KEYS)}"
    at, field = _AT_RE.search(error), _FIELD_RE.search(error)
    key = at.group(1) if at else field.group(1) if field else None
    value = doc.get(key) if key else None
    if key in ("scenes", "extractors"):
        return f"'{key}' must be a non-empty list of strings, got {value!r}"
    if key == "seeds":
        return f"'seeds' must be a non-empty list of integers >= 0, got {value!r}"
    if key == "set":
        return "[set] must be a table of parameter = value (numbers, booleans or strings)"
    if key in ("grid", "zip"):
        return _axes_message(key, value)
    return error  # a shape the cases above do not know: msgspec's own words, still one line


def _axes_message(table: str, axes: Any) -> str:
    """What is wrong with a ``[grid]``/``[zip]`` table: msgspec's path does not name the axis,
    so each axis is checked against :data:`Axis` again to find the first bad one."""
    if not isinstance(axes, dict):
        return f"[{table}] must be a table of parameter = [values]"
    if not axes:
        return f"[{table}] is empty; give at least one parameter = [values]"
    for key, values in axes.items():
        try:
            msgspec.convert(values, Axis)
        except msgspec.ValidationError:
            if not isinstance(values, list):
                return f"{table}.{key} must be a list of values, got {values!r}"
            if not values:
                return f"{table}.{key} is an empty list"
            return f"{table}.{key} must hold numbers, booleans or strings, got {values!r}"
    return f"[{table}] must be a table of parameter = [values]"
