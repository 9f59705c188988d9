"""Reading a results folder for the report: scene folders, their files, the rows ``run`` wrote.

A results folder written by ``laserbench run`` holds one folder per scene (``frame.png``,
``truth.csv``, ``calibration.json``, ``meta.json``, ``scores.csv``, ``scores.json``,
``rows.csv``) beside the optional ``scan/``, ``experiments/`` and ``perf/`` of other commands.
Nothing here runs an extractor or scores anything: every number comes from those files.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from bench import fileio
from bench.errors import UserInputError
from bench.metrics import score
from bench.model.calibration import Calibration
from bench.model.truthtable import TruthTable

__all__ = [
    "NOT_SCENES",
    "ColumnLine",
    "ReportError",
    "SceneResults",
    "find_scenes",
    "load_scene",
    "number",
    "read_columns",
    "read_csv",
    "read_json",
]

#: Folders of a results directory that are not scenes.
NOT_SCENES = frozenset({"figures", "scan", "experiments", "perf"})


class ReportError(UserInputError):
    """A results folder the report cannot be built from (one line)."""


@dataclasses.dataclass
class SceneResults:
    """One scene's files from a results folder.

    Attributes
    ----------
    name : str
        Scene name (the folder name).
    folder : Path
    image : (H, W) uint8 or uint16
        ``frame.png``, counts.
    truth : TruthTable
    calibration : Calibration
    meta : dict
        ``meta.json``.
    scores : list of dict
        ``scores.csv`` rows (:data:`bench.metrics.score.SCORE_COLUMNS`).
    provenance : dict
        ``scores.json`` without its rows ({} if absent).
    """

    name: str
    folder: Path
    image: np.ndarray
    truth: TruthTable
    calibration: Calibration
    meta: dict
    scores: list[dict]
    provenance: dict

    @property
    def full_scale(self) -> float:
        """ADC full scale, counts (from meta; else from the PNG's bit depth)."""
        fs = self.meta.get("full_scale")
        if isinstance(fs, int | float) and fs > 0:
            return float(fs)
        bits = self.meta.get("bits")
        return float(2 ** int(bits) - 1) if bits else float(np.iinfo(self.image.dtype).max)

    @property
    def extractors(self) -> list[str]:
        """Extractor names in the order of ``scores.csv``."""
        return list(dict.fromkeys(r["extractor"] for r in self.scores))


def find_scenes(results_dir: Path) -> list[Path]:
    """Scene folders of a results folder (those holding ``scores.csv``), sorted by name."""
    return sorted(
        p
        for p in Path(results_dir).iterdir()
        if p.is_dir() and p.name not in NOT_SCENES and (p / "scores.csv").is_file()
    )


def read_json(path: Path) -> Any:
    """A JSON file's content (ReportError naming the file when it is not valid JSON)."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path} is not valid JSON ({exc.msg})") from None


def read_csv(path: Path) -> list[dict[str, str]]:
    """A CSV table's rows as dicts of text."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(text: Any) -> float:
    """A CSV cell as float; NaN for '', None or text that is not a number."""
    try:
        return float(text) if text not in (None, "") else math.nan
    except (TypeError, ValueError):
        return math.nan


def load_scene(folder: Path) -> SceneResults:
    """Read one scene folder (ReportError naming the file when one is missing or unreadable)."""
    folder = Path(folder)
    needed = ("frame.png", "truth.csv", "calibration.json", "scores.csv")
    missing = [n for n in needed if not (folder / n).is_file()]
    if missing:
        raise ReportError(f"scene folder {folder} lacks {', '.join(missing)}")
    try:
        image = fileio.read_png(folder / "frame.png")
        truth = TruthTable.read(folder / "truth.csv")
        calibration = Calibration.from_json(read_json(folder / "calibration.json"))
        rows = score.read_scores(folder / "scores.csv")
    except (ValueError, KeyError, OSError) as exc:
        raise ReportError(f"{folder}: {exc}") from None
    if image.ndim != 2 or image.shape[1] != truth.width:
        raise ReportError(
            f"{folder}: frame.png is {image.shape[1]} columns wide, truth.csv has {truth.width}"
        )
    meta = read_json(folder / "meta.json") if (folder / "meta.json").is_file() else {}
    provenance = read_json(folder / "scores.json") if (folder / "scores.json").is_file() else {}
    if isinstance(provenance, dict):
        provenance = {k: v for k, v in provenance.items() if k != "rows"}
    else:
        provenance = {}
    return SceneResults(folder.name, folder, image, truth, calibration, meta, rows, provenance)


@dataclasses.dataclass(frozen=True)
class ColumnLine:
    """One extractor's line on one frame.

    Attributes
    ----------
    name : str
    status : str
        Runner status (``ok``, ``crashed``, ...), or ``no rows`` when rows.csv lacks the line.
    message : str
        One line when not ok.
    rows : (W,) float64 or None
        Extracted rows, NaN where no line; None unless ``status == "ok"``.
    """

    name: str
    status: str
    message: str
    rows: np.ndarray | None


def read_columns(scene: SceneResults) -> dict[str, ColumnLine]:
    """Every extractor's line on the scene's frame, as ``run`` wrote it (``rows.csv``), with its
    status from ``scores.csv`` and reason from ``scores.json``. The report never runs an extractor:
    an extractor without rows (not ok, or a results folder older than ``rows.csv``) has none.
    """
    from bench.metrics.rows import read_rows

    path = scene.folder / "rows.csv"
    try:
        found = read_rows(path, scene.truth.width) if path.is_file() else {}
    except (OSError, ValueError) as exc:
        raise ReportError(str(exc)) from None
    outcomes = scene.provenance.get("outcomes", {}) if isinstance(scene.provenance, dict) else {}
    out = {}
    for name in scene.extractors:
        status = next(r["status"] for r in scene.scores if r["extractor"] == name)
        message = str((outcomes.get(name) or {}).get("message", "")) if isinstance(outcomes, dict) else ""
        rows = found.get(name) if status == "ok" else None
        if status == "ok" and rows is None:
            status, message = "no rows", "rows.csv lacks this extractor (re-run `laserbench run`)"
        out[name] = ColumnLine(name, status, message, rows)
    return out
