"""How much laser light a scene's declared bounce depth leaves out: the direct-lighting skip, measured.

A ``laser_split`` scene declares ``max_depth`` (1 = direct lighting only). Whether that is a safe
skip is a property of the scene, not of the declaration: glossy or concave targets reflect the
line onto other surfaces. :func:`probe` renders the laser light that the second and later surface
interactions gather, up to :data:`PROBE_DEPTH` bounces (or to the declared depth when more is
declared), in one render (``laser_split``'s ``indirect_laser``): the interreflected laser light
alone, without the direct light or its Monte Carlo noise. In counts of a noise-free exposure,
smoothed over 3 x 3 pixels (the probe's own noise), it tells:

* a scene declaring direct lighting whether it leaves visible light out (a warning in scans);
* a scene declaring more bounces whether they add anything a pixel can record; if not, scans
  render it with direct lighting only (and in the laser band).

The result is cached as JSON beside the render cache, keyed like a frame.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from bench import fileio

#: Bounces of the reference render when a scene declares direct lighting only.
PROBE_DEPTH = 3
#: The probe's samples per pixel and seed (its own noise is smoothed out, see NEGLIGIBLE_COUNTS).
PROBE_SPP = 8
PROBE_SEED = 7
#: Interreflected light below this (counts, 3 x 3 mean, noise-free) changes no read value
#: beyond the ADC's rounding: the bounces are a skip that changes nothing.
NEGLIGIBLE_COUNTS = 0.5
FORMAT = 2  # 2: one indirect-only render (1 subtracted a depth-1 render from a deep one)


def indirect_laser_counts(loaded, deep: int, *, spp: int = PROBE_SPP, seed: int = PROBE_SEED):
    """Laser light that bounces ``2 .. deep`` add, per pixel: the light of every interaction after
    the first, traced in one render.

    Returns
    -------
    (H, W) float64, counts of a noise-free exposure (>= 0).
    """
    import mitsuba as mi

    from bench.model import sensor
    from bench.render import radiance as render

    # Laser light only: the ambient term is not traced.
    integrator = mi.load_dict(
        {"type": "laser_split", "max_depth": int(deep), "ambient": False, "indirect_laser": True}
    )
    image = mi.render(loaded.scene, integrator=integrator, spp=spp, seed=render._opaque_seed(seed))
    extra = np.maximum(np.array(image, dtype=np.float64)[..., -2], 0.0)
    return sensor.expected_counts(extra, 0.0, render.sensor_settings(loaded))


def measure(loaded) -> dict:
    """Probe a loaded ``laser_split`` scene (see the module docstring).

    Returns
    -------
    dict
        ``declared_depth``, ``compared`` ([1, deep]: the light bounces 2 .. deep add),
        ``max_counts`` (largest 3 x 3 mean of the interreflected light, counts), ``pixels_over`` (pixels above
        :data:`NEGLIGIBLE_COUNTS`), ``negligible`` (bool) and ``depth`` (the depth a scan renders:
        1 when the declared bounces are negligible, else the declared depth).
    """
    declared = int(loaded.max_depth)
    deep = PROBE_DEPTH if declared == 1 else declared
    from scipy.ndimage import uniform_filter

    smooth = uniform_filter(indirect_laser_counts(loaded, deep), size=3, mode="mirror")
    negligible = bool(smooth.max() < NEGLIGIBLE_COUNTS)
    return {
        "format": FORMAT,
        "declared_depth": declared,
        "compared": [1, deep],
        "max_counts": float(smooth.max()),
        "pixels_over": int((smooth >= NEGLIGIBLE_COUNTS).sum()),
        "negligible": negligible,
        "depth": 1 if negligible else declared,
    }


def probe(loaded, source, *, variant=None, cache_root=None) -> dict | None:
    """:func:`measure`, cached under the render cache; None for scenes whose integrator is not
    ``laser_split`` (their light transport is their own, e.g. subsurface random walks)."""
    if type(loaded.scene.integrator()).__name__ != "LaserSplitIntegrator":
        return None
    from bench.pipeline.frames import render_cache as cache
    from bench.pipeline.frames.frame import frame_key
    from bench.render import scene_inputs

    key = frame_key(
        source,
        variant=variant,
        spp=PROBE_SPP,
        seed=PROBE_SEED,
        extra={
            "probe": "interreflection",
            "format": FORMAT,
            "probe_depth": PROBE_DEPTH,
            # The key starts from the scene file; the files it read decide what the probe sees.
            "inputs": scene_inputs.manifest_digest(loaded.inputs),
        },
        params=getattr(loaded, "overrides", None),
    )
    path = Path(cache.cache_dir(cache_root)) / "probes" / f"{key}.json"
    try:
        found = json.loads(path.read_text())
        if isinstance(found, dict) and found.get("format") == FORMAT and "depth" in found:
            return found
    except (OSError, ValueError):
        pass  # missing or damaged: measure again
    result = measure(loaded)
    try:
        cache.own_dir(cache_root, "probes")
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)  # damage in the entry's place
        fileio.write_json(path, result)
    except OSError as exc:
        cache.warn_unusable(cache_root, exc)  # an unwritable cache only costs the probe next time
    return result
