"""Inputs are files, not streams (issue 27, principle 4): `analyze`, `replay` (both modes), `sweep-report` and a
`--scenario` path take regular files only (a device, a FIFO, a socket refused at once, naming it), and a recording is
read through a map, never `read_bytes` of a size nobody checked."""

from __future__ import annotations

import os
import resource
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT

from absorber_ros.paths import InputPathError, check_input_file
from absorber_ros.recording import open_recording
from absorber_ros.recording.errors import McapError


def absorber(*argv: str, timeout: float = 30) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "absorber_ros", *argv], capture_output=True, text=True, env=env,
                       timeout=timeout)
    r.elapsed = time.monotonic() - t0  # type: ignore[attr-defined]
    return r


@pytest.fixture
def specials(tmp_path):
    """A FIFO, a symlink to /dev/zero, a listening Unix socket and a folder."""
    fifo = tmp_path / "run.fifo"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.mcap"
    zero.symlink_to("/dev/zero")
    sock_path = tmp_path / "run.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.bind(str(sock_path))
    sock.listen(1)
    folder = tmp_path / "dir.mcap"
    folder.mkdir()
    yield {"fifo": fifo, "devzero": Path("/dev/zero"), "link": zero, "socket": sock_path, "folder": folder}
    sock.close()


KINDS = {"fifo": "FIFO", "devzero": "device", "link": "device", "socket": "socket", "folder": "directory"}


@pytest.mark.parametrize("kind", list(KINDS))
def test_check_input_file_names_the_kind(specials, kind):
    with pytest.raises(InputPathError, match=KINDS[kind]):
        check_input_file(specials[kind], "RUN.mcap")
    with pytest.raises(McapError, match=KINDS[kind]):
        open_recording(specials[kind])


@pytest.mark.parametrize("argv", [("analyze",), ("analyze", "--json"), ("replay", "--controller", "passive"),
                                  ("replay",)])
@pytest.mark.parametrize("kind", ["fifo", "link", "devzero", "socket"])
def test_commands_refuse_streams_at_once(specials, argv, kind):
    r = absorber(*argv, str(specials[kind]))
    assert r.returncode == 2, r.stderr
    assert KINDS[kind] in r.stderr and "regular file" in r.stderr and "Traceback" not in r.stderr
    assert r.elapsed < 20  # the import of the CLI; the old code read /dev/zero for ever and blocked on the FIFO


def test_scenario_path_that_is_a_fifo_is_refused(specials):
    fifo = specials["fifo"].with_name("s.yaml")
    os.mkfifo(fifo)
    r = absorber("sim", "--scenario", str(fifo))
    assert r.returncode == 2 and "FIFO" in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("name", ["campaign.yaml", "results.parquet"])
def test_sweep_report_refuses_a_fifo_in_the_results(tmp_path, name):
    d = tmp_path / "sweep"
    d.mkdir()
    if name == "results.parquet":
        (d / "campaign.yaml").write_text("fingerprint: x\ncampaign: {base: default, strategies: [passive]}\n")
    os.mkfifo(d / name)
    r = absorber("sweep-report", str(d))
    assert r.returncode == 2 and "FIFO" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_a_large_file_is_mapped_not_read(tmp_path):
    """A 2 GB sparse file that is not MCAP: refused by its first bytes, the process stays small (read_bytes would
    hold the 2 GB)."""
    big = tmp_path / "big.mcap"
    with open(big, "wb") as fh:
        fh.truncate(2 << 30)
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    r = absorber("analyze", str(big))
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    assert r.returncode == 2 and "not an MCAP file" in r.stderr, r.stderr
    assert max(peak_kb, before) < 1_000_000, f"peak RSS {peak_kb} kB"
