"""The user's own part: any mesh file trimesh reads, in stated units, posed on the belt.

Formats: whatever ``trimesh.load`` reads (STL, OBJ, PLY, GLB/GLTF, OFF, 3MF with its optional
dependency, ...); a file holding a scene of several meshes is merged into one. Units are never
guessed: the caller states ``mm``, ``cm``, ``m`` or ``inch``, and a part whose size in mm looks
implausible for a belt (under :data:`PLAUSIBLE_MM` [0] or over [1]) gets a warning naming the
file and the size it would have in the other units. A mesh that cannot be used (unreadable, no
faces, non-finite vertices, not watertight when ``watertight=True``) raises :class:`MeshError`
with one line naming the file.

The pose: the part is rotated by ``rotate_deg`` (x, then y, then z, degrees, about its bounding
box centre), then placed with its bounding box centred on ``position`` (x, y in mm) and its lowest
point on the belt (z = 0) unless ``position`` gives a z for the box's bottom. A posed part rides
the belt in scans like every shape whose id does not contain ``belt``.

Python scenes call :func:`load_part` then ``scene_parts.mitsuba_mesh``; XML scenes use a PLY in mm
written by :func:`write_ply` (``laserbench design`` does this), because Mitsuba's XML loads PLY,
OBJ and its serialized format itself.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from bench.render.scene import SceneError

#: Millimetres per unit.
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4, "in": 25.4}
#: A part's largest extent in mm outside this range is probably in other units than stated.
PLAUSIBLE_MM = (0.5, 2000.0)

#: Named materials for parts (Mitsuba BSDF dicts); a dict may be given instead.
MATERIALS = {
    "matte": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.5}},
    "dark": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.1}},
    "aluminium": {
        "type": "blendbsdf",
        "weight": 0.3,
        "diffuse": {"type": "diffuse", "reflectance": {"type": "spectrum", "value": 0.5}},
        "gloss": {"type": "roughconductor", "material": "Al", "distribution": "ggx", "alpha": 0.15},
    },
    "plastic": {"type": "roughplastic", "distribution": "ggx", "alpha": 0.2},
}


class MeshError(SceneError):
    """A mesh file that cannot be used as a part (message: one line naming the file)."""


class UnitsWarning(UserWarning):
    """A part's size suggests its file is in other units than the ones stated."""


def units_scale(units: str, where: str = "units") -> float:
    """mm per unit of ``units`` (MeshError listing the known units otherwise)."""
    key = str(units).strip().lower()
    if key not in UNITS:
        raise MeshError(f"{where}: unknown units {units!r}; use one of {', '.join(sorted(UNITS))}")
    return UNITS[key]


def material(spec) -> dict:
    """A Mitsuba BSDF dict from a name in :data:`MATERIALS` or a dict (returned as is)."""
    if isinstance(spec, dict):
        return spec
    if spec not in MATERIALS:
        raise MeshError(
            f"unknown material {spec!r}; use one of {', '.join(sorted(MATERIALS))} or a BSDF dict"
        )
    return MATERIALS[spec]


#: Memory trimesh takes per triangle while a part is read, checked and posed (measured: a
#: 10M-triangle STL took 10.7 GB), bytes.
BYTES_PER_TRIANGLE = 1024


def max_triangles() -> int:
    """Most triangles a part may have: the mesh byte cap (``$LASERBENCH_MAX_MESH_MB``, default
    1024 MB) spent at :data:`BYTES_PER_TRIANGLE`, so a part costs at most about the cap in memory
    (1M triangles by default)."""
    from bench.render.scene_checks import max_mesh_bytes

    return max_mesh_bytes() // BYTES_PER_TRIANGLE


def triangle_count(path) -> int | None:
    """Triangles a mesh file declares, read from its header without loading it (None when the
    format does not say: then only the byte cap bounds it). Binary STL: the count after the 80-byte
    header; PLY: ``element face N``; OBJ: its ``f`` lines (streamed, polygons split into triangles)."""
    import struct

    path = Path(path)
    suffix = path.suffix.lower()
    try:
        with open(path, "rb") as f:
            if suffix == ".stl":
                head = f.read(84)
                size = path.stat().st_size
                if len(head) == 84 and not head[:5].lower() == b"solid":
                    return int(struct.unpack("<I", head[80:84])[0])
                if len(head) == 84:
                    n = struct.unpack("<I", head[80:84])[0]
                    if size == 84 + 50 * n:  # binary despite a header that starts with "solid"
                        return int(n)
                return sum(line.lstrip().startswith(b"facet") for line in f) + (b"facet" in head)
            if suffix == ".ply":
                for _ in range(200):
                    line = f.readline(4096)
                    if not line or line.strip() == b"end_header":
                        break
                    parts = line.split()
                    if parts[:2] == [b"element", b"face"] and len(parts) == 3:
                        return int(parts[2])
                return None
            if suffix == ".obj":
                total = 0
                for line in f:
                    if line.startswith(b"f "):
                        total += max(len(line.split()) - 3, 1)
                return total
    except (OSError, ValueError, struct.error):
        return None
    return None


