"""Wrong-kind or unwritable output paths exit 2 with a clear message before anything runs or is written:
`sim --trace`, `compare --out`, `analyze --out`, `analyze --recover` (and `--recover` onto its own input)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from conftest import ROOT, scenario
from faults_support import cli, unwritable_dir
from test_recording_support import write_sim_recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("outs") / "run.mcap"
    write_sim_recording(path, scenario("default"))
    return path


def absorber(*argv: str, cwd=None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "absorber_ros", *argv], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=120)


def refused(r: subprocess.CompletedProcess | tuple[int, str, str], *texts: str) -> None:
    rc, out, err = (r.returncode, r.stdout, r.stderr) if isinstance(r, subprocess.CompletedProcess) else r
    assert rc == 2, (rc, out[-500:], err[-2000:])
    assert "Traceback" not in err and out == ""
    for t in texts:
        assert t in err, err


def listing(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def test_sim_trace_onto_a_folder_or_unwritable(tmp_path, capsys):
    refused(absorber("sim", "--trace", str(tmp_path)), f"`--trace {tmp_path}`: is a folder; give a file name")
    ro = unwritable_dir(tmp_path)
    refused(cli(capsys, "sim", "--trace", str(ro / "t.csv")), "--trace", "not writable")
    assert listing(tmp_path) == ([] if ro.parent != tmp_path else ["ro"])


def test_sim_trace_creates_its_folder(tmp_path, capsys):
    rc, _out, err = cli(capsys, "sim", "--scenario", "default", "--controller", "passive", "--trace",
                        str(tmp_path / "a" / "t.csv"))
    assert rc == 0, err
    assert (tmp_path / "a" / "t.csv").read_text().startswith("t,u,v,a,")


def test_compare_out_onto_a_file(tmp_path):
    f = tmp_path / "figs.png"
    f.write_bytes(b"old")
    refused(absorber("compare", "--out", str(f)), f"`--out {f}`: is an existing file; give a folder")
    assert f.read_bytes() == b"old"


def test_analyze_out_and_recover_wrong_kind(recording, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    refused(absorber("analyze", str(recording), "--out", str(f)), "`--out", "is an existing file")
    refused(cli(capsys, "analyze", str(recording), "--out", str(f / "sub")), "is a file, so no folder can be created")
    refused(cli(capsys, "analyze", str(recording), "--recover", str(tmp_path)), "`--recover", "is a folder")
    ro = unwritable_dir(tmp_path)
    refused(cli(capsys, "analyze", str(recording), "--out", str(ro / "figs")), "not writable")
    refused(cli(capsys, "analyze", str(recording), "--recover", str(ro / "fixed.mcap")), "not writable")
    assert listing(tmp_path) == sorted(["file"] + (["ro"] if ro.parent == tmp_path else []))


def test_recover_onto_its_own_input_is_refused(recording, tmp_path, capsys):
    before = recording.read_bytes()
    link = tmp_path / "link.mcap"
    link.symlink_to(recording)
    refused(absorber("analyze", str(recording), "--recover", str(recording)), "is the input file")
    for target in (link, recording.parent / "." / recording.name):
        refused(cli(capsys, "analyze", str(recording), "--recover", str(target)), "is the input file")
    assert recording.read_bytes() == before


def test_a_disk_that_refuses_the_write_mid_command_is_a_message_not_a_traceback(tmp_path):
    """The process may not write files above 4 KB (RLIMIT_FSIZE: the write fails with EFBIG, as a full disk's
    does with ENOSPC): `absorber sim --trace` exits 1 naming the file (the check before the run passed)."""
    import resource

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    trace = tmp_path / "trace.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--scenario", "default", "--trace", str(trace)],
                       capture_output=True, text=True, env=env, timeout=120, preexec_fn=small_files)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert f"absorber sim: error: {trace}: File too large" in r.stderr, r.stderr
