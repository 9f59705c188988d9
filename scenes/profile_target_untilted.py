"""Profile target seen by an ordinary (untilted) camera: the Scheimpflug condition switched off.

Exactly ``profile_target.py`` (same belt, prism, bump, laser, camera pose, f = 8 mm, F/4,
focus distance = the axial distance to the laser sheet, 384.5 mm) except that the sensor is not
tilted (``tilt = 0`` instead of 3.22°). The laser sheet, inclined to the lens plane, is then in
focus only where it crosses the optical axis; the belt line (below the axis in the image) and the
prism apex (above it) lie in front of / behind the focal plane and blur.

Measured finding (CPU ``llvm_ad_mono``, 64 spp noise-free laser radiance, measured with
``results/findings/measure_untilted.py``; scores from ``laserbench run`` at the default 16 spp,
seed 0):

* line width: the per-column RMS width of the laser radiance (second moment within ±12 px of
  the true row) on the belt is 1.28 px with the tilt and 1.40 px without (median; +9 %), and
  grows toward the image edges where the sheet leaves the depth of field (at the apex, 130 mm
  above the belt, 1.31 px vs 1.61 px). At F/4 the defocus blur (≈ 0.1 mm object-side circle
  at ±30 mm depth) is small against the 1.2 mm laser waist, so the broadening is modest.
* extraction error: the mean |error| of the symmetric estimators barely moves (cog, gaussian
  within ±0.01 px in the ``normal`` segment): a symmetric defocus blur of a line widens it but
  does not shift its centre. See ``results/findings/profile_target_untilted.md`` for the table.

The scene's contract: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``;
``tilt`` is still a parameter (default 0) so the two can be compared on the same code path.
"""

from __future__ import annotations

from pathlib import Path

from bench.scene import load_module

_BASE = load_module(Path(__file__).resolve().parent / "profile_target.py")

DEFAULTS = {**_BASE.DEFAULTS, "tilt": 0.0}


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(
            f"profile_target_untilted: unknown parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}"
        )
    return _BASE.scene(**{**DEFAULTS, **params})
