"""laserbench: a physically based rendering test bench for laser-line extraction.

``import bench`` makes the bench's Mitsuba plugins (``laser_sheet``, ``scheimpflug``,
``laser_split``, ``laser_subsurface``) available for whichever variant is set, so a bench scene is
plain Mitsuba XML::

    import bench
    import mitsuba as mi
    scene = mi.load_file("scenes/profile_target.xml")

Plugins register per variant. ``import bench`` itself does not import Mitsuba (the cached path of
the main job never needs it): if Mitsuba is already imported the plugins are registered now,
otherwise as soon as it is. ``mitsuba.set_variant`` is wrapped so that every later variant gets
the plugins too; when no variant is set, the bench's default (``llvm_ad_mono`` on CPU) is chosen.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"


def _attach(mitsuba) -> None:
    """Register the plugins for the current variant and follow every later ``set_variant``."""
    if getattr(mitsuba.set_variant, "_laserbench", False):
        return
    original = mitsuba.set_variant

    def set_variant(*args, **kwargs):
        result = original(*args, **kwargs)
        from bench.render import plugins

        plugins.register()
        return result

    set_variant._laserbench = True
    set_variant.__doc__ = original.__doc__
    mitsuba.set_variant = set_variant
    from bench.render import plugins

    plugins.register()


class _AttachOnImport(importlib.abc.MetaPathFinder):
    """Attach the bench to Mitsuba right after ``import mitsuba`` finishes."""

    def find_spec(self, name, path=None, target=None):
        if name != "mitsuba":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_and_attach(module):
            exec_module(module)
            _attach(sys.modules.get("mitsuba", module))

        loader.exec_module = exec_and_attach
        return spec


if "mitsuba" in sys.modules:
    _attach(sys.modules["mitsuba"])
elif not any(isinstance(f, _AttachOnImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _AttachOnImport())
