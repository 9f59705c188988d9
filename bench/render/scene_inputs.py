"""The files a scene reads, recorded while it loads, so its cache key covers them and nothing else.

A scene's content is more than its own file: XML scenes include other XML files and name PLY/OBJ
meshes and textures; Python scenes import helper modules and open mesh files themselves
(``trimesh.load("parts/part.stl")``). No hand-written list can know these, so they are recorded:

- XML: every ``<include filename=...>`` (recursively) and every ``filename`` string property,
  resolved against the including file's folder as Mitsuba's file resolver does.
- Python: every file opened while the module runs and its ``scene()`` is called (a process-wide
  audit hook on ``open`` events, active only inside :func:`recording`), every ``filename`` in the
  returned dictionary, and the user modules the scene module reaches through its globals (modules
  imported in an earlier load of the same process are not opened again, so they are found there).

Files of the Python installation (stdlib, site-packages) and of the bench package itself are not
scene inputs: package versions and the render-code hash cover them. A manifest maps each input's
path, relative to the scene file's folder (no absolute machine paths in results), to its sha256.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import sysconfig
import threading
import types
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator
from pathlib import Path

_BENCH_DIR = Path(__file__).resolve().parents[1]
_state = threading.local()
_hook_installed = False


def _system_roots() -> tuple[str, ...]:
    """Folders whose files belong to the Python installation, not to a scene."""
    roots = {sys.prefix, sys.base_prefix, sys.exec_prefix}
    for key in ("stdlib", "platstdlib", "purelib", "platlib"):
        with contextlib.suppress(KeyError):
            roots.add(sysconfig.get_paths()[key])
    roots.update(p for p in sys.path if "site-packages" in p or "dist-packages" in p)
    return tuple(os.path.realpath(r) + os.sep for r in roots if r)


def is_scene_input(path: str | os.PathLike) -> bool:
    """True for a regular file that is neither part of the Python installation nor of the bench."""
    real = os.path.realpath(path)
    if real.endswith((".pyc", ".pyo")) or not os.path.isfile(real):
        return False
    if real.startswith(str(_BENCH_DIR) + os.sep):
        return False
    return not real.startswith(_system_roots()) and not real.startswith(("/proc/", "/sys/", "/dev/"))


def _beside(path: str, base: Path) -> bool:
    real = os.path.realpath(path)
    return real.startswith(str(base) + os.sep) and os.path.isfile(real) and not real.endswith(".pyc")


def _on_audit(event: str, args: tuple) -> None:
    found = getattr(_state, "found", None)
    if found is None or event != "open" or not args:
        return
    path, mode = args[0], args[1] if len(args) > 1 else "r"
    if isinstance(mode, str) and any(c in mode for c in "wax+"):
        return  # written, not read
    if isinstance(path, str | bytes | os.PathLike) and not isinstance(path, int):
        found.add(os.fsdecode(path))


@contextlib.contextmanager
def recording() -> Iterator[set[str]]:
    """Collect the paths of files opened for reading in this thread while the block runs.

    The audit hook stays installed for the process (hooks cannot be removed) but does nothing
    outside a ``recording`` block.
    """
    global _hook_installed
    if not _hook_installed:
        sys.addaudithook(_on_audit)
        _hook_installed = True
    outer = getattr(_state, "found", None)
    _state.found = set()
    try:
        yield _state.found
    finally:
        inner, _state.found = _state.found, outer
        if outer is not None:
            outer.update(inner)


def module_files(module: types.ModuleType) -> set[str]:
    """Source files of the user modules ``module`` reaches through its globals, transitively
    (imported modules, and the modules that define imported functions and classes)."""
    seen_modules: set[str] = set()
    files: set[str] = set()
    stack = [module]
    while stack:
        mod = stack.pop()
        if mod.__name__ in seen_modules:
            continue
        seen_modules.add(mod.__name__)
        for value in list(vars(mod).values()):
            target = value if isinstance(value, types.ModuleType) else None
            if target is None and isinstance(value, type | types.FunctionType):
                target = sys.modules.get(getattr(value, "__module__", "") or "")
            source = getattr(target, "__file__", None) if target is not None else None
            if source and target.__name__ not in seen_modules and is_scene_input(source):
                files.add(os.path.realpath(source))
                stack.append(target)
    return files


def dict_filenames(scene_dict) -> set[str]:
    """``filename`` entries anywhere in a ``mitsuba.load_dict`` dictionary (meshes, textures)."""
    out: set[str] = set()
    stack = [scene_dict]
    while stack:
        node = stack.pop()
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "filename" and isinstance(value, str | os.PathLike):
                    out.add(os.path.abspath(os.fspath(value)))
                else:
                    stack.append(value)
        elif isinstance(node, list | tuple):
            stack.extend(node)
    return out


def xml_files(path: Path) -> set[str]:
    """The XML scene, the files it includes (recursively) and every file named by a ``filename``
    property, each resolved against the folder of the file that names it. Unparsable XML adds
    nothing here (loading reports it)."""
    out: set[str] = set()
    stack = [Path(path).resolve()]
    while stack:
        current = stack.pop()
        if str(current) in out or not current.is_file():
            continue
        out.add(str(current))
        try:
            root = ET.parse(current).getroot()
        except (ET.ParseError, OSError):
            continue
        for element in root.iter():
            if element.tag == "include" and element.get("filename"):
                stack.append((current.parent / element.get("filename")).resolve())
            elif element.get("name") == "filename" and element.get("value"):
                named = (current.parent / element.get("value")).resolve()
                if named.suffix.lower() == ".xml":
                    stack.append(named)
                else:
                    out.add(str(named))
    return out


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def manifest(scene_file: Path, paths: Iterable[str]) -> dict[str, str]:
    """``{path relative to the scene's folder: sha256}`` of the scene's inputs (scene file included),
    sorted; files that do not exist (a name Mitsuba would reject) are left to the loader."""
    base = Path(scene_file).resolve().parent
    # Beside the scene (its meshes, helpers) counts even when the scene itself is installed.
    files = {os.path.realpath(p) for p in paths if _beside(p, base) or is_scene_input(p)}
    files.add(str(Path(scene_file).resolve()))
    out = {}
    for real in sorted(files):
        with contextlib.suppress(OSError):
            out[Path(os.path.relpath(real, base)).as_posix()] = sha256_file(real)
    return dict(sorted(out.items()))


def manifest_is_current(scene_file: Path, recorded: dict | None) -> bool:
    """True when every input in ``recorded`` still has the digest it had (a cached frame is fresh)."""
    if not isinstance(recorded, dict) or not recorded:
        return False
    base = Path(scene_file).resolve().parent
    for rel, digest in recorded.items():
        try:
            if sha256_file(base / rel) != digest:
                return False
        except OSError:
            return False
    return True


def manifest_digest(recorded: dict) -> str:
    """One hash of a manifest (part of the scene hash and of extractor result keys)."""
    h = hashlib.sha256()
    for rel, digest in sorted(recorded.items()):
        h.update(f"{rel}\0{digest}\n".encode())
    return h.hexdigest()[:16]
