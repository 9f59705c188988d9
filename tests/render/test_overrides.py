"""Scene parameter overrides (--set): typing from the defaults, one-line errors, cache keys, meta."""

from __future__ import annotations

import pytest

from bench.pipeline.frames.frame import frame_key, produce_frame
from bench.render import scene
from tests.helpers.cli import assert_clean_failure, laserbench_inprocess


@pytest.fixture
def xml_source():
    return scene.resolve("profile_target")


def test_xml_values_are_typed_from_the_default(xml_source):
    got = scene.parse_overrides(xml_source, ["laser_power=0.005", "spp=4", "exposure_time_us=900.5"])
    assert got == {"laser_power": 0.005, "spp": 4, "exposure_time_us": 900.5}
    assert isinstance(got["spp"], int)


def test_python_values_are_typed_from_defaults():
    source = scene.resolve("scenes/profile_target.py")
    got = scene.parse_overrides(source, ["spp=8", "laser_power=1e-3", "tilt=3.5"])
    assert got == {"spp": 8, "laser_power": 0.001, "tilt": 3.5}
    with pytest.raises(scene.SceneError, match="expected an integer"):
        scene.parse_overrides(source, ["spp=8.5"])


def test_analytic_scene_takes_its_render_keywords():
    source = scene.resolve("textbook_profile")
    assert scene.parse_overrides(source, ["peak=200", "noise=false"]) == {"peak": 200.0, "noise": False}


@pytest.mark.parametrize("pair", ["nope=1", "laser_power", "=3"])
def test_unknown_or_malformed_key_lists_the_parameters(xml_source, pair):
    with pytest.raises(scene.SceneError) as info:
        scene.parse_overrides(xml_source, [pair])
    message = str(info.value)
    assert "\n" not in message
    assert "laser_power=0.01" in message and "spp=16" in message


def test_bad_value_names_the_key(xml_source):
    with pytest.raises(scene.SceneError, match="laser_power"):
        scene.parse_overrides(xml_source, ["laser_power=bright"])


def test_overrides_change_the_cache_key(xml_source):
    base = frame_key(xml_source, variant="llvm_ad_mono")
    assert frame_key(xml_source, variant="llvm_ad_mono", params={}) == base
    assert frame_key(xml_source, variant="llvm_ad_mono", params={"laser_power": 0.005}) != base


def test_analytic_frame_records_and_applies_overrides():
    source = scene.resolve("textbook_profile")
    plain = produce_frame(source, seed=1)
    dim = produce_frame(source, seed=1, params={"peak": 120.0})
    assert dim.meta["overrides"] == {"peak": 120.0}
    assert dim.frame.max(axis=0).mean() < plain.frame.max(axis=0).mean()
    assert frame_key(source, seed=1, params={"peak": 120.0}) != frame_key(source, seed=1)


def test_cli_set_unknown_key_is_one_line(tmp_path):
    rc, out, err = laserbench_inprocess(
        "render", "textbook_profile", "--set", "nope=1", "--out", tmp_path / "o"
    )
    assert_clean_failure(rc, out, err, "nope", "peak")


def test_cli_render_set_goes_into_meta(tmp_path):
    import json

    rc, _, err = laserbench_inprocess(
        "render", "textbook_profile", "--set", "peak=150", "--out", tmp_path / "o"
    )
    assert rc == 0, err
    meta = json.loads((tmp_path / "o" / "meta.json").read_text())
    assert meta["overrides"] == {"peak": 150.0}


def test_python_scene_exception_names_type_file_and_line(tmp_path):
    path = tmp_path / "bad_scene.py"
    path.write_text("DEFAULTS = {'spp': 4}\n\n\ndef scene(**p):\n    return 1 / 0\n")
    source = scene.resolve(path)
    with pytest.raises(scene.SceneError) as info:
        scene.load(source)
    message = str(info.value)
    assert "ZeroDivisionError" in message and f"{path}:5" in message and "\n" not in message


def test_scene_import_error_names_the_line(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text("x = 1\nraise RuntimeError('no belt')\n")
    with pytest.raises(scene.SceneError, match=r"RuntimeError: no belt \(at .*broken.py:2\)"):
        scene.load_module(path)


def test_debug_env_shows_the_scene_traceback(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text("x = 1\nraise RuntimeError('no belt')\n")
    rc, out, err = laserbench_inprocess("render", path, "--out", tmp_path / "o")
    assert_clean_failure(rc, out, err, "RuntimeError", "broken.py:2")
    rc, out, err = laserbench_inprocess(
        "render", path, "--out", tmp_path / "o", env={"LASERBENCH_DEBUG": "1"}
    )
    assert rc == 2 and "Traceback" in err and "no belt" in err
