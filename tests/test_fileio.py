"""Tests of bench.fileio: exact round-trips and atomic writes."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

from bench import fileio


def listing(path) -> list[str]:
    return sorted(os.listdir(path))


def test_png8_round_trip(tmp_path):
    img = np.random.default_rng(0).integers(0, 256, size=(37, 53), dtype=np.uint8)
    fileio.write_png(tmp_path / "a.png", img)
    back = fileio.read_png(tmp_path / "a.png")
    assert back.dtype == np.uint8
    np.testing.assert_array_equal(back, img)
    assert listing(tmp_path) == ["a.png"]


def test_png16_round_trip_is_true_16_bit(tmp_path):
    img = np.random.default_rng(1).integers(0, 65536, size=(29, 41), dtype=np.uint16)
    img[0, 0], img[0, 1] = 0, 65535
    fileio.write_png(tmp_path / "b.png", img)
    back = fileio.read_png(tmp_path / "b.png")
    assert back.dtype == np.uint16
    np.testing.assert_array_equal(back, img)
    from PIL import Image

    with Image.open(tmp_path / "b.png") as im:
        assert im.mode.startswith("I;16")


def test_exr_round_trip_bit_exact_with_nan(tmp_path):
    rng = np.random.default_rng(2)
    laser = rng.standard_normal((24, 31)).astype(np.float32) * 1e-7
    ambient = rng.random((24, 31)).astype(np.float32)
    laser[3, 4] = np.nan
    laser[5, 6] = np.inf
    laser[7, 8] = np.float32(1e-42)  # denormal
    channels = {"laser": laser, "ambient": ambient, "R": ambient[::-1].copy()}
    fileio.write_exr(tmp_path / "r.exr", channels)
    back = fileio.read_exr(tmp_path / "r.exr")
    assert set(back) == set(channels)
    for name, arr in channels.items():
        assert back[name].dtype == np.float32
        np.testing.assert_array_equal(back[name].view(np.uint32), arr.view(np.uint32))


def test_csv_json_text(tmp_path):
    fileio.write_csv_rows(
        tmp_path / "t.csv",
        ["a", "b", "c", "d"],
        [{"a": 1, "b": 0.1, "c": np.nan, "d": True}, (np.int64(2), np.float64(1 / 3), None, "x")],
    )
    with open(tmp_path / "t.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows == [["a", "b", "c", "d"], ["1", "0.1", "", "1"], ["2", repr(1 / 3), "", "x"]]
    assert float(rows[2][1]) == 1 / 3

    fileio.write_json(tmp_path / "m.json", {"x": np.float32(0.5), "n": np.nan, "arr": np.arange(3)})
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": 0.5, "n": None, "arr": [0, 1, 2]}

    fileio.write_text(tmp_path / "r.md", "héllo\n")
    assert (tmp_path / "r.md").read_text(encoding="utf-8") == "héllo\n"
    assert listing(tmp_path) == ["m.json", "r.md", "t.csv"]


def test_columns_are_written_as_the_rows_would_be(tmp_path):
    # The columnar writer against the cell-by-cell one on the same table: floats of both widths
    # (NaN, +-inf, -0.0, subnormal, huge, and either side of where repr changes notation: 1e-4
    # and 1e16), ints, bools; and the empty table.
    rng = np.random.default_rng(0)
    n = 500
    f64 = rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n)
    f64[n // 2 :] = rng.standard_normal(n - n // 2) * 100  # rows of positional digits only, too
    edges = [1e-4, 1e16, -1e-4, -1e16]
    f64[:7] = [np.nan, np.inf, -np.inf, -0.0, 5e-324, 1 / 3, 0.0]
    f64[7:11] = np.nextafter(edges, 0)  # just inside or outside each edge
    f64[11:15] = edges
    f32 = rng.standard_normal(n).astype(np.float32)
    f32[::7] = np.nan
    columns = {
        "a": f64,
        "b": f32,
        "n,1": rng.integers(-(2**62), 2**62, n),
        "u": rng.integers(0, 255, n).astype(np.uint8),
        "flag": rng.random(n) < 0.5,
    }
    rows = [[col[i].item() for col in columns.values()] for i in range(n)]
    assert fileio.csv_columns_text(columns) == fileio.csv_text(list(columns), rows)
    empty = {k: v[:0] for k, v in columns.items()}
    assert fileio.csv_columns_text(empty) == fileio.csv_text(list(columns), [])
    fileio.write_csv_columns(tmp_path / "c.csv", columns)
    assert (tmp_path / "c.csv").read_text() == fileio.csv_text(list(columns), rows)
    with pytest.raises(ValueError, match="length"):
        fileio.csv_columns_text({"a": f64, "b": f64[:3]})
    with pytest.raises(ValueError, match="dtype"):
        fileio.csv_columns_text({"z": np.array([1j])})


def test_text_columns_are_quoted_as_the_rows_would_be():
    # Cells that need the csv module's quoting (comma, quote, CR, LF) and ones that do not, in a
    # str column and an object column (None is an empty cell, as in the row writer).
    words = ["valid", "a,b", 'say "x"', "", "two\nlines", "cr\r", " space", "edge"]
    rng = np.random.default_rng(1)
    pick = rng.integers(0, len(words), 300)
    text = np.array(words)[pick]
    objects = np.array([None, *words], dtype=object)[pick]
    columns = {"col": np.arange(300), "state": text, "note": objects}
    rows = [[i, text[i], objects[i]] for i in range(300)]
    assert fileio.csv_columns_text(columns) == fileio.csv_text(list(columns), rows)


def test_written_files_get_normal_permissions(tmp_path):
    fileio.write_text(tmp_path / "p.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "p.txt").stat().st_mode & 0o777 == 0o666 & ~mask


@pytest.mark.parametrize(
    "call",
    [
        lambda p: fileio.write_png(p, np.zeros((4, 4), dtype=np.float32)),
        lambda p: fileio.write_png(p, np.zeros((4, 4, 3), dtype=np.uint8)),
        lambda p: fileio.write_exr(p, {"x": np.zeros((4, 4), dtype=np.float64)}),
        lambda p: fileio.write_exr(p, {"x": np.zeros((4, 4), np.float32), "y": np.zeros((4, 5), np.float32)}),
        lambda p: fileio.write_csv_rows(p, ["a"], [{"b": 1}]),
        lambda p: fileio.write_json(p, {"x": object()}),
    ],
)
def test_bad_input_leaves_target_and_dir_unchanged(tmp_path, call):
    target = tmp_path / "out.bin"
    target.write_bytes(b"old")
    with pytest.raises((ValueError, TypeError)):
        call(target)
    assert target.read_bytes() == b"old"
    assert listing(tmp_path) == ["out.bin"]


def test_failure_mid_write_removes_temp_file(tmp_path, monkeypatch):
    from PIL import Image

    target = tmp_path / "frame.png"
    fileio.write_png(target, np.full((4, 4), 7, dtype=np.uint8))
    before = target.read_bytes()
    seen = []

    def broken_save(self, fp, *args, **kwargs):
        seen.append(str(fp))
        with open(fp, "wb") as f:
            f.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(Image.Image, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        fileio.write_png(target, np.zeros((4, 4), dtype=np.uint8))
    assert seen and os.path.dirname(seen[0]) == str(tmp_path)  # the temp file was beside the target
    assert target.read_bytes() == before
    assert listing(tmp_path) == ["frame.png"]


def test_read_png_rejects_colour(tmp_path):
    from PIL import Image

    Image.fromarray(np.zeros((4, 4, 3), dtype=np.uint8)).save(tmp_path / "c.png")
    with pytest.raises(ValueError, match="grayscale"):
        fileio.read_png(tmp_path / "c.png")


# ------------------------------------------------------------------ second fault campaign (issue 25)


def test_read_bounded_refuses_devices_and_oversized_files(tmp_path):
    from bench import fileio

    with pytest.raises(fileio.InputFileError, match="not a regular file"):
        fileio.read_bounded("/dev/zero", 1024, "spec")
    sparse = tmp_path / "sparse"
    with open(sparse, "wb") as f:
        f.truncate(40 * 2**30)
    with pytest.raises(fileio.InputFileError, match="over the limit of 1024 bytes"):
        fileio.read_bounded(sparse, 1024, "spec")
    (tmp_path / "ok").write_bytes(b"abc")
    assert fileio.read_bounded(tmp_path / "ok", 3, "spec") == b"abc"


@pytest.mark.parametrize("ext", ["jpg", "bmp", "png"])
def test_colour_images_are_read_with_a_channel_choice(tmp_path, ext):
    from PIL import Image

    from bench import fileio

    rgb = np.zeros((48, 64, 3), np.uint8)
    rgb[20, :, 0] = 200
    rgb[..., 1] = 20
    Image.fromarray(rgb).save(tmp_path / f"c.{ext}", **({"quality": 95} if ext == "jpg" else {}))
    with pytest.raises(fileio.ImageReadError, match="colour image; choose .* --channel"):
        fileio.read_frames(tmp_path / f"c.{ext}")
    ((label, frame, bits),) = fileio.read_frames(tmp_path / f"c.{ext}", channel="R")
    assert label == f"c.{ext}[R]" and frame.shape == (48, 64) and bits == 8
    assert np.all(frame.argmax(axis=0) == 20)
    ((_, gray, _),) = fileio.read_frames(tmp_path / f"c.{ext}", channel="gray")
    assert gray.dtype == np.uint8 and abs(int(gray[20, 5]) - round(0.299 * 200 + 0.587 * 20)) <= 3


def test_palette_and_rgba_pngs_are_read(tmp_path):
    from PIL import Image

    from bench import fileio

    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[3] = (255, 0, 0)
    Image.fromarray(rgb).convert("RGBA").save(tmp_path / "a.png")
    Image.fromarray(rgb).quantize(4).save(tmp_path / "p.png")
    for name in ("a.png", "p.png"):
        ((_, frame, _),) = fileio.read_frames(tmp_path / name, channel="R")
        assert frame[3].min() == 255 and frame[0].max() == 0
    gray_palette = Image.fromarray(np.tile(np.arange(8, dtype=np.uint8), (8, 1))).convert("P")
    gray_palette.save(tmp_path / "g.png")
    ((_, frame, _),) = fileio.read_frames(tmp_path / "g.png")  # equal R, G, B: no choice needed
    assert frame.shape == (8, 8)


def test_a_pixel_count_limit_is_checked_from_the_header(tmp_path):
    from PIL import Image

    from bench import fileio

    Image.fromarray(np.zeros((300, 400), np.uint8)).save(tmp_path / "big.png")
    np.save(tmp_path / "big.npy", np.zeros((300, 400), np.uint8))
    import tifffile

    tifffile.imwrite(tmp_path / "big.tif", np.zeros((300, 400), np.uint8), tile=(64, 64))
    for name in ("big.png", "big.npy", "big.tif"):
        with pytest.raises(
            fileio.ImageReadError, match="400 x 300 = 120000 pixels per frame, over the limit of 1000"
        ):
            fileio.read_frames(tmp_path / name, max_pixels=1000)
        assert fileio.read_frames(tmp_path / name)[0][1].shape == (300, 400)
    assert fileio.MAX_PIXELS < 13000 * 13700  # the campaign's 173 KB PNG bomb is over the default


def test_bits_warns_about_pixels_above_the_full_scale(tmp_path):
    from PIL import Image

    from bench import fileio

    shifted = np.full((10, 10), 4000, np.uint16) << 4
    shifted[0, 0] = 100
    Image.fromarray(shifted).save(tmp_path / "s.png")
    with pytest.warns(UserWarning, match=r"s.png: 99 pixel\(s\) above 4095"):
        fileio.read_frames(tmp_path / "s.png", bits=12)


# --------------------------------------------------------------------------- disk full (issue 25.18)


def _no_space(*args, **kwargs):
    import errno

    raise OSError(errno.ENOSPC, "No space left on device")  # as a library raises it: no file name


def test_full_disk_png_names_the_file_and_leaves_nothing(tmp_path, monkeypatch):
    from PIL import Image

    monkeypatch.setattr(Image.Image, "save", _no_space)
    with pytest.raises(OSError) as info:
        fileio.write_png(tmp_path / "frame.png", np.zeros((4, 4), np.uint8))
    assert info.value.filename == str(tmp_path / "frame.png")
    assert info.value.errno == 28
    assert listing(tmp_path) == []


def test_full_disk_exr_runtime_error_is_an_oserror_naming_the_file(tmp_path, monkeypatch):
    import OpenEXR

    class Full:
        def __init__(self, *args):
            pass

        def write(self, path):  # OpenEXR's error for a failed write: a RuntimeError, no errno
            raise RuntimeError(f"Error writing to {path}: No space left on device")

    monkeypatch.setattr(OpenEXR, "File", Full)
    with pytest.raises(OSError) as info:
        fileio.write_exr(tmp_path / "radiance.exr", {"Y": np.zeros((4, 4), np.float32)})
    assert info.value.filename == str(tmp_path / "radiance.exr")
    assert info.value.errno == 28
    assert listing(tmp_path) == []


def test_full_disk_keeps_the_previous_file_whole(tmp_path, monkeypatch):
    fileio.write_text(tmp_path / "a.txt", "old\n")
    monkeypatch.setattr(os, "fsync", _no_space)
    with pytest.raises(OSError) as info:
        fileio.write_csv_rows(tmp_path / "a.txt", ["x"], [[1]])
    assert info.value.filename == str(tmp_path / "a.txt")
    assert (tmp_path / "a.txt").read_text() == "old\n"
    assert listing(tmp_path) == ["a.txt"]


def test_read_frames_refuses_nan_pixels_naming_the_file(tmp_path):
    a = np.zeros((4, 5), np.float32)
    a[1, 2] = np.nan
    a[2, 2] = np.inf
    np.save(tmp_path / "nan.npy", a)
    with pytest.raises(fileio.ImageReadError, match=r"nan\.npy: 2 pixel\(s\) are NaN or infinite"):
        fileio.read_frames(tmp_path / "nan.npy")
