"""The base of the bench's integrators: declared properties, read and checked in one place.

Both integrators (``laser_split``, ``laser_subsurface``) return the same two AOVs, ``laser`` and
``ambient`` (radiance, W/(mm²·sr)), and read their properties the same way, so they declare them
as a table of :class:`Property` and :class:`LaserIntegrator` reads the table. Mitsuba's
conventions hold: every property is read with ``props.get`` (a property nobody reads fails the
load with "unreferenced property"), and a bad value is a ValueError that names the plugin and the
property, e.g. ``laser_split: parameter 'max_depth' must be >= 1, got 0``.

The module binds to the current variant's ``mi.SamplingIntegrator`` at import:
``bench.render.plugins.register`` reloads it (before the integrators) for each new variant.
"""

from __future__ import annotations

import dataclasses
import math

import mitsuba as mi


@dataclasses.dataclass(frozen=True)
class Property:
    """One plugin property: its name, default (whose type the value takes) and allowed range.

    Attributes
    ----------
    name : str
        The property's name in the scene (XML ``name=``, ``load_dict`` key).
    default : bool | int | float
        Value when the scene does not give one; the read value is converted to its type.
    at_least, above, at_most : float, optional
        Bounds: ``value >= at_least``, ``value > above``, ``value <= at_most`` (NaN never passes).
    attr : str, optional
        Attribute the plugin keeps the value in (default: ``name``).
    """

    name: str
    default: bool | int | float
    at_least: float | None = None
    above: float | None = None
    at_most: float | None = None
    attr: str | None = None

    @property
    def rule(self) -> str:
        """The allowed range as the error message states it: ``>= 1``, ``> 0``, ``in [0, 1]``."""
        if self.at_least is not None and self.at_most is not None:
            return f"in [{self.at_least:g}, {self.at_most:g}]"
        if self.at_least is not None:
            return f">= {self.at_least:g}"
        if self.above is not None:
            return f"> {self.above:g}"
        return f"<= {self.at_most:g}" if self.at_most is not None else ""

    def read(self, props: mi.Properties, plugin: str):
        """The property's value from ``props`` (ValueError naming ``plugin`` and the property)."""
        value = type(self.default)(props.get(self.name, self.default))
        if isinstance(value, bool):
            return value
        ok = not (isinstance(value, float) and math.isnan(value))
        ok &= self.at_least is None or value >= self.at_least
        ok &= self.above is None or value > self.above
        ok &= self.at_most is None or value <= self.at_most
        if not ok:
            raise ValueError(f"{plugin}: parameter '{self.name}' must be {self.rule}, got {value}")
        return value


class LaserIntegrator(mi.SamplingIntegrator):
    """A sampling integrator with ``laser`` and ``ambient`` AOVs and declared properties.

    Subclasses set ``NAME`` (the registered plugin name, used in messages) and ``PROPERTIES``;
    each property's value becomes the attribute ``Property.attr``.
    """

    NAME: str = ""
    PROPERTIES: tuple[Property, ...] = ()

    def __init__(self, props: mi.Properties):
        mi.SamplingIntegrator.__init__(self, props)
        for prop in self.PROPERTIES:
            setattr(self, prop.attr or prop.name, prop.read(props, self.NAME))

    def property_values(self) -> dict:
        """``{property name: value}`` as read from the scene (defaults filled in)."""
        return {p.name: getattr(self, p.attr or p.name) for p in self.PROPERTIES}

    def aov_names(self):
        return ["laser", "ambient"]
