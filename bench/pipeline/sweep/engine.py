"""The sweep engine: cells run as Dask tasks (or called directly), resumably, with the results on
the client.

One engine serves every sweep: ``laserbench sweep`` (cells = scene x parameters x seed, see
:mod:`bench.pipeline.sweep.spec` and :mod:`bench.pipeline.sweep.cell`) and the re-exposure
experiments (``experiment exposure`` / ``repeatability``: cells = exposure x seed on one frame,
see :mod:`bench.pipeline.experiments.catalog`). :func:`run_cells` is the one place cells are dispatched.

Why Dask distributed: it already does what a sweep needs from an engine -- a scheduler with a
dashboard, worker processes on one machine (``LocalCluster``) or many (``dask scheduler`` /
``dask worker``), and resubmission of a dead worker's tasks to the others. Home-made pools would
have to re-implement all of it.

What the workers share: nothing but the code. Each cell's result (score rows, a few kB) is
returned to the client, which alone writes the output folder; each worker renders through its own
machine's render cache (``$LASERBENCH_CACHE``, or ``--cache`` if that path exists on every
worker). A shared cache filesystem is optional: it saves re-rendering when a cell moves machines,
but a sweep needs neither NFS nor a common path. Frames (~0.7 MB) never travel; rows do.

Resuming: every finished cell is stored as ``OUT/cells/<key>.json`` (written whole, then renamed)
as soon as its result arrives, with ``finished_unix_s``, the client's wall clock at its arrival.
The key hashes the frame's render-cache key (scene content, parameters, render code, versions,
seed) and the extractor specs with their code, so a re-run skips every cell already done, and an
interrupted sweep (Ctrl-C, a lost client) computes only the rest when started again. The tables
(``sweep.csv``, ``sweep.parquet``, ``sweep.json``) are written only when every cell has a record,
each atomically. Exactly once: a task killed with its worker is re-run by Dask elsewhere; the
client keeps one record per key whatever arrives.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from bench import fileio
from bench.errors import UserInputError
from bench.metrics import score
from bench.pipeline.sweep.cell import cell_task, run_cell

#: Seconds to wait for an external scheduler before giving up.
CONNECT_TIMEOUT_S = 10
#: Folder of per-cell records inside the output folder.
CELLS_DIR = "cells"
#: Columns after the score columns: per-cell timings (s), cache use, where it ran, its error.
TIMING_COLUMNS = ("frame_s", "render_s", "truth_s", "extract_s", "cell_s")
TAIL_COLUMNS = (*TIMING_COLUMNS, "cache", "worker", "error", "cell_key")


class SweepError(UserInputError):
    """The sweep cannot start (unreachable scheduler, unusable output folder): one line."""


# --------------------------------------------------------------------------------- the cluster


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None, workers: int | None = None, *, dashboard: bool = False
) -> Iterator[Any]:
    """A Dask client: on the scheduler at ``scheduler`` (``tcp://HOST:8786``), else on a new
    ``LocalCluster`` of ``workers`` processes (default: the machine's cores), one thread each.

    ``dashboard``: the local cluster serves Dask's dashboard on a free port. Off by default: its
    web stack (bokeh) costs ~1.1 s of every sweep's start-up on 2 cores (measured: a 2-worker
    ``LocalCluster`` up in 1.94 s with it, 0.85 s without), serial time that no worker shares.

    Worker processes are started non-daemonic so extractor plugins can still get their own
    isolated processes (a daemonic process may not have children).
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        _probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError(f"cannot reach the Dask scheduler at {scheduler}: {_one_line(exc)}") from None
        except (MemoryError, Exception) as exc:  # a peer that is not a scheduler, past the probe
            raise SweepError(f"{scheduler} is not a Dask scheduler ({_one_line(exc)})") from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # For the whole life of the cluster: a nanny reads it again when it restarts a dead worker.
    with dask.config.set({"distributed.worker.daemon": False}), _workers_ignore_ctrl_c():
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            # A free port: several sweeps may run side by side.
            dashboard_address=":0" if dashboard else None,
            silence_logs=logging.ERROR,
        )
    with dask.config.set({"distributed.worker.daemon": False}):
        try:
            with Client(cluster) as client:
                yield client
        finally:
            cluster.close()


