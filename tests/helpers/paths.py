"""Where things are: the repository, its scenes, the tests' own data."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TESTS = ROOT / "tests"
SCENES = ROOT / "scenes"
DATA = TESTS / "data"
