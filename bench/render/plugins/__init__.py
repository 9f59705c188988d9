"""Mitsuba plugins of the bench, registered per variant (registration binds a variant's classes)."""

from __future__ import annotations

_registered: set[str] = set()


def register(force: bool = False) -> str:
    """Register ``laser_sheet``, ``scheimpflug``, ``laser_split`` and ``laser_subsurface`` for the
    current variant.

    Sets the default variant first when none is set. Returns the variant. Idempotent per variant.
    """
    import mitsuba as mi

    if mi.variant() is None:
        from bench.render.mitsuba_env import default_variant

        mi.set_variant(default_variant())
    variant = mi.variant()
    if variant in _registered and not force:
        return variant
    # The modules bind to the variant's classes at import: reload them for each new variant (the
    # integrators' base first, so that they subclass the new variant's integrator).
    import importlib

    from bench.render.plugins import integrator, laser_sheet, laser_split, laser_subsurface, scheimpflug

    another_variant = variant not in _registered and bool(_registered)
    if another_variant:
        importlib.reload(integrator)
    for module in (laser_sheet, scheimpflug, laser_split, laser_subsurface):
        if another_variant:
            importlib.reload(module)
        module.register()
    _registered.add(variant)
    return variant