def _probe_scheduler(address: str) -> None:
    """SweepError at once when nothing listens at a ``tcp://HOST:PORT`` address.

    Dask's client retries a refused connection until its timeout runs out; a refused TCP
    connection is final, so say so without waiting. Other schemes (tls://, inproc://) go to Dask.
    """
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise SweepError(f"bad Dask scheduler address {address!r}: {exc}") from None
    if not host or port is None:
        return
    try:
        sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise SweepError(f"cannot reach the Dask scheduler at {address}: {reason}") from None
    with sock:
        why = _handshake_problem(sock, time.monotonic() + CONNECT_TIMEOUT_S)
    if why is not None:
        raise SweepError(f"{address} is not a Dask scheduler ({why})")


#: Largest first message a Dask scheduler sends (its handshake: a few hundred bytes).
HANDSHAKE_MAX_BYTES = 1 << 20


def _handshake_problem(sock, deadline: float) -> str | None:
    """None when the peer on ``sock`` opens like a Dask scheduler, else what it did instead.

    A Dask listener writes its handshake first, as one message: an 8-byte little-endian length,
    then that many bytes, which begin with the 8-byte count of the message's frames. Dask's own
    client trusts that length (an HTTP server's reply read as one asks for exbibytes) and waits
    for it without limit (a silent server hangs it), so both are checked here, bounded in bytes
    and by ``deadline`` (``time.monotonic()``).
    """
    import struct

    def read(n: int) -> bytes | None:
        data = b""
        while len(data) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            sock.settimeout(left)
            try:
                chunk = sock.recv(n - len(data))
            except (TimeoutError, OSError):
                return None
            if not chunk:
                return data
            data += chunk
        return data

    head = read(8)
    if head is None:
        return f"it sent nothing within {CONNECT_TIMEOUT_S} s"
    if len(head) < 8:
        return "it closed the connection"
    (size,) = struct.unpack("<Q", head)
    if not 8 <= size <= HANDSHAKE_MAX_BYTES:
        return f"its first message does not start like Dask's ({head[:8]!r})"
    body = read(int(size))
    if body is None or len(body) < size:
        return "its first message ended early"
    (frames,) = struct.unpack("<Q", body[:8])
    if not 1 <= frames <= 64 or 8 + 8 * frames > size:
        return "its first message does not hold Dask frames"
    return None


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """Start worker processes with SIGINT ignored (inherited through exec): a Ctrl-C in the
    terminal reaches the whole process group, and only the client should act on it, closing the
    cluster in order; workers interrupted on their own print pages of tracebacks."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def run_cells(
    tasks: Sequence[dict],
    fn: Callable[..., dict],
    *,
    client=None,
    shared: Any = None,
    on_result: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run ``fn(task)`` (or ``fn(task, shared)``) for every task; results in completion order.

    Parameters
    ----------
    tasks : sequence of dict
        Each with a unique ``key`` (str).
    fn : callable
        A module-level function (Dask pickles it by reference) returning a dict with ``key``.
    client : distributed.Client or None
        None: call ``fn`` here, one task after another. Else each task is one Dask task; a task
        whose worker died is re-run by Dask on another worker, and one that keeps killing workers
        (``distributed.scheduler.allowed-failures``) or raises comes back as ``status: "failed"``.
    shared : object
        Passed to every call; on Dask sent to every worker once.
    on_result : callable
        Called with each result as it arrives (the sweep stores it at once).
    """
    out = []

    def deliver(result: dict) -> None:
        out.append(result)
        if on_result:
            on_result(result)

    if client is None:
        for task in tasks:
            deliver(fn(task) if shared is None else fn(task, shared))
        return out
    from distributed import as_completed

    extra = () if shared is None else (client.scatter(shared, broadcast=True, hash=False),)
    by_key = {f"{fn.__name__}-{task['key']}": task for task in tasks}
    futures = [client.submit(fn, task, *extra, key=key, pure=False) for key, task in by_key.items()]
    for future, value in as_completed(futures, with_results=True, raise_errors=False):
        if future.status == "error" or isinstance(value, BaseException):
            task = by_key[future.key]
            error = value if isinstance(value, BaseException) else future.exception()
            deliver(
                {
                    "key": task["key"],
                    "status": "failed",
                    "error": f"{type(error).__name__}: {_one_line(error)}",
                    "rows": [],
                    "timings_s": {},
                    "cache": None,
                    "worker": None,
                }
            )
        else:
            deliver(value)
    return out


# ------------------------------------------------------------------------------------ resuming


