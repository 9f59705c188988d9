"""Choosing the Mitsuba variant and checking the Dr.Jit backend before first use.

A Dr.Jit LLVM backend linked against an old libLLVM (< 16, e.g. Debian 12's default 15) aborts the
whole process at the first kernel, so the backend is probed in a child process first and a bad
one becomes a one-line fix instead of a crash. Variant precedence: ``--variant`` option, then the
``LASERBENCH_VARIANT`` environment variable, then ``cuda_ad_mono`` when a GPU works, else
``llvm_ad_mono`` (the laser is monochromatic; a scene that needs colour asks for ``*_rgb``).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import sys
import threading

from bench import settings

DEFAULT_CPU_VARIANT = "llvm_ad_mono"
DEFAULT_GPU_VARIANT = "cuda_ad_mono"
ENV_VAR = settings.VARIANT

LLVM_FIX = (
    "Dr.Jit's LLVM backend needs libLLVM >= 16: install it with 'apt-get install -y libllvm19' "
    "(or point DRJIT_LIBLLVM_PATH at a libLLVM.so of version >= 16)"
)
CUDA_FIX = "the CUDA backend is unavailable (no NVIDIA GPU/driver); use an llvm_ad_* variant"


class BackendError(RuntimeError):
    """The requested Dr.Jit backend cannot run on this machine (message is a one-line fix)."""


_PROBE = """
import sys
import drjit as dr
backend = sys.argv[1]
if backend == "cuda":
    from drjit.cuda import Float
else:
    from drjit.llvm import Float
x = dr.arange(Float, 16)
# fminimum/fmaximum are what an old libLLVM cannot select.
y = dr.minimum(x, 3.0) + dr.maximum(x, 2.0)
print(dr.sum(y))
"""


#: Probes started ahead of need (:func:`start_probe`), and the answers, by backend.
_started: dict[str, subprocess.Popen] = {}
_answers: dict[str, tuple[bool, str]] = {}


def _probe_process(backend: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", _PROBE, backend],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )


def start_probe() -> None:
    """Start probing the default variant's backend in a child process now, so that
    :func:`probe_backend` only collects the answer (the child's ~0.15 s overlaps the caller's
    imports). Nothing is started when a GPU may be present (choosing the variant probes it) or
    the answer is known."""
    variant = settings.variant()
    if variant is None and _gpu_driver_present():
        return
    backend = (variant or DEFAULT_CPU_VARIANT).split("_", 1)[0]
    if backend in ("llvm", "cuda") and backend not in _started and backend not in _answers:
        try:
            _started[backend] = _probe_process(backend)
        except OSError:
            return  # probe_backend starts it again and reports what is wrong
        if len(_started) == 1:
            atexit.register(_reap_started)


def _reap_started() -> None:
    """End probes nobody collected (a command that stopped early)."""
    for proc in _started.values():
        proc.kill()
        proc.communicate()
    _started.clear()


def probe_backend(backend: str) -> tuple[bool, str]:
    """Run a tiny kernel for ``backend`` ('llvm' or 'cuda') in a child process (or collect the
    one :func:`start_probe` started).

    Returns (ok, last line of the child's error output). Cached per process.
    """
    if backend in _answers:
        return _answers[backend]
    proc = _started.pop(backend, None) or _probe_process(backend)
    try:
        _, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        return False, "the backend probe timed out"
    if proc.returncode == -signal.SIGINT:  # Ctrl-C reached the probe too: the user's, not the backend's
        raise KeyboardInterrupt
    tail = (stderr.strip().splitlines() or [""])[-1]
    _answers[backend] = (proc.returncode == 0, tail)
    return _answers[backend]


def gpu_available() -> bool:
    """True when a CUDA device answers (checked cheaply via nvidia-smi, then a probe)."""
    return _gpu_driver_present() and probe_backend("cuda")[0]


def _gpu_driver_present() -> bool:
    """True when an NVIDIA driver may be installed (cheap: no probe)."""
    from shutil import which

    return which("nvidia-smi") is not None or os.path.exists("/dev/nvidiactl")


def default_variant() -> str:
    """The variant to use when the user gives none (environment variable, GPU, CPU)."""
    env = settings.variant()
    if env:
        return env
    return DEFAULT_GPU_VARIANT if gpu_available() else DEFAULT_CPU_VARIANT


def ensure_variant(requested: str | None = None) -> str:
    """Probe the backend, set the Mitsuba variant and register the bench's plugins.

    Raises ``BackendError`` (one line) when the variant is unknown or its backend cannot run.
    """
    variant = requested or default_variant()
    backend = variant.split("_", 1)[0]
    # Probe before Mitsuba is imported: importing it (after ``import bench``) already selects a
    # variant, and a broken backend must be caught before anything can launch a kernel.
    if backend in ("llvm", "cuda"):
        ok, tail = probe_backend(backend)
        if not ok:
            raise BackendError((LLVM_FIX if backend == "llvm" else CUDA_FIX) + f" [{_clip(tail)}]")
    with _interrupts_deferred():
        return _set_variant(variant, backend)


def _clip(text: str, limit: int = 200) -> str:
    """``text`` cut to ``limit`` characters at its end, never mid-word (an exception's type and
    the start of its message are what a user needs: "RuntimeError: ...", not "ntimeError: ...")."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    return text[:limit].rsplit(" ", 1)[0] + " ..."


@contextlib.contextmanager
def _interrupts_deferred():
    """Hold Ctrl-C while Mitsuba loads, then raise it: a KeyboardInterrupt inside the import of its
    C++ modules escapes their initialisation and aborts the process (SIGABRT, a traceback)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda number, frame: caught.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _set_variant(variant: str, backend: str) -> str:
    import mitsuba as mi

    # The bench's plugins read Dr.Jit arrays (laser power, sensor state): scalar_* cannot run them,
    # so only JIT variants are offered.
    jit = [v for v in mi.variants() if v.split("_", 1)[0] in ("llvm", "cuda")]
    if variant not in mi.variants():
        # Only what would run here: a cuda_* variant without a working GPU is refused next.
        usable = [v for v in jit if not v.startswith("cuda_") or gpu_available()]
        raise BackendError(f"unknown variant '{variant}'; available: {', '.join(usable)}")
    if backend not in ("llvm", "cuda"):
        raise BackendError(f"variant '{variant}' is not a Dr.Jit JIT variant; use one of: {', '.join(jit)}")
    if mi.variant() != variant:
        mi.set_variant(variant)
    from bench.render import plugins

    plugins.register()
    return variant
