"""docs/scenes.md's worked example, file by file, renders what the guide says; honest parameters."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest

from tests.helpers.paths import ROOT

DOC = ROOT / "docs" / "scenes.md"


def _example_files() -> dict[str, str]:
    text = DOC.read_text()
    return dict(re.findall(r"<!-- file: ([\w.]+) -->\n```\w*\n(.*?)```", text, flags=re.S))


def test_the_guide_documents_every_plugin_parameter():
    """Every property a bench plugin reads appears in the guide's tables."""
    text = DOC.read_text()
    plugins = (ROOT / "bench" / "render" / "plugins").glob("*.py")
    names = set()
    for path in plugins:
        names |= set(re.findall(r'props\.get\("(\w+)"', path.read_text()))
        names |= set(re.findall(r'_(?:positive|number)\(props, "(\w+)"', path.read_text()))
        # The integrators' declared properties (bench.render.plugins.integrator.Property).
        names |= set(re.findall(r'Property\("(\w+)"', path.read_text()))
        # The sensor's bench-only properties: the ELECTRONICS table, name -> (type, default).
        names |= set(re.findall(r'^    "(\w+)": \((?:float|int|bool),', path.read_text(), flags=re.M))
    assert {"exposure_time_us", "auto_exposure", "scan_step_mm", "waist", "max_depth", "sigma_t"} <= names
    missing = sorted(n for n in names if f"`{n}`" not in text)
    assert not missing, missing


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """A folder holding the guide's files, with the part its ``make_part.py`` writes (run once,
    as a user runs it: a separate ``python make_part.py`` in that folder)."""
    folder = tmp_path_factory.mktemp("worked_example")
    for name, body in _example_files().items():
        (folder / name).write_text(body)
    subprocess.run([sys.executable, str(folder / "make_part.py")], check=True, cwd=folder)
    return folder


def test_worked_example_renders_both_forms(variant, example):
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene

    files = _example_files()
    assert set(files) == {"make_part.py", "bracket.py", "bracket.xml"}
    truths = {}
    for name in ("bracket.py", "bracket.xml"):
        frame = produce_frame(scene.resolve(example / name), spp=4)
        t = frame.truth
        heights = t.height_mm[t.state == "valid"]
        # The guide: the base is 0.25 in = 6.35 mm thick, the web 1.0 in = 25.4 mm high.
        assert np.sum(np.abs(heights - 6.35) < 1e-3) > 10, name
        assert np.sum(np.abs(heights - 25.4) < 1e-3) > 3, name
        assert frame.meta["exposure"]["mode"] == "auto"
        truths[name] = {int(c): r for c, r, s in zip(t.cols, t.rows, t.state, strict=True) if s == "valid"}
    a, b = truths["bracket.py"], truths["bracket.xml"]
    common = sorted(set(a) & set(b))
    assert len(common) > 300 and np.median([abs(a[c] - b[c]) for c in common]) < 0.01


def test_a_recorded_parameter_the_sensor_does_not_use_warns(variant, example, tmp_path):
    """DEFAULTS records speckle 0.2, the sensor is built with 0.1: a warning, meta.json says 0.1."""
    from bench.pipeline.frames.frame import produce_frame
    from bench.render import scene
    from bench.render.param_check import ParamWarning

    body = _example_files()["bracket.py"]
    honest = tmp_path / "honest.py"
    honest.write_text(body)
    liar = tmp_path / "liar.py"
    liar.write_text(
        body.replace('"speckle_contrast": 0.1', '"speckle_contrast": 0.2').replace(
            "params=p", 'params={**p, "speckle_contrast": 0.1}'
        )
    )
    assert liar.read_text() != body
    for made in example.iterdir():  # the part make_part.py wrote (the scenes read it from beside them)
        if made.is_file() and made.suffix not in (".py", ".xml"):  # not __pycache__/
            shutil.copy2(made, tmp_path / made.name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frame = produce_frame(scene.resolve(liar), spp=2)
    hits = [w for w in caught if issubclass(w.category, ParamWarning)]
    assert (
        len(hits) == 1
        and "speckle_contrast=0.2" in str(hits[0].message)
        and "renders 0.1" in str(hits[0].message)
    )
    assert frame.meta["params"]["speckle_contrast"] == 0.2
    assert frame.meta["rendered"]["speckle_contrast"] == pytest.approx(0.1)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        produce_frame(scene.resolve(honest), spp=2)
    assert not [w for w in caught if issubclass(w.category, ParamWarning)]