class CellStore:
    """Finished cells of one output folder, one JSON file per cell key (written atomically)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def load(self) -> dict[str, dict]:
        found = {}
        if not self.folder.is_dir():
            return found
        for path in self.folder.glob("*.json"):
            try:
                record = json.loads(path.read_text())
            except (OSError, ValueError):
                continue  # an unreadable record is a cell to compute again
            if isinstance(record, dict) and record.get("key") == path.stem:
                found[path.stem] = record
        return found

    def put(self, record: dict) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        fileio.write_json(self.folder / f"{record['key']}.json", record)


def cell_key(frame_key: str, extractors: Sequence[str], code_hashes: dict | None = None) -> str:
    """Key of a scene cell: its frame's cache key and each extractor spec with its code hash
    (``code_hashes``: spec -> hash already computed for this sweep, filled in as computed)."""
    from bench.pipeline.isolation.result_cache import extractor_code_hash

    code_hashes = {} if code_hashes is None else code_hashes
    for text in extractors:
        if text not in code_hashes:
            code_hashes[text] = extractor_code_hash(text)
    parts = [(text, code_hashes[text]) for text in extractors]
    blob = json.dumps({"frame": frame_key, "extractors": parts}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# ------------------------------------------------------------------------------------ the sweep


def sweep_tasks(spec, *, variant: str | None = None, cache: str | None = None) -> list[tuple]:
    """(cell, task) for every cell of ``spec``, keys computed here without importing Mitsuba."""
    from bench.pipeline.frames.frame import frame_key
    from bench.render import scene as scenes
    from bench.render.mitsuba_env import default_variant

    variant = variant or default_variant()
    out = []
    code_hashes: dict = {}  # each extractor's code hashed once a sweep, not once a cell
    for cell in spec.cells():
        source = scenes.resolve(cell.scene)
        params = {k: v for k, v in cell.params.items() if k != "spp"}
        fkey = frame_key(source, variant=variant, spp=cell.params.get("spp"), seed=cell.seed, params=params)
        key = cell_key(fkey, spec.extractors, code_hashes)
        out.append((cell, cell_task(cell, extractors=spec.extractors, variant=variant, cache=cache, key=key)))
    return out


def sweep_columns(spec) -> list[str]:
    """Header of sweep.csv: scene, each parameter, seed, the score columns, timings, provenance."""
    return ["scene", *spec.parameters, "seed", *score.SCORE_COLUMNS[1:], *TAIL_COLUMNS]


def sweep_rows(spec, pairs: Sequence[tuple], records: dict[str, dict]) -> list[dict]:
    """One row per cell x extractor x segment, in the spec's cell order.

    A failed cell gives one row per extractor and segment that every frame has (status
    ``cell_failed``, metrics empty) carrying the cell's error, so it shows in the table as well as
    in sweep.json.
    """
    from bench.model.truthtable import SEGMENTS

    columns = sweep_columns(spec)
    rows = []
    for cell, task in pairs:
        record = records[task["key"]]
        base = {"scene": cell.scene, **{k: cell.params.get(k) for k in spec.parameters}, "seed": cell.seed}
        t = record.get("timings_s") or {}
        tail = {f"{k}_s": t.get(k, math.nan) for k in ("frame", "render", "truth", "extract", "cell")}
        tail.update(
            cache=record.get("cache"),
            worker=record.get("worker"),
            error=record.get("error"),
            cell_key=task["key"],
        )
        score_rows = record.get("rows") or []
        if record.get("status") != "ok":
            blank = dict.fromkeys(score.SCORE_COLUMNS[1:])
            score_rows = [
                {**blank, "extractor": e, "status": "cell_failed", "segment": s}
                for e in spec.extractors
                for s in SEGMENTS
                if s != "edge"  # scored only where a frame has step edges; a failed cell has no frame
            ]
        for r in score_rows:
            row = {**base, **{k: r.get(k) for k in score.SCORE_COLUMNS[1:]}, **tail}
            rows.append({k: row.get(k) for k in columns})
    return rows


def write_parquet(path: Path, rows: list[dict], columns: list[str]) -> Path:
    """The table as Parquet (pyarrow: typed columns, read by pandas, polars, DuckDB), atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {c: [r[c] for r in rows] for c in columns}
    table = pa.table({c: pa.array(v, from_pandas=True) for c, v in data.items()})
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _worker_machines(client) -> list[dict]:
    """The distinct machines of the cluster's workers (node, cpus, system), with worker counts."""
    from bench.provenance import machine

    seen: dict[str, dict] = {}
    for m in client.run(machine).values():
        entry = seen.setdefault(m["node"], {**m, "workers": 0})
        entry["workers"] += 1
    return list(seen.values())


