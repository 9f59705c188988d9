"""A sweep's TOML spec, checked whole before anything runs, and the cells it expands to.

::

    scenes = ["profile_target"]
    extractors = ["cog", "gaussian", "cog[half_width=4]"]
    seeds = [0, 1, 2]
    [set]                  # fixed overrides, like --set
    spp = 8
    [grid]                 # cartesian product
    speckle_contrast = [0.0, 0.1, 0.2]
    laser_power = [0.005, 0.01]
    [zip]                  # optional: axes that move together (equal lengths)

A cell is (scene, parameters, seed): every combination of the grid axes (cartesian, in the order
written), times every row of the zip axes, times every seed, for every scene. Every parameter must
be declared by every scene of the spec and is typed from the scene's default as ``--set`` is
(:func:`bench.render.scene.parse_overrides`); ``spp`` is a render setting every scene takes
(analytic scenes ignore it). Any mistake is a :class:`SweepSpecError` with one line naming the
file and the key, raised before a cell runs or a file is written.

The keys and their types are declared once, in :mod:`bench.pipeline.sweep.schema` (msgspec);
this module adds the checks that span keys or need the scenes and the installed extractors.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib  # Python >= 3.11: no TOML dependency needed
from pathlib import Path
from typing import Any

from bench.errors import UserInputError
from bench.render import scene as scenes
from extractors import registry

#: Render settings every scene accepts besides its declared parameters.
RENDER_SETTINGS = ("spp",)
#: Most cells a spec may expand to (scenes x grid x zip rows x seeds), counted from the axes
#: before anything is expanded: the cells, their keys and their records are all held in memory.
MAX_CELLS = 100_000
#: Largest spec file read, bytes (a spec is a few lines; this bounds a mistaken path such as
#: ``/dev/zero`` or a huge file).
MAX_SPEC_BYTES = 16 * 2**20


class SweepSpecError(UserInputError):
    """The spec cannot be run (message: one line naming the file and the key)."""


@dataclasses.dataclass(frozen=True)
class Cell:
    """One task of a sweep.

    Attributes
    ----------
    scene : str
        Scene name or path as written in the spec.
    params : dict
        Typed scene parameters: the ``[set]`` values and this cell's grid/zip values (``spp`` included).
    swept : tuple of str
        Which keys of ``params`` vary across the sweep (grid and zip axes).
    seed : int
    """

    scene: str
    params: dict
    swept: tuple
    seed: int

    @property
    def label(self) -> str:
        values = ", ".join(f"{k}={self.params[k]}" for k in self.swept)
        return f"{self.scene} [{values}] seed {self.seed}" if values else f"{self.scene} seed {self.seed}"


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A checked spec.

    Attributes
    ----------
    path : Path
    scenes : tuple of str
    extractors : tuple of str
        Extractor specs as written (``name`` or ``name[k=v,...]``), duplicates dropped.
    seeds : tuple of int
    fixed : dict
        ``[set]``: key -> value (as written in TOML).
    grid, zip : dict
        Axis name -> list of values (as written).
    raw : dict
        The TOML document as read (recorded in sweep.json).
    """

    path: Path
    scenes: tuple
    extractors: tuple
    seeds: tuple
    fixed: dict
    grid: dict
    zip: dict
    raw: dict

    @property
    def swept(self) -> tuple:
        return tuple(self.grid) + tuple(self.zip)

    @property
    def parameters(self) -> tuple:
        """Every parameter column of the results: swept ones first, then the fixed ones."""
        return self.swept + tuple(k for k in self.fixed if k not in self.swept)

    @property
    def cell_count(self) -> int:
        """How many cells :meth:`cells` gives, counted from the axes without expanding them."""
        grid = math.prod(len(v) for v in self.grid.values())
        zipped = len(next(iter(self.zip.values()))) if self.zip else 1
        return len(self.scenes) * grid * zipped * len(self.seeds)

    def cells(self) -> list[Cell]:
        """All cells, typed per scene (SweepSpecError on a parameter a scene does not take)."""
        grid_rows = list(itertools.product(*self.grid.values())) if self.grid else [()]
        zip_rows = list(zip(*self.zip.values(), strict=True)) if self.zip else [()]
        out = []
        for name in self.scenes:
            source = _resolve(self.path, name)
            for grid_values in grid_rows:
                for zip_values in zip_rows:
                    raw = {
                        **self.fixed,
                        **dict(zip(self.grid, grid_values, strict=True)),
                        **dict(zip(self.zip, zip_values, strict=True)),
                    }
                    params = _typed(self.path, source, raw)
                    for seed in self.seeds:
                        out.append(Cell(name, params, self.swept, seed))
        return out


def _fail(path: Path, message: str) -> SweepSpecError:
    return SweepSpecError(f"{path}: {message}")


def _resolve(path: Path, name: str) -> scenes.SceneSource:
    try:
        return scenes.resolve(name)
    except scenes.SceneError as exc:
        raise _fail(path, f"scenes: {exc}") from None


