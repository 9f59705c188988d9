"""Second fault campaign (issue 25): a cache file replaced by a link to /dev/zero or a huge sparse
file is damage: a miss, discarded, without reading it."""

import os

import pytest

from bench.pipeline.frames import render_cache
from bench.pipeline.isolation import result_cache

KEY = "ab" * 32


@pytest.mark.parametrize("kind", ["devzero", "sparse"])
def test_a_manifest_that_is_a_device_or_huge_is_discarded(tmp_path, kind):
    entry = tmp_path / KEY
    entry.mkdir()
    manifest = entry / render_cache.MANIFEST_NAME
    if kind == "devzero":
        manifest.symlink_to("/dev/zero")
    else:
        with open(manifest, "wb") as f:
            f.truncate(40 * 2**30)  # sparse: 40 GB that takes no disk
    assert render_cache.load(KEY, root=tmp_path) is None
    assert not entry.exists()  # discarded: the next store writes it afresh


def test_a_result_entry_linked_to_dev_zero_is_a_miss(tmp_path):
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / f"{KEY}.npz").symlink_to("/dev/zero")
    assert result_cache.load(tmp_path, KEY) is None and result_cache.load_line(tmp_path, KEY) is None
    result_cache.store(tmp_path, KEY, "ok", [1.0, 2.0], 1.0)
    assert not os.path.islink(tmp_path / "results" / f"{KEY}.npz")
    assert result_cache.load(tmp_path, KEY)[0] == "ok"
