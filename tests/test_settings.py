"""The leaves every layer shares: one user-error family, settings read at call time, one provenance."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from bench import settings
from bench.errors import UserInputError


def test_every_domain_error_is_a_user_input_error():
    """The CLI catches UserInputError once (one line, exit 2): each domain error must be one, and
    still a ValueError for callers that catch that."""
    from bench.fileio import ImageReadError
    from bench.model.user_calibration import CalibrationFileError
    from bench.pipeline.jobs.calibrate import CalibrationError
    from bench.pipeline.jobs.design import DesignError
    from bench.pipeline.sweep.engine import SweepError
    from bench.pipeline.sweep.spec import SweepSpecError
    from bench.render.scene import SceneError
    from bench.render.user_mesh import MeshError
    from extractors.base import ExtractorInputError
    from extractors.registry import UnknownExtractorError

    errors = (
        ImageReadError,
        CalibrationFileError,
        CalibrationError,
        DesignError,
        SweepError,
        SweepSpecError,
        SceneError,
        MeshError,
        ExtractorInputError,
        UnknownExtractorError,
    )
    assert [e.__name__ for e in errors if not issubclass(e, UserInputError)] == []
    assert all(issubclass(e, ValueError) for e in errors)


def test_settings_take_effect_on_the_next_call(tmp_path, monkeypatch):
    """Read at call time, never at import: a variable set after import is what the next call sees."""
    from bench.pipeline.frames import render_cache
    from bench.render import mitsuba_env, scene, scene_checks

    monkeypatch.setenv(settings.CACHE, str(tmp_path / "c"))
    monkeypatch.setenv(settings.SCENE_PATH, os.pathsep.join([str(tmp_path / "a"), str(tmp_path / "b")]))
    monkeypatch.setenv(settings.MAX_MESH_MB, "3")
    monkeypatch.setenv(settings.VARIANT, "scalar_mono")
    assert render_cache.cache_dir() == tmp_path / "c"
    assert scene.scene_search_path()[:2] == [tmp_path / "a", tmp_path / "b"]
    assert scene_checks.max_mesh_bytes() == 3 * 2**20
    assert mitsuba_env.default_variant() == "scalar_mono"
    monkeypatch.setenv(settings.MAX_MESH_MB, "-1")  # not a positive size: the built-in cap
    assert scene_checks.max_mesh_bytes() == scene_checks.MAX_MESH_BYTES
    monkeypatch.delenv(settings.CACHE)
    assert render_cache.cache_dir() != tmp_path / "c"


def test_a_bad_render_thread_count_is_a_user_error_naming_the_variable(monkeypatch):
    from bench.pipeline.sweep.cell import render_threads

    monkeypatch.setenv(settings.RENDER_THREADS, "0")
    with pytest.raises(UserInputError, match=f"{settings.RENDER_THREADS} must be a whole number >= 1"):
        render_threads()


def test_an_unknown_setting_name_is_refused():
    with pytest.raises(KeyError, match="LASERBENCH_NOPE"):
        settings.raw("LASERBENCH_NOPE")


def test_frames_record_the_same_versions_as_every_other_result():
    """The render cache's key holds the frame's versions: they must be provenance's, key for key."""
    from bench import provenance
    from bench.pipeline.frames import frame

    assert frame.versions() == provenance.versions()
    extra = provenance.versions("pyarrow")
    assert list(extra) == [*provenance.versions(), "pyarrow"]


def test_git_commit_names_this_checkout():
    from bench import provenance

    commit = provenance.git_commit()
    if not (Path(__file__).resolve().parents[1] / ".git").exists():
        pytest.skip("not a git checkout")
    assert commit is not None and len(commit) >= 7
