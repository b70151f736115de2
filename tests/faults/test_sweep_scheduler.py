"""`absorber sweep --scheduler ADDRESS` where ADDRESS is not a Dask scheduler (a web server, a silent acceptor, a
server sending garbage) is refused within the connect timeout, naming `--scheduler`, nothing run (issue 27,
principle 6: before, silent for minutes or a 3 EiB allocation error)."""

from __future__ import annotations

import http.server
import os
import socket
import subprocess
import sys
import threading
import time

import pytest
from conftest import ROOT

from absorber_ros.campaign.runner import CONNECT_TIMEOUT_S

SPEC = "set: {control.step: 5.0e-4}\naxes: {impact.mass: [4.0, 5.0]}\nstrategies: [passive]\n"


@pytest.fixture
def web():
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    yield f"tcp://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()


@pytest.fixture
def silent():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)  # the kernel accepts the connections; nobody ever speaks
    yield f"tcp://127.0.0.1:{s.getsockname()[1]}"
    s.close()


@pytest.fixture
def chatty():
    """Answers every connection with 8 bytes that read as a 3 EiB frame length."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(8)
    stop = threading.Event()

    def serve():
        s.settimeout(0.2)
        while not stop.is_set():
            try:
                c, _ = s.accept()
            except OSError:
                continue
            c.sendall(b"\x00\x00\x00\x00\x00\x00\x00\x30garbage")
            time.sleep(0.5)
            c.close()

    threading.Thread(target=serve, daemon=True).start()
    yield f"tcp://127.0.0.1:{s.getsockname()[1]}"
    stop.set()
    s.close()


@pytest.mark.parametrize("server", ["web", "silent", "chatty"])
def test_not_a_scheduler_is_refused_in_time(tmp_path, request, server):
    address = request.getfixturevalue(server)
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "sweep", str(spec), "--out", str(out), "--scheduler",
                        address, "--quiet"], capture_output=True, text=True, env=env, timeout=120)
    took = time.monotonic() - t0
    assert r.returncode == 2, r.stderr
    assert "`--scheduler`" in r.stderr and "not a Dask scheduler" in r.stderr and "Traceback" not in r.stderr
    assert took < CONNECT_TIMEOUT_S + 15, took  # the CLI's imports and start-up, plus at most the connect timeout
    assert not out.exists()


def test_a_real_scheduler_passes_the_probe():
    from distributed import LocalCluster

    from absorber_ros.campaign.runner import probe_scheduler

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", dashboard_address=":0") as c:
        probe_scheduler(c.scheduler_address, "--scheduler")
