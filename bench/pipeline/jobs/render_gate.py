"""When a scan's writer thread may take up a frame's jobs: once the next frame's render is launched.

A scan frame is traced on the main thread in phases: the ray-cast truth (numpy and small Dr.Jit
launches, which hold the interpreter lock most of the time), the tracing of the render (Python,
holding it) and the render's kernels (which release it). The writer thread's jobs for the
previous frame (exposure, cache store, extraction, measurements) are numpy and Python too. Run
during the truth, the two threads take turns on the lock and the truth stretches (measured on
profile_target: ~25 ms a frame in a scan against ~13 ms alone); run during the render's tracing,
its laser windows took 1.4 ms a call instead of 0.4 ms and its three launches 8.6 ms instead of
6.6 ms. Run while the kernels execute they only share the cores. :class:`RenderGate` holds the
writer back until the main thread says the render is launched (``radiance.render_windowed``'s
``on_launched``; a band render opens it as it starts).
"""

from __future__ import annotations

import threading


class RenderGate:
    """A counter of the frames whose render has begun, that the writer thread waits on.

    The main thread calls :meth:`begin` (frame k's render starts, or frame k came from the cache)
    and :meth:`open_all` when the loop ends, normally or not; the writer calls :meth:`wait` before
    frame k's first job.
    """

    def __init__(self):
        self._begun = -1
        self._all = False
        self._changed = threading.Condition()

    def begin(self, frame: int) -> None:
        """Frame ``frame``'s render has begun (a frame read from the cache counts as rendered)."""
        with self._changed:
            self._begun = max(self._begun, frame)
            self._changed.notify_all()

    def open_all(self) -> None:
        """No more renders: every waiting and later job goes ahead."""
        with self._changed:
            self._all = True
            self._changed.notify_all()

    def wait(self, frame: int) -> None:
        """Block until frame ``frame + 1``'s render has begun, or the gate is open."""
        with self._changed:
            self._changed.wait_for(lambda: self._all or self._begun > frame)
