"""Extractor specs: name[k=v] parameters and ad-hoc file.py:function plugins."""

from __future__ import annotations

import numpy as np
import pytest

from extractors import registry
from extractors.base import Extractor


def test_split_keeps_commas_inside_brackets():
    assert registry.split_specs("cog, gaussian[floor=0.01,half_width=4],x.py:f") == [
        "cog",
        "gaussian[floor=0.01,half_width=4]",
        "x.py:f",
    ]


def test_parse_spec():
    assert registry.parse_spec("cog") == ("cog", {})
    assert registry.parse_spec(" cog[half_width=3, policy=first] ") == (
        "cog",
        {"half_width": "3", "policy": "first"},
    )
    assert registry.parse_spec("dir/f.py:func") == ("dir/f.py:func", {})
    for bad in ("cog[half_width]", "cog[[x=1]]", "cog[x=1"):
        with pytest.raises(registry.UnknownExtractorError):
            registry.parse_spec(bad)


def _line_image():
    rows = np.arange(40, dtype=np.float64)[:, None]
    return np.rint(10 + 200 * np.exp(-0.5 * ((rows - 17.3) / 2.0) ** 2) * np.ones((1, 50))).astype(np.uint8)


def test_bound_parameters_are_typed_and_change_the_result():
    plain = registry.load("cog")
    narrow = registry.load("cog[half_width=1]")
    assert narrow.name == "cog[half_width=1]" and narrow.bound == {"half_width": 1}
    img = _line_image()
    a, b = plain.extract(img).rows, narrow.extract(img).rows
    assert np.isfinite(a).all() and np.isfinite(b).all()
    assert not np.allclose(a, b)


@pytest.mark.parametrize(
    "spec, words",
    [
        ("cog[nope=1]", ["nope", "half_width=6"]),
        ("cog[half_width=wide]", ["half_width", "int"]),
        ("cog[policy=middle]", ["policy", "brightest"]),
    ],
)
def test_bad_parameters_are_one_line_listing_the_parameters(spec, words):
    with pytest.raises(registry.UnknownExtractorError) as info:
        registry.resolve_list(spec)
    message = str(info.value)
    assert "\n" not in message and spec in message
    for w in words:
        assert w in message


def test_ad_hoc_file_plugin(tmp_path):
    path = tmp_path / "quick.py"
    path.write_text(
        "import numpy as np\n\ndef top(image):\n    return np.argmax(image, axis=0).astype(float)\n"
    )
    spec = f"{path}:top"
    assert registry.resolve_list(f"cog,{spec}") == ["cog", spec]
    assert not registry.is_trusted(spec)
    ext = registry.load(spec)
    assert isinstance(ext, Extractor) and ext.name == spec
    assert np.array_equal(ext.extract(_line_image()).rows, np.full(50, 17.0))
    digest = registry.file_spec_digest(spec)
    path.write_text(path.read_text() + "\n# edited\n")
    assert registry.file_spec_digest(spec) != digest


def test_ad_hoc_file_missing_or_function_missing(tmp_path):
    with pytest.raises(registry.UnknownExtractorError, match="no such file"):
        registry.resolve_list(f"{tmp_path / 'nope.py'}:f")
    path = tmp_path / "q.py"
    path.write_text("x = 1\n")
    with pytest.raises(registry.BrokenExtractorError, match="defines no 'f'"):
        registry.load(f"{path}:f")


def test_spec_names_make_plain_file_names():
    from bench import fileio

    assert "/" not in fileio.safe_filename("/tmp/x/quick.py:boom")
    assert "/" not in fileio.safe_filename("cog[half_width=3]")


def test_describe_all_lists_parameters():
    rows = {r["name"]: r for r in registry.describe_all()}
    params = {p["name"]: p for p in rows["cog"]["parameters"]}
    assert params["half_width"]["default"] == 6 and params["half_width"]["type"] == "int"
