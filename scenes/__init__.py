"""The bench's own scenes (Mitsuba XML, Python and analytic), installed as package data.

Scene files are loaded by path (``bench.render.scene``), never imported as ``scenes.<name>``; this
file only makes the folder a package so an installed laserbench finds it with
``importlib.resources`` from any working directory.
"""
