"""The one numpy -> JSON converter family, with its rules for what JSON cannot hold.

JSON has no NaN/inf, no tuples and no numpy types. Three uses need three answers for them, and one
walker serves all three (``to_json(obj, nonfinite=...)``):

==============  ==================  ===============  ====================================
mode            NaN / +-inf         tuples           used for
==============  ==================  ===============  ====================================
``"null"``      ``null`` (missing)  lists            result files (``write_json``): a
                                                     missing value reads as missing
``"reject"``    ValueError          lists            cache keys: a key must be exact, and
                                                     NaN != NaN would never hit
``"tag"``       ``{"__float__":     ``{"__tuple__":  the render cache's meta: decoded back
                "nan"}``            [...]}``         equal by :func:`from_tagged`
==============  ==================  ===============  ====================================

Always: numpy scalars become Python numbers, numpy arrays lists (``null``/``reject`` modes),
``os.PathLike`` a string, ``bool`` stays ``bool``. Mapping keys must be strings (``null`` mode
converts them with ``str``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

MODES = ("null", "reject", "tag")
TAGS = ("__tuple__", "__float__", "__dict__")


def to_json(obj: Any, *, nonfinite: str = "null", where: str = "value") -> Any:
    """A JSON-plain copy of ``obj`` under the rules of ``nonfinite`` (see the module table).

    ``where`` names the value in error messages (``cache_key: params['spp']``).
    """
    if nonfinite not in MODES:
        raise ValueError(f"to_json: nonfinite must be one of {MODES}, got {nonfinite!r}")
    if obj is None or isinstance(obj, str | bool):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        v = float(obj)
        if math.isfinite(v):
            return v
        if nonfinite == "null":
            return None
        if nonfinite == "tag":
            return {"__float__": repr(v)}
        raise ValueError(f"{where} is {v!r}; a cache key needs finite numbers")
    if isinstance(obj, np.ndarray) and nonfinite != "tag":
        return to_json(obj.tolist(), nonfinite=nonfinite, where=where)
    if isinstance(obj, Mapping):
        out = {}
        for k, v in obj.items():
            if not isinstance(k, str):
                if nonfinite != "null":
                    raise ValueError(f"{where} has a non-string key {k!r}")
                k = str(k)
            out[k] = to_json(v, nonfinite=nonfinite, where=f"{where}[{k!r}]")
        if nonfinite == "tag" and len(out) == 1 and next(iter(out)) in TAGS:
            return {"__dict__": out}  # a user dict that looks like a tag still decodes as a dict
        return out
    if isinstance(obj, tuple) and nonfinite == "tag":
        return {"__tuple__": [to_json(v, nonfinite="tag", where=f"{where}[{i}]") for i, v in enumerate(obj)]}
    if isinstance(obj, list | tuple):
        return [to_json(v, nonfinite=nonfinite, where=f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise (TypeError if nonfinite == "null" else ValueError)(
        f"{where} holds a {type(obj).__name__}, which has no JSON form"
    )


def from_tagged(obj: Any) -> Any:
    """Inverse of ``to_json(..., nonfinite="tag")``: tuples and non-finite floats come back."""
    if isinstance(obj, list):
        return [from_tagged(v) for v in obj]
    if isinstance(obj, dict):
        if len(obj) == 1:
            ((tag, value),) = obj.items()
            if tag == "__tuple__":
                return tuple(from_tagged(v) for v in value)
            if tag == "__float__":
                return float(value)
            if tag == "__dict__":
                return {k: from_tagged(v) for k, v in value.items()}
        return {k: from_tagged(v) for k, v in obj.items()}
    return obj
