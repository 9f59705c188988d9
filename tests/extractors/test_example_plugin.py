"""The example plugin package under examples/ works through the contract (imported by path)."""

from __future__ import annotations

import importlib.util
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from bench.model.line_frames import gaussian_line, phases
from extractors import registry
from extractors.base import Extractor, FunctionExtractor, LineResult

ROOT = Path(__file__).resolve().parents[2] / "examples" / "laserbench-example-plugin"


@pytest.fixture(scope="module")
def plugin():
    spec = importlib.util.spec_from_file_location(
        "laserbench_example_plugin", ROOT / "laserbench_example_plugin" / "__init__.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("laserbench_example_plugin", None)


def test_pyproject_registers_both_forms(plugin):
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    eps = meta["project"]["entry-points"][registry.GROUP]
    assert eps == {
        "half_max_midpoint": "laserbench_example_plugin:half_max_midpoint",
        "level_crossing": "laserbench_example_plugin:LevelCrossing",
    }
    for value in eps.values():
        assert hasattr(plugin, value.split(":")[1])


def test_function_plugin_through_function_extractor(plugin):
    ext = registry._instantiate(plugin.half_max_midpoint, "half_max_midpoint", "x:y")
    assert isinstance(ext, FunctionExtractor)
    centre = np.full(6, 20.0)
    image = gaussian_line(centre, 2.0, height=50)
    image[:, 5] = 0.0
    res = ext.extract(image)
    assert isinstance(res, LineResult)
    res.validate(6)
    np.testing.assert_allclose(res.rows[:5], 20.0)
    assert np.isnan(res.rows[5])


def test_class_plugin_contract(plugin):
    ext = registry._instantiate(plugin.LevelCrossing, "level_crossing", "x:y")
    assert isinstance(ext, Extractor) and not ext.trusted
    assert {p.name for p in ext.parameters} == {"level", "min_contrast"}
    centre = phases(11, 30.0)
    image = np.rint(gaussian_line(centre, 2.0, height=60, amplitude=200.0, background=10.0)).astype(np.uint8)
    res = ext.extract(image, roi=(10, 60))
    res.validate(image.shape[1])
    assert np.abs(res.rows - centre).max() < 0.1
    assert np.all(res.width > 3.0) and not res.saturated.any()
    with pytest.raises(ValueError, match="level"):
        ext.extract(image, level=2.0)
