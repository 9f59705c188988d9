"""Registry: entry points, unknown names, broken plugins, function plugins, trust."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from extractors import registry
from extractors.base import Extractor, FunctionExtractor

BUILTIN_NAMES = {
    "max", "cog", "gaussian", "parabola", "blais_rioux", "fir_peak", "steger", "robust", "plateau_center",
}  # fmt: skip


@pytest.fixture
def fake_dist(tmp_path, monkeypatch):
    """A fake installed distribution with a good function plugin, a good class plugin and a broken one."""
    (tmp_path / "fake_lb_plugins.py").write_text(
        textwrap.dedent(
            '''
            import numpy as np
            from extractors.base import Extractor, LineResult

            def top_row(image):
                """Row of the column maximum."""
                return np.asarray(image).argmax(axis=0).astype(float)

            class Half(Extractor):
                name = "half"
                description = "half the image height"
                reference = "none"

                def extract(self, image, *, roi=None, saturation_level=None, **params):
                    self.resolve_params(params)
                    return LineResult.from_rows(np.full(image.shape[1], image.shape[0] / 2))

            INSTANCE = Half()
            NOT_AN_EXTRACTOR = 42
            '''
        )
    )
    (tmp_path / "fake_lb_broken.py").write_text("raise ImportError('needs libfoo\\nsecond line')\n")
    info = tmp_path / "fake_lb_plugins-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-lb-plugins\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[laserbench.extractors]\n"
        "top_row = fake_lb_plugins:top_row\n"
        "half = fake_lb_plugins:Half\n"
        "half_instance = fake_lb_plugins:INSTANCE\n"
        "broken = fake_lb_broken:whatever\n"
        "number = fake_lb_plugins:NOT_AN_EXTRACTOR\n"
        "sneaky = extractors.cog:CentreOfGravity\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    for mod in ("fake_lb_plugins", "fake_lb_broken"):
        sys.modules.pop(mod, None)


def test_builtins_registered_through_entry_points():
    info = registry.available()
    assert BUILTIN_NAMES <= set(info)
    for name in BUILTIN_NAMES:
        assert info[name].builtin and info[name].dist == "laserbench"
        assert info[name].value.startswith("extractors.")
        assert registry.is_trusted(name)
        assert isinstance(registry.load(name), Extractor)


def test_unknown_name_lists_installed():
    with pytest.raises(registry.UnknownExtractorError) as err:
        registry.load("nope")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("unknown extractor 'nope'; installed: ")
    assert all(name in msg for name in BUILTIN_NAMES)
    assert isinstance(err.value, ValueError)
    with pytest.raises(registry.UnknownExtractorError, match="installed: .*cog"):
        registry.is_trusted("nope")


def test_resolve_list():
    assert registry.resolve_list(" cog,gaussian , cog,,steger") == ["cog", "gaussian", "steger"]
    with pytest.raises(registry.UnknownExtractorError, match="unknown extractor 'cgo'; installed: .*cog"):
        registry.resolve_list("cog,cgo")
    with pytest.raises(registry.UnknownExtractorError, match="no extractor named"):
        registry.resolve_list(" , ")


def test_function_class_and_instance_plugins(fake_dist):
    info = registry.available()
    assert not info["top_row"].builtin and info["top_row"].dist == "fake-lb-plugins"
    assert not registry.is_trusted("top_row")
    ext = registry.load("top_row")
    assert isinstance(ext, FunctionExtractor) and ext.name == "top_row"
    assert ext.description == "Row of the column maximum."
    image = np.zeros((10, 3))
    image[7, :] = 5
    np.testing.assert_array_equal(ext.extract(image).rows, [7.0, 7.0, 7.0])
    assert registry.load("half").extract(image).rows.tolist() == [5.0] * 3
    inst = registry.load("half_instance")
    assert inst.name == "half_instance"  # registry name wins


def test_third_party_cannot_claim_builtin_trust(fake_dist):
    assert registry.available()["sneaky"].builtin is False
    assert registry.is_trusted("sneaky") is False


def test_broken_plugin_is_one_line_error(fake_dist):
    with pytest.raises(registry.BrokenExtractorError) as err:
        registry.load("broken")
    msg = str(err.value)
    assert "\n" not in msg and "broken" in msg and "ImportError: needs libfoo second line" in msg
    with pytest.raises(registry.BrokenExtractorError, match="not an Extractor or a function"):
        registry.load("number")


def test_describe_all_warns_not_crashes(fake_dist):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = registry.describe_all()
    by_name = {r["name"]: r for r in rows}
    assert by_name["broken"]["error"] and "libfoo" in by_name["broken"]["error"]
    assert by_name["number"]["error"]
    assert by_name["cog"]["error"] is None and by_name["cog"]["builtin"] and by_name["cog"]["reference"]
    assert by_name["top_row"]["error"] is None and not by_name["top_row"]["builtin"]
    assert {"name", "description", "reference", "builtin", "error", "parameters"} == set(by_name["cog"])
    messages = [str(w.message) for w in caught]
    assert any("broken" in m and "libfoo" in m for m in messages)


def test_available_does_not_import_plugins(fake_dist):
    sys.modules.pop("fake_lb_plugins", None)
    registry.available()
    registry.is_trusted("top_row")
    registry.resolve_list("top_row,broken")
    assert "fake_lb_plugins" not in sys.modules and "fake_lb_broken" not in sys.modules


def test_monkeypatched_entry_points(monkeypatch):
    from importlib.metadata import EntryPoint

    fake = [EntryPoint("only", "extractors.cog:CentreOfGravity", registry.GROUP)]
    monkeypatch.setattr(registry, "_entry_points", lambda: fake)
    assert list(registry.available()) == ["only"]
    assert registry.load("only").name == "only"
    with pytest.raises(registry.UnknownExtractorError, match="installed: only$"):
        registry.load("cog")


def test_load_by_name_in_fresh_interpreter():
    """The isolated runner loads plugins by name in a spawned child: that must work from scratch."""
    code = (
        "import numpy as np\nfrom extractors import registry\n"
        "e = registry.load('gaussian')\n"
        "img = np.zeros((20, 4)); img[9:12] = [[1], [4], [1]]\n"
        "print(e.name, np.round(e.extract(img).rows, 6).tolist())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "gaussian [10.0, 10.0, 10.0, 10.0]"
