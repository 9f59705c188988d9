"""The command line: bad input ends in one clear line, a non-zero exit and no partial output.

Message and exit-code tests run the CLI in-process (``laserbench_inprocess``, ~0.1 s each); a few
stay real subprocesses where the process is what is tested: a backend chosen at process start,
a full run that writes files, a crashing plugin's worker, the import-time SIGINT handler.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.helpers.cli import assert_clean_failure, laserbench, laserbench_inprocess
from tests.helpers.paths import ROOT

XML = (ROOT / "scenes" / "profile_target.xml").read_text()


def assert_no_outputs(folder: Path):
    names = {"frame.png", "radiance.exr", "truth.csv", "meta.json", "calibration.json"}
    assert not folder.exists() or not (names & {p.name for p in folder.iterdir()})


def broken_scene(tmp_path: Path, old: str, new: str) -> Path:
    assert old in XML
    path = tmp_path / "scene.xml"
    path.write_text(XML.replace(old, new).replace('value="meshes/', f'value="{ROOT}/scenes/meshes/'))
    return path


def test_missing_scene_file(tmp_path):
    rc, out, err = laserbench_inprocess("render", tmp_path / "nope.xml", "--out", tmp_path / "o")
    assert_clean_failure(rc, out, err, "not found", "nope.xml")
    assert_no_outputs(tmp_path / "o")


def test_unknown_scene_name_lists_the_available_ones(tmp_path):
    rc, out, err = laserbench_inprocess("render", "no_such_scene", "--out", tmp_path / "o")
    assert_clean_failure(rc, out, err, "profile_target", "textbook_profile")


def test_malformed_xml_keeps_line_and_column(tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text(
        '<scene version="3.0.0">\n  <shape type="ply">\n    <string name="filename" value="x.ply"\n</scene>\n'
    )
    rc, out, err = laserbench_inprocess("render", bad, "--out", tmp_path / "o")
    assert_clean_failure(rc, out, err, "line 4", "broken.xml")
    assert_no_outputs(tmp_path / "o")


@pytest.mark.parametrize(
    ("old", "new", "words"),
    [
        (
            '<float name="fan_angle" value="60"/>',
            '<float name="fan_angel" value="60"/>',
            ["fan_angel", "line"],
        ),
        ('<float name="fan_angle" value="60"/>', '<float name="fan_angle" value="sixty"/>', ["sixty"]),
        ('<float name="fan_angle" value="60"/>', '<float name="fan_angle" value="400"/>', ["fan_angle"]),
        ('<emitter type="laser_sheet">', '<emitter type="laser_sheets">', ["laser_sheets"]),
        ('<float name="pixel_pitch" value="6"/>', '<float name="pixel_pitch" value="-6"/>', ["pixel_pitch"]),
    ],
    ids=["misspelt-parameter", "not-a-number", "out-of-range", "unknown-plugin", "negative-pitch"],
)
def test_bad_plugin_parameters(tmp_path, old, new, words):
    rc, out, err = laserbench_inprocess("render", broken_scene(tmp_path, old, new), "--out", tmp_path / "o")
    assert_clean_failure(rc, out, err, *words)
    assert_no_outputs(tmp_path / "o")


@pytest.mark.parametrize("spp", ["0", "-3"])
def test_non_positive_spp(tmp_path, spp):
    rc, out, err = laserbench_inprocess("render", "profile_target", "--out", tmp_path / "o", "--spp", spp)
    assert_clean_failure(rc, out, err, "--spp")
    assert_no_outputs(tmp_path / "o")


def test_unwritable_output_directory(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    rc, out, err = laserbench_inprocess("render", "textbook_profile", "--out", blocker / "sub")
    assert_clean_failure(rc, out, err, "not writable", "a-file")
    assert blocker.read_text() == "not a folder"


def test_undeclared_scene_parameter_is_refused(tmp_path):
    """A name the scene does not declare with <default> is an error, not silently ignored."""
    from bench.render import scene

    with pytest.raises(scene.SceneError, match="declares"):
        scene.load(scene.resolve("profile_target"), exposure_us=3)


@pytest.mark.skipif(
    not Path("/lib/x86_64-linux-gnu/libLLVM-15.so.1").exists(), reason="needs Debian's libLLVM 15"
)
def test_old_llvm_gives_a_one_line_fix(tmp_path):
    """An LLVM < 16 aborts Dr.Jit; the probe in a child process turns that into one line."""
    rc, out, err = laserbench(
        "render",
        "profile_target",
        "--out",
        tmp_path / "o",
        # An empty render cache: a cached frame needs no backend, so it would not probe LLVM at all.
        env={
            "DRJIT_LIBLLVM_PATH": "/lib/x86_64-linux-gnu/libLLVM-15.so.1",
            "LASERBENCH_CACHE": str(tmp_path / "cache"),
        },
    )
    assert_clean_failure(rc, out, err, "libllvm19")
    assert_no_outputs(tmp_path / "o")


def test_unknown_variant(tmp_path):
    rc, out, err = laserbench_inprocess(
        "render", "profile_target", "--out", tmp_path / "o", "--variant", "llvm_ad_bogus"
    )
    assert_clean_failure(rc, out, err, "llvm_ad_bogus", "llvm_ad_mono")


def test_render_textbook_writes_every_file(tmp_path):
    rc, out, err = laserbench("render", "textbook_profile", "--out", tmp_path / "tb")
    assert rc == 0, err
    for name in ("frame.png", "radiance.exr", "truth.csv", "meta.json", "calibration.json"):
        assert (tmp_path / "tb" / name).is_file()
    assert not [p for p in (tmp_path / "tb").iterdir() if p.name.endswith(".tmp")]


def test_run_unknown_extractor_lists_installed(tmp_path):
    rc, out, err = laserbench_inprocess(
        "run", "textbook_profile", "--out", tmp_path / "r", "--extractors", "cog,nope"
    )
    assert_clean_failure(rc, out, err, "nope", "cog", "gaussian")


# ------------------------------------------------------------------ issue 15: run options and UX


def test_run_writes_rows_csv_and_prints_why_a_plugin_crashed(tmp_path):
    import csv

    plug = tmp_path / "quick.py"
    plug.write_text("import os\n\ndef boom(image):\n    os.abort()\n")
    out = tmp_path / "r"
    rc, stdout, err = laserbench(
        "run",
        "textbook_profile",
        "--extractors",
        f"cog,max,{plug}:boom",
        "--exclude",
        "max",
        "--timeout",
        "20",
        "--memory-limit",
        "1024",
        "--seed",
        "2",
        "--no-report",
        "--out",
        out,
    )
    assert rc == 0, err
    with open(out / "textbook_profile" / "rows.csv") as f:
        recs = list(csv.DictReader(f))
    assert list(recs[0]) == ["col", "extractor", "row", "width", "peak", "valid", "height_mm", "x_mm"]
    assert {r["extractor"] for r in recs} == {"cog"}  # max excluded, boom crashed (no lines)
    assert len(recs) == 640 and all(r["height_mm"] and r["x_mm"] for r in recs if r["valid"] == "1")
    assert "crashed" in stdout and "SIGABRT" in stdout
    meta = (out / "textbook_profile" / "meta.json").read_text()
    assert '"seed": 2' in meta


def test_calibrate_without_a_target_is_a_user_error(tmp_path):
    rc, out, err = laserbench_inprocess("calibrate", "profile_target", "--out", tmp_path / "c")
    assert rc == 2 and "Traceback" not in err and "internal error" not in err
    assert "CALIBRATION_TARGET" in err and len(err.strip().splitlines()) == 1


def test_extractors_listing_says_where_each_runs():
    rc, out, err = laserbench_inprocess("extractors")
    assert rc == 0, err
    assert "in-process" in out and "runs" in out


def test_run_timeout_must_be_positive(tmp_path):
    rc, out, err = laserbench_inprocess("run", "textbook_profile", "--timeout", "0", "--out", tmp_path / "r")
    assert_clean_failure(rc, out, err, "--timeout")


def test_interreflection_advice_names_the_parameter():
    from bench.cli.scan import max_depth_advice
    from bench.render import scene

    assert max_depth_advice(scene.resolve("ghost_corner"), 2) == "rerun with --set max_depth=2"
    advice = max_depth_advice(scene.resolve("profile_target"), 2)
    assert "max_depth to 2" in advice and "profile_target.xml" in advice


# ------------------------------------------------------------------ the CLI's own structure


@pytest.mark.parametrize(
    "args",
    [("render", "--bogus"), ("render", "no_such_scene", "--out", "OUT"), ("experiment", "nope")],
    ids=["usage-error", "user-error", "unknown-experiment"],
)
def test_inprocess_runs_give_what_the_script_gives(tmp_path, args):
    """The in-process runner behind most tests here prints and exits as the real process does."""
    args = [str(tmp_path / "o") if a == "OUT" else a for a in args]
    assert laserbench_inprocess(*args) == laserbench(*args)


def test_importing_the_cli_leaves_the_sigint_handler_alone():
    import subprocess
    import sys

    code = (
        "import signal, importlib, pkgutil\n"
        "h = signal.getsignal(signal.SIGINT)\n"
        "import bench.cli as c\n"
        "for m in pkgutil.iter_modules(c.__path__):\n"
        "    if m.name != '__main__': importlib.import_module('bench.cli.' + m.name)\n"
        "print(signal.getsignal(signal.SIGINT) is h)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert p.stdout.strip() == "True", p.stderr


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (("render", "profile_target", "--seed", "-1"), "--seed"),
        (("run", "textbook_profile", "--timeout", "nan"), "--timeout"),
        (("run", "textbook_profile", "--gross-px", "inf"), "--gross-px"),
        (("extract", "x.png", "--bits", "33"), "--bits"),
        (("experiment", "exposure", "textbook_profile", "--workers", "0"), "--workers"),
    ],
)
def test_numeric_ranges_are_one_line_usage_errors(tmp_path, args, option):
    rc, out, err = laserbench_inprocess(*args, "--out", tmp_path / "o")
    assert rc == 2
    assert_clean_failure(rc, out, err, option, "range")
    assert not (tmp_path / "o").exists()  # refused while parsing, before any work


def test_piped_extractor_listing_is_one_line_per_extractor():
    from extractors import registry

    rc, out, err = laserbench_inprocess("extractors")
    assert rc == 0, err
    first_words = [line.split()[0] for line in out.splitlines() if line.strip()]
    assert first_words == ["name", *sorted(registry.available())]


def test_experiment_chapter_refuses_an_unknown_option_as_a_usage_error():
    rc, out, err = laserbench_inprocess("experiment", "chapter", "--bogus")
    assert rc == 2
    assert_clean_failure(rc, out, err, "no such option: --bogus", "experiment chapter --help")