def _typed(path: Path, source: scenes.SceneSource, raw: dict) -> dict:
    """Type ``raw`` for one scene; render settings are checked as integers >= 1."""
    settings = {k: raw[k] for k in RENDER_SETTINGS if k in raw}
    # Typed as `--set KEY=VALUE` is (bench.render.scene.parse_overrides): TOML values as text.
    pairs = [f"{k}={_text(v)}" for k, v in raw.items() if k not in settings]
    try:
        params = scenes.parse_overrides(source, pairs)
    except scenes.SceneError as exc:
        message = str(exc).removeprefix("--set: ").removeprefix("--set ")
        raise _fail(path, f"{message} (scene {source.name})") from None
    for key, value in settings.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise _fail(path, f"'{key}' must be an integer >= 1, got {value!r}")
        params[key] = value
    return params


def _text(value: Any) -> str:
    """A TOML value as ``--set`` text (``true``/``false`` for booleans)."""
    return str(value).lower() if isinstance(value, bool) else str(value)


def _check_extractors(path: Path, extractors: tuple) -> None:
    """Every extractor spec names an installed extractor (``name`` or ``name[k=v,...]``) and, for
    a built-in, takes the parameters and values it gives (``registry.check_spec``)."""
    installed = registry.available()
    for text in extractors:
        try:
            registry.check_spec(text, installed)
        except registry.UnknownExtractorError as exc:
            raise _fail(path, f"extractors: {exc}") from None


def _check_across_keys(path: Path, doc) -> None:
    """What the schema's types cannot say: no repeats, each parameter in one table, equal zips."""
    if len(set(doc.seeds)) != len(doc.seeds):
        raise _fail(path, f"'seeds' repeats a seed: {doc.seeds!r}")
    for table in ("grid", "zip"):
        for key, values in getattr(doc, table).items():
            if len({repr(v) for v in values}) != len(values):
                raise _fail(path, f"{table}.{key} repeats a value: {values!r}")
    for table in ("set", "grid", "zip"):
        if "seed" in getattr(doc, table):
            raise _fail(path, f"{table}.seed: seeds are given by the top-level 'seeds' list")
    both = [k for k in doc.grid if k in doc.zip] + [k for k in doc.set if k in doc.grid or k in doc.zip]
    if both:
        raise _fail(path, f"parameter '{both[0]}' appears in more than one of [set], [grid], [zip]")
    lengths = {k: len(v) for k, v in doc.zip.items()}
    if len(set(lengths.values())) > 1:
        sizes = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise _fail(path, f"[zip] axes must have equal lengths ({sizes})")


def _check_size(path: Path, doc) -> None:
    """Refuse a spec of more than :data:`MAX_CELLS` cells, counted from the axes (no expansion)."""
    grid = math.prod(len(v) for v in doc.grid.values())
    zipped = len(next(iter(doc.zip.values()))) if doc.zip else 1
    count = len(set(doc.scenes)) * grid * zipped * len(doc.seeds)
    if count > MAX_CELLS:
        sizes = " x ".join(
            [f"{len(set(doc.scenes))} scene(s)"]
            + [f"{len(v)} {k}" for k, v in doc.grid.items()]
            + ([f"{zipped} zip rows"] if doc.zip else [])
            + [f"{len(doc.seeds)} seed(s)"]
        )
        raise _fail(path, f"{sizes} = {count:.4g} cells, over the limit of {MAX_CELLS}; split the sweep")


def parse_spec_text(text: str, path: str | Path = "<spec>") -> SweepSpec:
    """Parse and check a spec (SweepSpecError, one line, on the first mistake).

    In order: TOML syntax, the declared shape (:mod:`bench.pipeline.sweep.schema`), what spans
    keys, the extractors, then every cell typed for its scene.
    """
    from bench.pipeline.sweep import schema  # msgspec: only a sweep pays its import

    path = Path(path)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML: {exc}") from None
    try:
        doc = schema.convert(raw)
    except ValueError as exc:
        raise _fail(path, str(exc)) from None
    _check_across_keys(path, doc)
    _check_size(path, doc)
    names = tuple(dict.fromkeys(v.strip() for v in doc.scenes))
    extractors = tuple(dict.fromkeys(v.strip() for v in doc.extractors))
    _check_extractors(path, extractors)
    spec = SweepSpec(path, names, extractors, tuple(doc.seeds), dict(doc.set), doc.grid, doc.zip, raw)
    spec.cells()  # types every value for every scene now, so a bad one fails before anything runs
    return spec


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check the spec file at ``path``."""
    from bench import fileio

    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise SweepSpecError(f"{path}: spec file not found")
    try:
        text = fileio.read_text_bounded(path, MAX_SPEC_BYTES, "sweep spec")
    except fileio.InputFileError as exc:
        raise SweepSpecError(str(exc)) from None
    return parse_spec_text(text, path)
