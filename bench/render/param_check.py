"""Honest parameters: what a scene records against what its sensor and laser actually use.

A Python scene records its parameters in ``DEFAULTS`` (merged with overrides; they go into
``meta.json`` as ``params``), but nothing forces ``scene()`` to pass them on: a scene that records
``speckle_contrast`` 0.2 and hard-codes 0.1 in its sensor renders 0.1 while its results claim 0.2.
After loading, :func:`rendered_values` reads back what the loaded sensor and laser use, and
:func:`mismatches` lists every recorded parameter (of the names in :data:`READ_BACK`) that differs;
``scene.load`` warns about each (:class:`ParamWarning`), and ``meta.json`` records the rendered
values under ``rendered``.
"""

from __future__ import annotations

import math


class ParamWarning(UserWarning):
    """A scene's recorded parameter differs from what its sensor or laser renders."""


def _sensor(loaded):
    return loaded.scene.sensors()[0]


#: Recorded parameter name -> how to read the value the loaded scene renders with.
READ_BACK = {
    "spp": lambda loaded: _sensor(loaded).sampler().sample_count(),
    "exposure_time_us": lambda loaded: loaded.electronics["exposure_time_us"],
    "speckle_contrast": lambda loaded: loaded.electronics["speckle_contrast"],
    "quantum_efficiency": lambda loaded: loaded.electronics["quantum_efficiency"],
    "full_well_e": lambda loaded: loaded.electronics["full_well_e"],
    "read_noise_e": lambda loaded: loaded.electronics["read_noise_e"],
    "bits": lambda loaded: loaded.electronics["bits"],
    "f_number": lambda loaded: loaded.camera.f_number,
    "focal_length": lambda loaded: loaded.camera.focal_length,
    "tilt": lambda loaded: loaded.camera.tilt_deg,
    "laser_power": lambda loaded: loaded.lasers[0]["power_w"],
    "waist": lambda loaded: loaded.lasers[0]["waist_mm"],
}
#: Relative tolerance of the comparison (float32 properties round-trip to ~1e-7).
RELATIVE_TOLERANCE = 1e-5


def rendered_values(loaded) -> dict:
    """{name: value} of every :data:`READ_BACK` parameter as the loaded scene renders it."""
    out = {}
    for name, read in READ_BACK.items():
        try:
            out[name] = float(read(loaded))
        except (KeyError, IndexError, AttributeError, TypeError, ValueError):
            continue
    return out


def mismatches(loaded) -> list[tuple[str, float, float]]:
    """(name, recorded, rendered) for each recorded numeric parameter the scene does not render.

    A parameter recorded as None (e.g. ``tilt``: "derive it") or as a non-number is not compared.
    ``exposure_time_us`` is not compared when the sensor chooses its exposure (``auto_exposure``).
    """
    rendered = rendered_values(loaded)
    out = []
    for name, value in loaded.params.items():
        if name not in rendered or isinstance(value, bool):
            continue
        if name == "exposure_time_us" and loaded.electronics.get("auto_exposure"):
            continue
        try:
            recorded = float(value)
        except (TypeError, ValueError):
            continue
        actual = rendered[name]
        if not math.isclose(recorded, actual, rel_tol=RELATIVE_TOLERANCE, abs_tol=1e-12):
            out.append((name, recorded, actual))
    return out


def warn_mismatches(loaded) -> None:
    """One :class:`ParamWarning` per parameter the scene records but does not render."""
    import warnings

    for name, recorded, actual in mismatches(loaded):
        warnings.warn(
            f"{loaded.source.path}: the scene records {name}={recorded:g} but its sensor/laser renders "
            f"{actual:g}; meta.json records the rendered value under 'rendered'",
            ParamWarning,
            stacklevel=3,
        )


#: Plausible range of each parameter a user may set (``--set``, a sweep): (lowest, highest, unit).
#: A value outside is a mistake (``exposure_time_us=1e308`` overflows the sensor model; a finite
#: but absurd f-number makes the lens model divide to inf), refused before anything is built.
RANGES = {
    "spp": (1, 2**20, "samples per pixel"),
    "seed": (0, 2**32 - 1, ""),
    "exposure_time_us": (1e-3, 1e8, "us"),
    "f_number": (0.5, 1e3, ""),
    "focal_length": (1e-2, 1e4, "mm"),
    "tilt": (-89.0, 89.0, "degrees"),
    "speckle_contrast": (0.0, 1.0, ""),
    "quantum_efficiency": (0.0, 1.0, ""),
    "full_well_e": (1.0, 1e9, "electrons"),
    "read_noise_e": (0.0, 1e6, "electrons"),
    "bits": (1, 16, "bits"),
    "laser_power": (0.0, 1e3, "W"),
    "waist": (1e-4, 1e3, "mm"),
    "ambient_radiance": (0.0, 1.0, "W/(mm^2 sr)"),
    "max_depth": (1, 1024, ""),
    "gain_counts_per_e": (0.0, 1e6, "counts per electron (0 = full scale at full well)"),
    # Materials of designed scenes (bench.pipeline.jobs.design): albedo, GGX roughness, and the
    # weight of the glossy lobe.
    "part_albedo": (0.0, 1.0, ""),
    "belt_albedo": (0.0, 1.0, ""),
    "part_roughness": (1e-3, 1.0, "GGX alpha"),
    "belt_roughness": (1e-3, 1.0, "GGX alpha"),
    "part_specular": (0.0, 1.0, "weight of the glossy lobe"),
    "belt_specular": (0.0, 1.0, "weight of the glossy lobe"),
}


def check_ranges(where: str, params: dict) -> None:
    """ValueError (one line naming the parameter, its value and the range) for a known parameter
    outside :data:`RANGES`. Values that are not numbers, and None ("derive it"), are left alone."""
    for name, value in params.items():
        if name not in RANGES or value is None or isinstance(value, bool):
            continue
        try:
            number = float(str(value))
        except (TypeError, ValueError):
            continue
        lo, hi, unit = RANGES[name]
        if not lo <= number <= hi:
            unit = f" {unit}" if unit else ""
            raise ValueError(f"{where}: parameter '{name}' = {value!r} is outside {lo:g} .. {hi:g}{unit}")
