"""The second fault campaign (issue 25) at the command line: an empty ``design`` folder, truth rows
outside the image, a full disk, degenerate frames in the extract report, names with Markdown.

In-process (``laserbench_inprocess``): each call is a message and an exit code.
"""

from __future__ import annotations

import errno
import os

import numpy as np

from tests.helpers.cli import assert_clean_failure, laserbench_inprocess
from tests.helpers.paths import ROOT

H, W = 48, 64


def line_frame(tmp_path, rows=None):
    """A (H, W) uint8 NPY frame with a Gaussian line at ``rows`` (default 20.3); returns its path."""
    rows = np.full(W, 20.3) if rows is None else rows
    r = np.arange(H)[:, None]
    frame = (20 + 200 * np.exp(-0.5 * ((r - rows[None, :]) / 1.5) ** 2)).astype(np.uint8)
    path = tmp_path / "frame.npy"
    np.save(path, frame)
    return path


def truth_csv(tmp_path, rows) -> os.PathLike:
    lines = ["col,row,height_mm,state,saturated"] + [f"{c},{r!r},0.0,valid,0" for c, r in enumerate(rows)]
    path = tmp_path / "truth.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_design_empty_folder_is_refused_and_writes_nothing(tmp_path):
    part = ROOT / "scenes" / "meshes" / os.listdir(ROOT / "scenes" / "meshes")[0]
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    rc, out, err = laserbench_inprocess("design", "", "--part", part, "--units", "mm", cwd=cwd)
    assert rc == 2
    assert_clean_failure(rc, out, err, "folder")
    assert list(cwd.iterdir()) == []


def test_truth_rows_outside_the_image_are_refused_naming_file_and_line(tmp_path):
    frame = line_frame(tmp_path)
    for bad in (1e300, -5.0, float(H)):
        rows = [20.3] * W
        rows[3] = bad
        truth = truth_csv(tmp_path, rows)
        rc, out, err = laserbench_inprocess(
            "extract", frame, "--truth", truth, "--extractors", "cog", "--out", tmp_path / "x", "--no-report"
        )
        assert rc == 2
        assert_clean_failure(rc, out, err, "truth.csv:5", "outside the image")
    assert not (tmp_path / "x").exists()


def test_full_disk_is_exit_2_naming_the_file(tmp_path, monkeypatch):
    def no_space(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    frame = line_frame(tmp_path)
    monkeypatch.setattr(os, "fsync", no_space)
    rc, out, err = laserbench_inprocess("extract", frame, "--extractors", "cog", "--out", tmp_path / "x")
    assert rc == 2
    assert_clean_failure(rc, out, err, "no space left", str(tmp_path / "x"))
    last = err.strip().splitlines()[-1]
    assert "cannot write " + str(tmp_path / "x") + os.sep in last  # the file itself, not just its folder
    assert not [p for p in (tmp_path / "x").rglob("*") if p.name.endswith(".tmp")]


def test_extract_report_of_a_constant_float_frame_near_minus_1e30(tmp_path):
    np.save(tmp_path / "c.npy", np.full((H, W), -1e30, np.float32))
    rc, out, err = laserbench_inprocess(
        "extract", tmp_path / "c.npy", "--extractors", "cog", "--out", tmp_path / "x"
    )
    assert "internal error" not in err and "Traceback" not in out + err
    assert (tmp_path / "x" / "report.html").is_file()
    assert list((tmp_path / "x" / "figures").glob("*.png"))


def test_extract_report_figure_of_a_one_column_frame_is_bounded(tmp_path):
    from PIL import Image

    np.save(tmp_path / "thin.npy", np.random.default_rng(0).integers(0, 255, (480, 2)).astype(np.uint8))
    rc, out, err = laserbench_inprocess("extract", tmp_path / "thin.npy", "--out", tmp_path / "x")
    assert "internal error" not in err
    for png in (tmp_path / "x" / "figures").glob("*.png"):
        with Image.open(png) as im:
            assert max(im.size) <= 2500, (png.name, im.size)


def test_names_with_markdown_are_shown_as_written(tmp_path):
    frame = line_frame(tmp_path)
    name = tmp_path / "[x](javascript:alert(1))`y`.npy"
    frame.rename(name)
    rc, out, err = laserbench_inprocess(
        "extract", name, "--extractors", "cog,gaussian", "--out", tmp_path / "x"
    )
    assert rc == 0, err
    md = (tmp_path / "x" / "report.md").read_text()
    page = (tmp_path / "x" / "report.html").read_text()
    assert "](javascript:" not in md
    assert "\\[x\\]" in md
    assert "<code>y</code>" not in page
    assert "[x](javascript:alert(1))`y`.npy" in out  # the console table shows it, not as rich markup


def test_render_message_says_nothing_untrue_on_a_cache_hit(tmp_path):
    env = {"LASERBENCH_CACHE": tmp_path / "cache"}
    first = laserbench_inprocess("render", "textbook_profile", "--out", tmp_path / "a", env=env)
    second = laserbench_inprocess("render", "textbook_profile", "--out", tmp_path / "b", env=env)
    assert first[0] == 0 and second[0] == 0, first[2] + second[2]
    assert "nan" not in first[2] and "render " in first[2]
    assert "nan" not in second[2] and "from the render cache" in second[2]


def test_a_scene_name_with_markdown_is_escaped_in_scores_md(tmp_path):
    from tests.helpers.paths import SCENES

    scene = tmp_path / "[x](javascript:alert(1)).py"
    scene.write_text((SCENES / "textbook_profile.py").read_text())
    rc, out, err = laserbench_inprocess(
        "run", scene, "--extractors", "cog", "--no-report", "--out", tmp_path / "o"
    )
    assert rc == 0, err
    texts = [p.read_text() for p in (tmp_path / "o").rglob("*.md")]
    assert texts and not any("](javascript:" in t for t in texts)
