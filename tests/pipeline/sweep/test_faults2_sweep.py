"""Second fault campaign (issue 25), sweep side: a huge grid refused from its axes, unbounded spec
files refused, extractor parameters checked with the spec, a non-Dask scheduler named as such."""

import socket
import threading
import time

import pytest

from bench.pipeline.sweep import engine, spec


def _huge(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(
        'scenes = ["textbook_profile"]\nextractors = ["cog"]\nseeds = ' + str(list(range(1000)))
        + "\n[grid]\npeak = " + str([float(v) for v in range(100, 1100)])
        + "\nsigma_px = " + str([1 + v / 1000 for v in range(1000)]) + "\n"
    )  # fmt: skip
    return path


def test_a_billion_cell_grid_is_refused_at_once(tmp_path):
    t = time.perf_counter()
    with pytest.raises(spec.SweepSpecError, match=r"1e\+09 cells, over the limit of 100000"):
        spec.load_spec(_huge(tmp_path))
    assert time.perf_counter() - t < 10


def test_a_spec_that_is_not_a_regular_file_is_refused():
    with pytest.raises(spec.SweepSpecError, match="not a regular file"):
        spec.load_spec("/dev/zero")


def test_an_unknown_extractor_parameter_fails_with_the_spec(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('scenes = ["textbook_profile"]\nextractors = ["cog[nosuch=1]"]\nseeds = [0]\n')
    with pytest.raises(spec.SweepSpecError, match="nosuch"):
        spec.load_spec(path)
    path.write_text('scenes = ["textbook_profile"]\nextractors = ["cog[threshold=-1]"]\nseeds = [0]\n')
    with pytest.raises(spec.SweepSpecError, match="threshold"):
        spec.load_spec(path)


def _serve(reply: bytes | None):
    """A TCP server on 127.0.0.1 that sends ``reply`` after the client's first bytes (HTTP-like),
    or nothing at all (None); returns (address, stop)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    stop = threading.Event()

    def loop():
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except OSError:
                continue
            with conn:
                if reply is not None:
                    conn.settimeout(2)
                    try:
                        conn.recv(1024)
                    except OSError:
                        pass
                    conn.sendall(reply)
                stop.wait(3)

    threading.Thread(target=loop, daemon=True).start()
    return f"tcp://127.0.0.1:{srv.getsockname()[1]}", stop


@pytest.mark.parametrize("reply", [b"HTTP/1.0 400 Bad request\r\n\r\n", None], ids=["http", "silent"])
def test_a_scheduler_address_that_is_not_dask_fails_within_the_timeout(reply, monkeypatch):
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1)
    address, stop = _serve(reply)
    t = time.perf_counter()
    try:
        with pytest.raises(engine.SweepError, match="not a Dask scheduler"):
            engine._probe_scheduler(address)
    finally:
        stop.set()
    assert time.perf_counter() - t < 5


def test_a_server_that_speaks_first_but_not_dask_is_refused(monkeypatch):
    monkeypatch.setattr(engine, "CONNECT_TIMEOUT_S", 1)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()

    def greet():
        conn, _ = srv.accept()
        with conn:
            conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n")
            time.sleep(1)

    threading.Thread(target=greet, daemon=True).start()
    with pytest.raises(engine.SweepError, match="not a Dask scheduler"):
        engine._probe_scheduler(f"tcp://127.0.0.1:{srv.getsockname()[1]}")
    srv.close()


def test_a_second_sweep_into_a_folder_in_use_is_refused_and_writes_nothing(tmp_path):
    from bench import fileio
    from tests.helpers.cli import assert_clean_failure, laserbench_inprocess

    path = tmp_path / "s.toml"
    path.write_text('scenes = ["textbook_profile"]\nextractors = ["cog"]\nseeds = [0]\n')
    out = tmp_path / "out"
    out.mkdir()
    with fileio.folder_lock(out, "sweep"):  # the first sweep, still running
        rc, stdout, err = laserbench_inprocess("sweep", path, "--out", out)
        assert rc == 2
        assert_clean_failure(rc, stdout, err, str(out), "in use by another sweep")
        assert list(out.iterdir()) == []
    with fileio.folder_lock(out, "sweep"):  # released with its holder: free again
        pass
