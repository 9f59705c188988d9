"""Checks on a scene's inputs that Mitsuba does not make, each failing as one line.

Mitsuba happily loads a mesh named ``/dev/zero`` (reading for a minute and many GB before it
fails), renders a NaN ambient radiance as 0 and a film one row high into an empty ground truth.
These checks run before (file references, parameter values) or right after (emitter values, film
size) Mitsuba builds the scene, so such a scene is a user error naming the file or parameter.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

from bench import settings

#: Largest mesh file a scene may reference, bytes. The bench's own meshes are < 1 MB; a scanned
#: part of a few million triangles is ~100 MB as binary PLY. Override: env ``$LASERBENCH_MAX_MESH_MB``
#: (:func:`bench.settings.max_mesh_mb`).
MAX_MESH_BYTES = 1024 * 2**20
MAX_MESH_ENV = settings.MAX_MESH_MB
#: Smallest film, px: the truth caster and the extractors need at least two rows and columns.
MIN_FILM_PX = 2

#: Largest film, pixels (4096 x 4096): the radiance, truth and frame arrays of one render take
#: ~100 bytes a pixel, and Mitsuba crashes (segfaults) instead of failing on a film it cannot
#: allocate. Checked before Mitsuba sees the scene.
MAX_FILM_PIXELS = 4096 * 4096

_FILENAME_RE = re.compile(rb'name="filename"\s+value="([^"]*)"')


def max_mesh_bytes() -> int:
    """The mesh-size cap in bytes (:data:`MAX_MESH_BYTES`, or the environment's override)."""
    mb = settings.max_mesh_mb()  # None when unset or not a positive number
    return int(mb * 2**20) if mb is not None else MAX_MESH_BYTES


def check_mesh_file(path: Path, where: str) -> None:
    """ValueError (one line, naming ``where``) unless ``path`` is a regular file within the cap.

    A device, FIFO or folder would be read without end (``/dev/zero``) or hang (a FIFO): only
    regular files are meshes. The size is checked before anything reads the file.
    """
    try:
        st = path.stat()
    except OSError as exc:
        raise ValueError(f"{where}: mesh file {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{where}: mesh file {str(path)!r} is not a regular file")
    cap = max_mesh_bytes()
    if st.st_size > cap:
        raise ValueError(
            f"{where}: mesh file {str(path)!r} is {st.st_size / 2**20:.0f} MB, more than the "
            f"{cap / 2**20:.0f} MB a mesh may take (env {MAX_MESH_ENV} raises the cap)"
        )


def xml_mesh_files(xml_path: Path, params: dict) -> list[Path]:
    """Mesh files an XML scene references (``<string name="filename" value=...>``), with
    ``$name`` parameters substituted; relative paths are relative to the scene's folder, as
    Mitsuba resolves them."""
    found = []
    for match in _FILENAME_RE.finditer(xml_path.read_bytes()):
        value = match.group(1).decode("utf-8", "replace")
        value = re.sub(r"\$(\w+)", lambda m: str(params.get(m.group(1), m.group(0))), value)
        path = Path(value)
        found.append(path if path.is_absolute() else xml_path.parent / path)
    return found


def check_xml_meshes(xml_path: Path, params: dict) -> None:
    """:func:`check_mesh_file` for every mesh an XML scene references."""
    for mesh in xml_mesh_files(xml_path, params):
        check_mesh_file(mesh, str(xml_path))


def check_finite_params(where: str, params: dict) -> None:
    """ValueError naming the parameter when a numeric scene parameter is NaN or infinite
    (Mitsuba would render ``ambient_radiance = nan`` as 0, silently)."""
    for name, value in params.items():
        try:
            number = float(str(value))
        except ValueError:
            continue  # not a number (a file name, a flag): not ours to judge
        if not math.isfinite(number):
            raise ValueError(f"{where}: parameter '{name}' must be a finite number, got {value!r}")


#: Traversed parameter names (their last parts) that hold light: finite and >= 0.
_LIGHT_KEYS = ("radiance.value", "irradiance.value", "intensity.value", "power")


def check_loaded(where: str, scene, camera, params: dict) -> None:
    """Checks on the built Mitsuba scene: the film is at least :data:`MIN_FILM_PX` square, every
    emitter's light is finite and >= 0 (ambient −1 is a mistake, not a negative light), every
    other small parameter is finite."""
    if camera.width < MIN_FILM_PX or camera.height < MIN_FILM_PX:
        raise ValueError(
            f"{where}: the film is {camera.width} x {camera.height} px; it needs at least "
            f"{MIN_FILM_PX} x {MIN_FILM_PX}"
        )
    import mitsuba as mi
    import numpy as np

    values = mi.traverse(scene)
    for key in values.keys():
        if key.endswith(("vertex_positions", "vertex_normals", "vertex_texcoords", "faces")):
            continue
        try:
            array = np.asarray(values[key], dtype=np.float64).ravel()
        except (TypeError, ValueError):
            continue
        if array.size == 0 or array.size > 64:
            continue  # textures, bitmaps: not a parameter a user types
        light = key.endswith(_LIGHT_KEYS)
        if np.isfinite(array).all() and (not light or (array >= 0).all()):
            continue
        bad = float(array[~np.isfinite(array) | ((array < 0) if light else False)][0])
        named = [n for n, v in params.items() if _same_number(v, bad)]
        hint = f" (scene parameter '{named[0]}')" if named else ""
        rule = "finite and >= 0" if light else "finite"
        label = re.sub(r"^object_\d+\.", "", key)  # Mitsuba's generated ids mean nothing to a user
        raise ValueError(f"{where}: {label} is {bad!r}{hint}; it must be {rule}")


def _same_number(value, number: float) -> bool:
    try:
        return float(str(value)) == number
    except ValueError:
        return False


def check_film_size(where: str, width, height) -> None:
    """ValueError naming the size and the limit when a film exceeds :data:`MAX_FILM_PIXELS`."""
    try:
        w, h = int(float(str(width))), int(float(str(height)))
    except (TypeError, ValueError, OverflowError):
        return  # not numbers: Mitsuba says what is wrong
    if w * h > MAX_FILM_PIXELS:
        raise ValueError(
            f"{where}: the film is {w} x {h} = {w * h} pixels, more than the {MAX_FILM_PIXELS} "
            "(4096 x 4096) a render may allocate"
        )


def xml_film_size(xml_path: Path, params: dict) -> tuple[str, str] | None:
    """(width, height) text of an XML scene's ``<film>`` with ``$name`` parameters substituted
    (Mitsuba's hdrfilm defaults 768 x 576 when one is missing), None when it has no film."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(xml_path).getroot()
    except (ET.ParseError, OSError):
        return None
    for film in root.iter("film"):
        size = {"width": "768", "height": "576"}
        for child in film:
            if child.get("name") in size and child.get("value") is not None:
                value = re.sub(
                    r"\$(\w+)", lambda m: str(params.get(m.group(1), m.group(0))), child.get("value")
                )
                size[child.get("name")] = value
        return size["width"], size["height"]
    return None


def dict_film_size(scene_dict) -> tuple | None:
    """(width, height) of the first film in a Python scene's dict, None when it has none."""
    todo = [scene_dict]
    while todo:
        node = todo.pop()
        if not isinstance(node, dict):
            continue
        if str(node.get("type", "")).endswith("film"):
            return node.get("width", 768), node.get("height", 576)
        todo.extend(node.values())
    return None
