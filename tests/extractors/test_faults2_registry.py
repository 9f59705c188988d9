"""Second fault campaign (issue 25), registry side: ad-hoc plugins keyed by what they import,
bad parameter values refused at parse time, an entry-point name with brackets skipped."""

import importlib.metadata
import warnings

import pytest

from extractors import registry


def test_editing_a_helper_an_adhoc_plugin_imports_changes_its_key(tmp_path, monkeypatch):
    (tmp_path / "helper.py").write_text("OFFSET = 0.0\n")
    (tmp_path / "main.py").write_text(
        "import numpy as np\nfrom helper import OFFSET\n\ndef f(im):\n    return np.argmax(im, 0) + OFFSET\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    spec = f"{tmp_path / 'main.py'}:f"
    files = registry.adhoc_files(tmp_path / "main.py")
    assert files == [(tmp_path / "main.py").resolve(), (tmp_path / "helper.py").resolve()]  # numpy: a library
    before = registry.file_spec_digest(spec)
    (tmp_path / "helper.py").write_text("OFFSET = 0.25\n")
    assert registry.file_spec_digest(spec) != before


@pytest.mark.parametrize(
    "spec, words",
    [
        ("cog[threshold=-1]", "threshold"),
        ("cog[threshold=nan]", "threshold"),
        ("gaussian[floor=inf]", "floor"),
        ("cog[nosuch=1]", "unknown parameter 'nosuch'"),
    ],
)
def test_bad_parameter_values_are_refused_when_the_spec_is_checked(spec, words):
    with pytest.raises(registry.UnknownExtractorError, match=words):
        registry.check_spec(spec)
    with pytest.raises(registry.UnknownExtractorError):
        registry.resolve_list(spec)


def test_a_good_threshold_still_binds():
    registry.check_spec("cog[threshold=5]")


def test_an_entry_point_name_with_brackets_is_skipped_with_a_warning(monkeypatch):
    good = importlib.metadata.EntryPoint("cog", "extractors.cog:CentreOfGravity", registry.GROUP)
    bad = importlib.metadata.EntryPoint("evil[x]", "extractors.cog:CentreOfGravity", registry.GROUP)
    monkeypatch.setattr(registry, "_entry_points", lambda: [good, bad])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names = list(registry.available())
        rows = registry.describe_all()
        listed = registry.resolve_list("cog")
    assert listed == ["cog"]
    assert names == ["cog"] and [r["name"] for r in rows] == ["cog"]
    assert any("evil[x]" in str(w.message) for w in caught)
