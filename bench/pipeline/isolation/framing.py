"""The wire framing between the runner and its workers: one message = one pickled object.

Pickle protocol 5 with out-of-band buffers: array payloads travel as raw bytes frames, so a
640x480 frame is not copied into the pickle stream. A message is a head frame (a little-endian
uint32 count of buffers, then the pickle) followed by that many buffer frames; the receiver gets
read-only arrays over the received bytes.

Messages (tuples): parent -> worker ``("extract", image, roi, saturation_level, params)`` and
``("stop",)``; worker -> parent ``("ready", pid)``, ``("load_error", status, message, log)`` and
``("done", status, result, seconds, message, log)``.
"""

from __future__ import annotations

import pickle
import struct
from multiprocessing import connection as mp_connection
from typing import Any

__all__ = ["loads", "recv", "recv_frames", "send"]


def send(conn: mp_connection.Connection, obj: Any) -> None:
    """Send ``obj`` as one message (head frame + its out-of-band buffers)."""
    buffers: list[pickle.PickleBuffer] = []
    payload = pickle.dumps(obj, protocol=5, buffer_callback=buffers.append)
    conn.send_bytes(struct.pack("<I", len(buffers)) + payload)
    for buf in buffers:
        conn.send_bytes(buf.raw())


def recv_frames(conn: mp_connection.Connection) -> tuple[bytes, list[bytes]]:
    """The raw frames of the next message (unpickled by :func:`loads`, so a message that cannot be
    unpickled is still consumed whole)."""
    head = conn.recv_bytes()
    (n_buffers,) = struct.unpack_from("<I", head)
    return head, [conn.recv_bytes() for _ in range(n_buffers)]


def loads(head: bytes, buffers: list[bytes]) -> Any:
    """The object of a message's frames."""
    return pickle.loads(memoryview(head)[4:], buffers=buffers)


def recv(conn: mp_connection.Connection) -> Any:
    """Receive and unpickle the next message."""
    return loads(*recv_frames(conn))
