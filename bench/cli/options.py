"""Options and argument checks shared by several commands (declared once, used by each).

Only typer and the standard library are imported here; what a check needs (the extractor
registry, file I/O) is imported when it runs.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import Annotated

import typer

from bench.errors import UserInputError
from bench.pipeline.isolation import DEFAULT_MEMORY_MB, DEFAULT_TIMEOUT_S


def positive_float(*, finite: bool = False):
    """A click type for a number > 0 (and < inf when ``finite``; never NaN), declared on the
    option: a bad value is a one-line usage error (exit 2) naming the option and the range."""
    # typer >= 0.2x vendors click as typer._click: the package that defines typer's BadParameter
    # is the one whose types typer accepts.
    package = typer.BadParameter.__module__.rpartition(".")[0]
    float_range = importlib.import_module(f"{package}.types").FloatRange

    class PositiveFloat(float_range):
        def convert(self, value, param, ctx):
            number = super().convert(value, param, ctx)
            if number != number:  # NaN passes every range comparison
                self.fail(f"{value!r} is not in the range {'0<x<inf' if finite else 'x>0'}.", param, ctx)
            return number

    return PositiveFloat(min=0, max=math.inf if finite else None, min_open=True, max_open=finite)


#: ``--set KEY=VALUE`` (repeatable), shared by render, run, scan and experiment.
SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Override a scene parameter (its <default> / DEFAULTS), typed from the default; repeatable.",
    ),
]
#: ``--cache``: the render cache folder.
CacheOption = Annotated[Path | None, typer.Option(help="Render cache folder (env LASERBENCH_CACHE).")]
#: ``--variant``: the Mitsuba variant.
VariantOption = Annotated[str | None, typer.Option(help="Mitsuba variant.")]
#: ``--spp``: samples per pixel, >= 1.
SppOption = Annotated[int | None, typer.Option(min=1, help="Samples per pixel (default: the scene's).")]
#: ``--timeout``: seconds an isolated extractor call may take (default shared with ExtractorRunner).
TimeoutOption = Annotated[
    float,
    typer.Option(
        click_type=positive_float(),
        help="Seconds an isolated extractor may take per frame before it is stopped.",
    ),
]
#: ``--memory-limit``: MiB of address space an isolated extractor call may add.
MemoryOption = Annotated[
    float | None,
    typer.Option(
        click_type=positive_float(),
        help=f"MiB of address space an isolated extractor call may add (default {DEFAULT_MEMORY_MB}).",
    ),
]
__all__ = [
    "DEFAULT_MEMORY_MB",
    "DEFAULT_TIMEOUT_S",
    "CacheOption",
    "MemoryOption",
    "SetOption",
    "SppOption",
    "TimeoutOption",
    "VariantOption",
    "extractor_names",
    "output_dir",
    "positive_float",
    "runner_options",
]


def output_dir(path: Path) -> Path:
    """Create ``path`` and check it is writable (a one-line error otherwise)."""
    from bench import fileio

    try:
        return fileio.writable_dir(path)
    except ValueError as exc:
        raise UserInputError(str(exc)) from None


def extractor_names(extractors: str | None, exclude: str | None = None) -> list[str]:
    """The extractor list of a command: the named specs (default: all installed) minus --exclude."""
    from extractors import registry

    names = registry.resolve_list(extractors) if extractors else list(registry.available())
    if exclude:
        dropped = set(registry.split_specs(exclude))
        unknown = dropped - set(names)
        if unknown:
            raise UserInputError(
                f"--exclude {', '.join(sorted(unknown))}: not in the extractor list {', '.join(names)}"
            )
        names = [n for n in names if n not in dropped]
        if not names:
            raise UserInputError("--exclude leaves no extractor to run")
    return names


def runner_options(timeout: float, memory_limit: float | None) -> dict:
    """``ExtractorRunner`` keyword arguments from ``--timeout`` and ``--memory-limit``."""
    return {"timeout_s": float(timeout), "memory_mb": memory_limit}
