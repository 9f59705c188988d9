"""The regression cases: which scene windows are compared with goldens, at which spp and passes.

Each case names its scene, the film window rendered (through the film's crop window, so the
geometry is the full frame's), the passes of the golden and of a check, and the extractors of the
rows gate. Seeds of the goldens start at :data:`REFERENCE_SEED_BASE` / :data:`VARIANCE_SEED_BASE`;
a check's seeds are small, so the two never overlap.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

#: The checkout (scene files of the cases are relative to it).
ROOT = Path(__file__).resolve().parents[3]
#: AOV channels of a rendered pass, in order.
CHANNELS = ("laser", "ambient")
#: Golden passes use seeds from here on; test seeds are small, so the two never overlap.
REFERENCE_SEED_BASE = 1_000_000
VARIANCE_SEED_BASE = 2_000_000


@dataclasses.dataclass(frozen=True)
class RenderCase:
    """A Mitsuba scene window under regression.

    Attributes
    ----------
    name : str
        Golden file stem.
    scene_file : str
        Python scene (``DEFAULTS`` + ``scene(**params)``), relative to the repository root.
    window : (row0, row1, col0, col1)
        Half-open pixel window of the full film rendered through the film's crop window.
    params : dict
        Scene parameter overrides.
    test_spp, test_passes : int
        Samples per pixel of one test pass and the number of independent passes a check renders.
    variance_passes : int
        Passes at ``test_spp`` that measure the per-pass variance at golden generation.
    reference_spp, reference_passes : int
        The reference mean's passes.
    extractors : tuple of str
        Extractors of the rows gate.
    """

    name: str
    scene_file: str
    window: tuple[int, int, int, int]
    params: dict = dataclasses.field(default_factory=dict)
    test_spp: int = 16
    test_passes: int = 8
    variance_passes: int = 64
    reference_spp: int = 256
    reference_passes: int = 16
    extractors: tuple[str, ...] = ("cog", "gaussian")


@dataclasses.dataclass(frozen=True)
class AnalyticCase:
    """The analytic textbook frame under regression (sensor-noise ensemble).

    Attributes
    ----------
    name : str
    window : (row0, row1, col0, col1)
    test_passes : int
        Noise seeds a check draws.
    variance_passes : int
        Noise seeds of the golden ensemble.
    extractors : tuple of str
    """

    name: str
    window: tuple[int, int, int, int]
    test_passes: int = 16
    variance_passes: int = 128
    extractors: tuple[str, ...] = ("cog", "gaussian")


CASES: dict[str, RenderCase | AnalyticCase] = {
    # Belt, bump, prism and its clipped glint: rows 312..367 hold the whole line.
    "profile_target": RenderCase("profile_target", "scenes/profile_target.py", (312, 368, 0, 640)),
    # The glossy flank's glint and the matte flank, 400 columns around the wedge.
    "glossy_wedge": RenderCase("glossy_wedge", "tests/data/scenes/glossy_wedge.py", (336, 368, 120, 520)),
    # Apex plateau (row ~320) down to the belt (row 360) with the line's tails.
    "textbook_profile": AnalyticCase("textbook_profile", (306, 372, 0, 640)),
}
