"""Dask addresses (issue 12): whatever is at the address, a sweep ends within ~15 s in one line and writes nothing.

Real servers on loopback: a closed port, Python's HTTP server (it waits for a request: the Client hung
for over a minute), a server that answers at once with an HTTP reply (read as a frame length it is
exabytes: the Client tried to allocate them), and a real Dask scheduler with no workers.
"""

import socket
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer

import pytest

LIMIT_S = 15


def _free_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class _Quiet(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture
def http_server():
    server = HTTPServer(("127.0.0.1", 0), _Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


@pytest.fixture
def eager_http_server():
    """Answers every connection at once with an HTTP error, as a web server does to Dask's handshake."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    listener.settimeout(0.2)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except OSError:
                continue
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    stop.set()
    thread.join()
    listener.close()


@pytest.fixture
def scheduler_without_workers():
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_every_kind_of_bad_address_ends_in_one_line_within_15_s(tmp_path, http_server, eager_http_server,
                                                                 scheduler_without_workers):
    cases = {
        "nonsense://x": "not a Dask scheduler address",
        "tcp://127.0.0.1": "missing port",
        "tcp://127.0.0.1:99999": "not a Dask scheduler address",
        f"tcp://127.0.0.1:{_free_port()}": "cannot reach a Dask scheduler there",
        http_server: "said nothing within",
        eager_http_server: "not in Dask's protocol",
        scheduler_without_workers: "has no workers",
    }
    start = time.perf_counter()
    procs = {address: subprocess.Popen(
        [sys.executable, "-m", "sandbox", "sweep", "smoke", "--ratios", "0.5,3", "--seeds", "1", "--dask", address,
         "--out", str(tmp_path / f"out{n}" / "sweep"), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True) for n, address in enumerate(cases)}
    for address, proc in procs.items():
        try:
            _, stderr = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            pytest.fail(f"--dask {address}: still running after 60 s")
        lines = stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in stderr, (address, stderr)
        assert lines[0].startswith(f"sandbox: error: --dask {address}: ") and cases[address] in lines[0], lines[0]
    # all of them ran at once on 2 cores; each alone takes a few seconds (the scheduler case ~7 s)
    assert time.perf_counter() - start < 2 * LIMIT_S
    assert not list(tmp_path.iterdir()), "nothing may be written"
