"""Laser-line extractors: the contract (``base``), the registry, the column machinery and one module
per algorithm. Imports no Mitsuba and nothing of the bench above its leaves."""

from __future__ import annotations

import importlib.util


def accelerator_notice() -> str | None:
    """One line for the user when numba (the optional accelerator of ``extractors.kernels``) is
    missing; None when it is installed. Looked up without importing numba (start-up cost)."""
    if importlib.util.find_spec("numba") is not None:
        return None
    return (
        "numba is not installed: extractors use their numpy fallbacks (same results, slower); "
        "pip install 'laserbench[fast]' to compile them"
    )
