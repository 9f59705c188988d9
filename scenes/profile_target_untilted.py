"""Profile target seen by an ordinary (untilted) camera: the Scheimpflug condition switched off.

Exactly ``profile_target.py`` (same belt, prism, bump, laser, camera pose, f = 8 mm, F/4,
focus distance = the axial distance to the laser sheet, 384.5 mm) except that the sensor is not
tilted (``tilt = 0`` instead of 3.22°). The laser sheet, inclined to the lens plane, is then in
focus only where it crosses the optical axis; the belt line (below the axis in the image) and the
prism apex (above it) lie in front of / behind the focal plane and blur.

Measured finding (CPU ``llvm_ad_mono``; ``tools/findings/measure_untilted.py``; details in
``results/findings/profile_target_untilted.md``). The optical axis meets the sheet ~150 mm above
the belt, so the belt line lies 120 mm behind the focal plane:

* line width (RMS second moment of the 64-spp noise-free laser radiance within ±12 px of the
  true row): belt 1.621 px tilted vs 1.687 px untilted (+4 %, the same in every column), prism
  apex 1.772 vs 1.803 px. That is the predicted F/4 blur disc (0.63 mm object-side, 1.7 px on the
  sensor, +0.42 px RMS in quadrature); the 1.2 mm laser waist dominates. At F/1.4 the untilted
  belt line is 2.02 px wide (+25 %), the tilted one still 1.62 px.
* extraction error (default frame, ``bench.metrics.score``, ``normal`` segment, mean |error| tilted ->
  untilted): cog 0.056 -> 0.060 px, gaussian 0.077 -> 0.079, steger 0.071 -> 0.074, parabola
  0.208 -> 0.224, max 0.352 -> 0.425; biases stay below 0.01 px for the sub-pixel estimators (a
  symmetric blur widens the line without moving its centre).

The scene's contract: ``DEFAULTS`` and ``scene(**params) -> dict`` for ``mitsuba.load_dict``;
``tilt`` is still a parameter (default 0) so the two can be compared on the same code path.
``profile_target_untilted.xml`` is the same scene in Mitsuba XML, which
``laserbench run profile_target_untilted`` loads (a name resolves to the XML first); it shares
profile_target's meshes.
"""

from __future__ import annotations

from pathlib import Path

from bench.render.scene import load_module, merged_params

_BASE = load_module(Path(__file__).resolve().parent / "profile_target.py")

DEFAULTS = {**_BASE.DEFAULTS, "tilt": 0.0}


def scene(**params) -> dict:
    """The scene as a ``mitsuba.load_dict`` dictionary; ``params`` override ``DEFAULTS``."""
    merged_params("profile_target_untilted", DEFAULTS, params)
    return _BASE.scene(**{**DEFAULTS, **params})
