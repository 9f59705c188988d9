"""Hostile (and two well-behaved) extractor plugins for ``tests/pipeline/isolation/test_runner.py``.

Each plugin is a real module so a spawned worker can import it by name. :func:`load` is the
loader injected into :class:`bench.pipeline.isolation.runner.ExtractorRunner` in place of the registry.
"""

from __future__ import annotations

import importlib

from extractors.base import Extractor, FunctionExtractor

#: plugin name -> (module, attribute); a function attribute is wrapped in FunctionExtractor.
PLUGINS = {
    "good": ("good", "CentroidExtractor"),
    "good_fn": ("good", "centroid_rows"),
    "segfault": ("segfault", "extract"),
    "abort": ("abort", "extract"),
    "exit3": ("exit3", "extract"),
    "spin": ("spin", "extract"),
    "hog": ("hog", "extract_50gb"),
    "hog_1g": ("hog", "extract_1gib"),
    "raises": ("raises", "extract"),
    "nan": ("nan", "extract"),
    "wrong_shape": ("wrong_shape", "extract"),
    "bad_lineresult": ("wrong_shape", "BadLineResultExtractor"),
    "returns_none": ("wrong_shape", "NoneExtractor"),
    "chatty": ("chatty", "extract"),
    "crash_on_big": ("on_big", "crash_on_big"),
    "spin_on_big": ("on_big", "spin_on_big"),
}

#: Wide frames (W > BIG_WIDTH) trigger the *_on_big plugins; the runner's probe frame is 32 wide.
BIG_WIDTH = 64


def load(name: str) -> Extractor:
    """Load fixture plugin ``name`` (raises ValueError for unknown names)."""
    if name not in PLUGINS:
        raise ValueError(f"unknown fixture plugin {name!r}")
    module_name, attr = PLUGINS[name]
    obj = getattr(importlib.import_module(f"{__name__}.{module_name}"), attr)
    if isinstance(obj, type):
        return obj()
    return FunctionExtractor(obj, name)


def trust_good_only(name: str) -> bool:
    """Trust function: only ``good`` counts as a built-in."""
    return name == "good"


def trust_none(name: str) -> bool:
    return False
