"""Second fault campaign (issue 25), model side: bad calibrations and unbounded truth files refused
with one line naming the file; the truth table's gap message names the stray column."""

import json

import numpy as np
import pytest

from bench.model import user_calibration as uc
from bench.model.truthtable import TruthTable


@pytest.mark.parametrize(
    "body, words",
    [
        ({"H": [[1, 2, 3], [2, 4, 6], [0, 0, 0]]}, "w = 0"),
        ({"H": [[1, 2, 3], [2, 4, 6], [0, 0, 1]]}, "singular"),
        ({"type": "polynomial", "coefficients": [0.1] * 1000}, "1000 coefficients"),
        ({"type": "polynomial", "coefficients": [0, 1e308]}, "1e\\+308"),
    ],
)
def test_bad_calibrations_are_refused_naming_the_file(tmp_path, body, words):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(body))
    with pytest.raises(uc.CalibrationFileError, match=words) as exc:
        uc.load_calibration(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)


def test_a_per_column_polynomial_must_match_the_image_width(tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps({"type": "polynomial", "coefficients": [[0, 1], [0, 1]]}))
    cal = uc.load_calibration(path)
    with pytest.raises(uc.CalibrationFileError, match="2 columns; the images are 640 wide"):
        uc.check_width(cal, 640, 480, where=str(path))
    uc.check_width(cal, 2, 480)


def test_a_homography_whose_horizon_crosses_the_image_is_refused():
    crossing = uc.Calibration(np.array([[1, 0, 0], [0, 1, 0], [0, 0.01, -1.0]]))
    with pytest.raises(uc.CalibrationFileError, match="w = 0 line crosses"):
        uc.check_width(crossing, 640, 480)
    uc.check_width(uc.Calibration.linear(320, 0.1, 240, 10), 640, 480)


@pytest.mark.parametrize("reader", [uc.load_calibration, TruthTable.read], ids=["calibration", "truth"])
def test_devices_are_refused_before_reading(reader):
    with pytest.raises(ValueError, match="/dev/zero: not a regular file"):
        reader("/dev/zero")


def test_a_stray_truth_column_is_named():
    n = 641
    with pytest.raises(ValueError, match="runs to column 99999") as exc:
        TruthTable(
            cols=np.r_[np.arange(640), 99999],
            rows=np.full(n, np.nan),
            height_mm=np.full(n, np.nan),
            state=np.array(["no_target"] * n),
            saturated=np.zeros(n, bool),
        )
    assert "99359" not in str(exc.value)
