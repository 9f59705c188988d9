"""``laserbench perf extractors`` on a frame of a chosen size and bit depth, with a JSON record."""

import json

from tests.helpers.cli import assert_clean_failure, laserbench_inprocess


def test_perf_extractors_on_a_small_12_bit_frame_writes_ms_and_floor_ratios(tmp_path):
    out = tmp_path / "x.json"
    rc, stdout, err = laserbench_inprocess(
        "perf", "extractors", "--width", "64", "--height", "48", "--bits", "12", "--json", out
    )
    assert rc == 0, err
    record = json.loads(out.read_text())
    assert {"cog", "gaussian"} <= set(record)
    for name, entry in record.items():
        assert set(entry) == {"ms", "x_floor"}, name
        assert entry["ms"] > 0 and entry["x_floor"] > 0, (name, entry)
    assert "64 x 48" in stdout + err


def test_perf_extractors_refuses_a_bit_depth_above_16(tmp_path):
    rc, out, err = laserbench_inprocess("perf", "extractors", "--bits", "17", "--json", tmp_path / "x.json")
    assert rc == 2 and "Traceback" not in out + err
    assert not (tmp_path / "x.json").exists()
    assert_clean_failure(rc, out, err, "--bits")