def read_mesh(path, *, watertight: bool = False):
    """The mesh in a file, in the file's own units (trimesh.Trimesh), checked.

    Raises
    ------
    MeshError
        One line naming the file: unreadable, no triangles, non-finite vertices, or (with
        ``watertight=True``) open.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: mesh file not found")
    from bench.render.scene_checks import check_mesh_file

    try:
        check_mesh_file(path, str(path))
    except ValueError as exc:
        raise MeshError(str(exc)) from None
    count, limit = triangle_count(path), max_triangles()
    if count is not None and count > limit:
        raise MeshError(
            f"{path}: {count} triangles, more than the {limit} a part may have (~{BYTES_PER_TRIANGLE} "
            f"bytes each while loading; env {_max_mesh_env()} raises the cap)"
        )
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds for a damaged file
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise MeshError(f"{path}: cannot read the mesh ({text[:160]})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError(f"{path}: the file holds no triangles")
    vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if not np.isfinite(vertices).all():
        bad = int((~np.isfinite(vertices).all(axis=1)).sum())
        raise MeshError(f"{path}: {bad} vertices are not finite numbers (NaN or inf)")
    faces = np.asarray(loaded.faces)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{path}: faces index vertices that do not exist")
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    if len(mesh.faces) == 0 or mesh.area <= 0:
        raise MeshError(f"{path}: every triangle is degenerate (zero area)")
    if watertight and not mesh.is_watertight:
        raise MeshError(f"{path}: the mesh is not watertight (open edges), which this use needs")
    return mesh


def _max_mesh_env() -> str:
    from bench import settings

    return settings.MAX_MESH_MB


def load_part(
    path,
    *,
    units: str,
    position=(0.0, 0.0),
    rotate_deg=(0.0, 0.0, 0.0),
    watertight: bool = False,
):
    """A mesh file as a part on the belt, in mm (trimesh.Trimesh; see the module docstring).

    Parameters
    ----------
    path : str or Path
    units : {"mm", "cm", "m", "inch"}
        The file's length unit (required: never guessed).
    position : (x, y) or (x, y, z) mm
        Bounding-box centre in x and y; z of the box's bottom (default: on the belt, z = 0).
    rotate_deg : (rx, ry, rz) degrees
        Rotations about x, then y, then z, through the bounding-box centre.
    watertight : bool
        Require a closed mesh.
    """
    import trimesh

    scale = units_scale(units, f"{path}")
    mesh = read_mesh(path, watertight=watertight)
    mesh.apply_scale(scale)
    extent = float(mesh.extents.max())
    if not PLAUSIBLE_MM[0] <= extent <= PLAUSIBLE_MM[1]:
        others = ", ".join(
            f"{extent / scale * mm:.4g} mm in {u}" for u, mm in UNITS.items() if u not in (units, "in")
        )
        warnings.warn(
            f"{path}: the part is {extent:.4g} mm across in {units}; check --units ({others})",
            UnitsWarning,
            stacklevel=2,
        )
    try:
        angles = [float(a) for a in rotate_deg]
    except (TypeError, ValueError):
        angles = []
    if len(angles) != 3 or not all(math.isfinite(a) for a in angles):
        raise MeshError(
            f"{path}: rotate_deg must be three finite angles (x, y, z degrees), got {rotate_deg!r}"
        )
    rx, ry, rz = (math.radians(a) for a in angles)
    centre = mesh.bounds.mean(axis=0)
    for angle, axis in ((rx, (1, 0, 0)), (ry, (0, 1, 0)), (rz, (0, 0, 1))):
        if angle:
            mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis, centre))
    pos = [float(v) for v in position]
    if len(pos) not in (2, 3) or not all(math.isfinite(v) for v in pos):
        raise MeshError(f"{path}: position must be (x, y) or (x, y, z) finite mm, got {position!r}")
    lo, hi = mesh.bounds
    z = pos[2] if len(pos) == 3 else 0.0
    mesh.apply_translation((pos[0] - (lo[0] + hi[0]) / 2, pos[1] - (lo[1] + hi[1]) / 2, z - lo[2]))
    mesh.fix_normals()
    return mesh


def write_ply(mesh, path) -> Path:
    """Write a part (mm) as binary PLY for an XML scene, atomically."""
    from bench import fileio

    data = mesh.export(file_type="ply", encoding="binary")
    return fileio._write_bytes_atomic(path, data)


# ------------------------------------------------------------------------------- XML scenes

#: Shape type an XML scene uses for a user mesh; :func:`expand_xml` turns it into a ``ply`` shape.
XML_TYPE = "usermesh"


def _xml_vector(shape, name: str, default):
    for child in shape:
        if child.get("name") == name:
            keys = [k for k in ("x", "y", "z") if child.get(k) is not None]
            try:
                return tuple(float(child.get(k)) for k in keys)
            except ValueError:
                raise MeshError(
                    f"'{name}' of a {XML_TYPE} shape must hold numbers, got {child.attrib}"
                ) from None
    return default


def _xml_string(shape, name: str):
    for child in shape:
        if child.get("name") == name:
            return child.get("value")
    return None


#: Sub-folder of the cache folder holding converted user meshes.
CONVERSIONS_DIR = "usermesh"


def _conversion(mesh_file: Path, pose: tuple, folder: Path) -> Path:
    """The posed part's PLY under ``folder``, converted once and verified on every use.

    Named by a hash of the mesh file's bytes and the pose; a sidecar ``.sha256`` holds the hash of
    the PLY written. A PLY that does not match it (edited, replaced, truncated, a link) is
    converted again, so nothing placed in the cache can change what is rendered.
    """
    import hashlib
    import os
    import stat

    from bench import fileio

    units, position, rotate, watertight = pose
    digest = hashlib.sha256(mesh_file.read_bytes() + repr(pose).encode()).hexdigest()
    target = folder / f"{digest[:32]}.ply"
    check = folder / f"{digest[:32]}.ply.sha256"
    try:
        st = os.lstat(target)
        if stat.S_ISREG(st.st_mode):
            from bench.render.scene_checks import max_mesh_bytes

            data = fileio.read_bounded(target, max(max_mesh_bytes(), 1), "mesh conversion")
            if (
                check.is_file()
                and not check.is_symlink()
                and check.read_text().strip() == hashlib.sha256(data).hexdigest()
            ):
                return target
    except (OSError, UnicodeDecodeError, fileio.InputFileError):
        pass  # missing or damaged: convert again
    part = load_part(mesh_file, units=units, position=position, rotate_deg=rotate, watertight=watertight)
    data = part.export(file_type="ply", encoding="binary")
    folder.mkdir(parents=True, exist_ok=True)
    fileio._write_bytes_atomic(target, data)
    fileio.write_text(check, hashlib.sha256(data).hexdigest() + "\n")
    return target


def expand_xml(path, cache_root=None) -> str | None:
    """An XML scene's text with every ``<shape type="usermesh">`` replaced by a ``ply`` shape.

    A user mesh in XML::

        <shape type="usermesh" id="part">
            <string name="filename" value="part.stl"/>      (any format trimesh reads)
            <string name="units" value="inch"/>              (required: mm, cm, m, inch)
            <vector name="position" x="0" y="0"/>            (optional, mm; z = bottom height)
            <vector name="rotate_deg" x="0" y="0" z="20"/>   (optional, degrees)
            <boolean name="watertight" value="true"/>        (optional: require a closed mesh)
            <bsdf type="diffuse"/>                           (any BSDF, kept as is)
        </shape>

    The posed part is written once as a binary PLY in mm under ``CACHE/usermesh/`` (``cache_root``,
    else :func:`bench.settings.default_cache_dir`), named by a hash of the file's bytes and the
    pose and verified by the hash of the PLY on every use (:func:`_conversion`), and the shape
    becomes a ``ply`` shape with face normals reading it. Every other relative ``filename`` is
    made absolute (the text is loaded with ``mitsuba.load_string``). Returns None when the scene
    has no user mesh.
    """
    import xml.etree.ElementTree as ET

    from bench import settings

    path = Path(path)
    text = path.read_text()
    if f'type="{XML_TYPE}"' not in text:
        return None
    root = ET.fromstring(text)
    for element in root.iter():
        if element.get("name") == "filename" and element.get("value") and element.tag == "string":
            value = Path(element.get("value"))
            if not value.is_absolute():
                element.set("value", str((path.parent / value).resolve()))
    folder = Path(cache_root if cache_root is not None else settings.default_cache_dir()) / CONVERSIONS_DIR
    for shape in root.iter("shape"):
        if shape.get("type") != XML_TYPE:
            continue
        filename = _xml_string(shape, "filename")
        units = _xml_string(shape, "units")
        if not filename or not units:
            raise MeshError(
                f'{path}: a {XML_TYPE} shape needs <string name="filename"> and <string name="units">'
            )
        position = _xml_vector(shape, "position", (0.0, 0.0))
        rotate = _xml_vector(shape, "rotate_deg", (0.0, 0.0, 0.0))
        watertight = (_xml_string(shape, "watertight") or "false").lower() == "true"
        mesh_file = Path(filename)
        if not mesh_file.is_file():
            raise MeshError(f"{mesh_file}: mesh file not found (a {XML_TYPE} shape of {path})")
        pose = (units, position, rotate, watertight)
        try:
            target = _conversion(mesh_file, pose, folder)
        except OSError as exc:
            # An unusable cache costs speed, never the render: convert into a private folder.
            import tempfile

            warnings.warn(
                f"cache {folder} is not usable ({exc.strerror or exc}); converting {mesh_file.name} afresh",
                stacklevel=2,
            )
            target = _conversion(mesh_file, pose, Path(tempfile.mkdtemp(prefix="laserbench-usermesh-")))
        keep = [
            c
            for c in shape
            if c.get("name") not in ("filename", "units", "position", "rotate_deg", "watertight")
        ]
        for child in list(shape):
            shape.remove(child)
        shape.set("type", "ply")
        ET.SubElement(shape, "string", {"name": "filename", "value": str(target)})
        ET.SubElement(shape, "boolean", {"name": "face_normals", "value": "true"})
        for child in keep:
            shape.append(child)
    return ET.tostring(root, encoding="unicode")