def _dependency_versions() -> dict:
    from bench.provenance import versions

    return versions("dask", "distributed", "pyarrow")


def run_sweep(
    spec,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    variant: str | None = None,
    cache: str | None = None,
    on_start: Callable[[dict], None] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    client=None,
    dashboard: bool = False,
) -> tuple[dict, list[dict]]:
    """Run every cell of ``spec`` not yet done in ``out``; write the tables; return them.

    Parameters
    ----------
    spec : bench.pipeline.sweep.spec.SweepSpec
    out : Path
        Output folder; ``out/cells/`` holds the per-cell records that make a sweep resumable.
    scheduler, workers
        See :func:`dask_client`. ``workers=0`` runs the cells in this process (no Dask).
    variant, cache
        Mitsuba variant (default: this machine's) and render cache folder (default: each worker's).
    on_start(info), on_progress(done, total)
        Called with the cluster's description (dashboard, workers) before the first cell, and
        after every finished cell (``done`` counts cells done before this run too).
    client
        An existing Dask client to use instead of starting one (tests, benchmarks).
    dashboard
        Serve the local cluster's dashboard (:func:`dask_client`).

    Returns
    -------
    summary : dict
        The content of sweep.json.
    rows : list of dict
        The rows of sweep.csv (:func:`sweep_columns`).
    """
    from bench.provenance import machine

    t_start = time.perf_counter()
    pairs = sweep_tasks(spec, variant=variant, cache=cache)
    store = CellStore(Path(out) / CELLS_DIR)
    wanted = {task["key"] for _, task in pairs}
    records = {k: r for k, r in store.load().items() if k in wanted and r.get("status") == "ok"}
    todo = [task for _, task in pairs if task["key"] not in records]
    total = len(pairs)
    done = [len(records)]
    info = {"scheduler": scheduler, "dashboard": None, "workers": 0}

    def on_result(record: dict) -> None:
        if record["key"] in records and records[record["key"]].get("status") == "ok":
            return  # a duplicate delivery: exactly one record per cell
        # When the client got the cell (Unix s, this machine's clock: one clock for every worker),
        # so the perf harness can split a run into start-up and steady state. In no table or key.
        record = {**record, "finished_unix_s": time.time()}
        records[record["key"]] = record
        store.put(record)
        done[0] += 1
        if on_progress:
            on_progress(done[0], total)

    def writable() -> None:
        try:
            fileio.writable_dir(out)
        except ValueError as exc:
            raise SweepError(str(exc)) from None

    if todo and (client is not None or workers != 0):
        with contextlib.ExitStack() as stack:
            if client is None:  # connect first: an unreachable scheduler leaves nothing written
                client = stack.enter_context(dask_client(scheduler, workers, dashboard=dashboard))
            writable()
            info.update(
                scheduler=client.scheduler.address,
                # A local cluster serves one only when asked (dask_client); a scheduler has its own.
                dashboard=client.dashboard_link if dashboard or scheduler else None,
                workers=len(client.scheduler_info()["workers"]),
                machines=_worker_machines(client),
            )
            if on_start:
                on_start(info)
            if on_progress:
                on_progress(done[0], total)
            run_cells(todo, run_cell, client=client, on_result=on_result)
    else:
        writable()
        if on_start:
            on_start(info)
        run_cells(todo, run_cell, on_result=on_result)

    columns = sweep_columns(spec)
    rows = sweep_rows(spec, pairs, records)
    out = Path(out)
    failed = [
        {"cell": cell.label, "key": task["key"], "error": records[task["key"]].get("error")}
        for cell, task in pairs
        if records[task["key"]].get("status") != "ok"
    ]
    workers_seen = sorted({r.get("worker") for r in records.values() if r.get("worker")})
    summary = {
        "spec": {"path": str(spec.path), "document": spec.raw},
        "parameters": list(spec.parameters),
        "swept": list(spec.swept),
        "extractors": list(spec.extractors),
        "variant": pairs[0][1]["variant"] if pairs else variant,
        "versions": _dependency_versions(),
        "client": machine(),
        "cluster": info,
        "workers_seen": workers_seen,
        "cells": {
            "total": total,
            "done": total - len(failed),
            "failed": len(failed),
            "computed_now": len(todo),
            "reused": total - len(todo),
        },
        "failed": failed,
        "wall_s": time.perf_counter() - t_start,
    }
    fileio.write_csv_rows(out / "sweep.csv", columns, rows)
    write_parquet(out / "sweep.parquet", rows, columns)
    fileio.write_json(out / "sweep.json", summary)
    return summary, rows
