"""`absorber analyze` on what goes wrong in practice: a damaged chunk costs only that chunk, malformed
messages are skipped and counted, and a run that did not complete exits 3 with `complete: false` and why."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from faults_support import cli, write_run
from mcap.reader import make_reader
from test_recording_support import TOPIC_TYPES, TS, cdr

from absorber_ros.recording import open_recording
from absorber_ros.recording.reader import _records_of
from absorber_ros.topics import NS

COMMAND = f"{NS}/valve/command"
TRUTH = f"{NS}/truth"


def analyze(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", *argv], capture_output=True, text=True,
                          env=env, timeout=120)


@pytest.fixture(scope="module")
def damaged(tmp_path_factory):
    """A complete recording with one byte flipped in the middle of its second chunk."""
    d = tmp_path_factory.mktemp("dmg")
    good = d / "good.mcap"
    write_run(good)
    raw = bytearray(good.read_bytes())
    with open(good, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 8
    c2 = chunks[1]
    in_c2 = sum(1 for r in _records_of(bytes(raw[c2.chunk_start_offset:c2.chunk_start_offset + c2.chunk_length]))
                if type(r).__name__ == "Message")
    raw[c2.chunk_start_offset + c2.chunk_length // 2] ^= 0xFF
    bad = d / "bad.mcap"
    bad.write_bytes(bytes(raw))
    total = sum(open_recording(good).counts().values())
    return good, bad, total, in_c2, len(chunks)


def test_damaged_chunk_costs_only_that_chunk(damaged):
    _good, bad, total, in_c2, n_chunks = damaged
    rec = open_recording(bad)
    assert not rec.complete and rec.damaged_chunks == 1
    assert sum(rec.counts().values()) == total - in_c2 and 0 < in_c2 < total / 4
    assert rec.lost_messages == in_c2
    assert "chunk 2: " in rec.problem and "every other chunk is kept" in rec.problem


def test_analyze_and_recover_keep_every_intact_chunk(damaged, tmp_path):
    _good, bad, total, in_c2, _ = damaged
    r = analyze(str(bad), "--json")
    assert r.returncode == 3, r.stderr
    got = json.loads(r.stdout)
    assert sum(got["recording"]["recorded_counts"].values()) == total - in_c2
    assert got["recording"]["damaged_chunks"] == 1 and "chunk 2" in got["recording"]["problem"]
    assert got["peak_deceleration"] > 0
    fixed = tmp_path / "fixed.mcap"
    r = analyze(str(bad), "--recover", str(fixed), "--json")
    assert r.returncode == 3, r.stderr  # the recovered file says what was lost
    assert sum(open_recording(fixed).counts().values()) == total - in_c2
    assert open_recording(fixed).complete


def test_malformed_messages_are_skipped_and_counted(tmp_path):
    path = tmp_path / "malformed.mcap"

    T = TS.types
    pointless = cdr(T["trajectory_msgs/msg/JointTrajectory"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=900_000), frame_id=""),
        joint_names=["valve"], points=[T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.zeros(0), velocities=np.zeros(0), accelerations=np.zeros(0), effort=np.zeros(0),
            time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0))]), TOPIC_TYPES[COMMAND])

    def mangle(topic: str, k: int, data: bytes) -> bytes:
        if topic == COMMAND and k % 50 == 7:
            return data[:30]  # a cut payload
        if topic == COMMAND and k == 9:
            return pointless  # well-formed CDR, but a point without a position
        if topic == TRUTH and k == 11:
            return b"\x00\x01\x00\x00" + b"\xff" * 40
        return data

    counts = write_run(path, mangle=mangle)
    r = analyze(str(path), "--json")
    assert "Traceback" not in r.stderr
    assert r.returncode == 3, r.stderr
    got = json.loads(r.stdout)
    bad = got["recording"]["malformed_messages"]
    n_steps = counts[TRUTH]
    assert bad[TRUTH] == 1
    assert bad[COMMAND] == sum(1 for k in range(n_steps) if k % 50 == 7) + 1
    assert f"malformed message(s) on {COMMAND}" in r.stderr
    assert got["peak_deceleration"] > 0 and got["complete"] is True


@pytest.mark.parametrize(("how", "reason"), [
    ("killed", "no final result record"),
    ("cut", "ends mid-stroke"),
    ("aborted", "the run was aborted: run aborted by reset"),
])
def test_run_that_did_not_complete_exits_3_with_the_reason(tmp_path, capsys, how, reason):
    path = tmp_path / f"{how}.mcap"
    if how == "killed":
        write_run(path, until=0.5, result="abort")
    elif how == "cut":  # the recorder finished cleanly, but the plant was killed mid-impact
        write_run(path, until=0.45, result={})
    else:
        write_run(path, result={"complete": False, "aborted": "run aborted by reset"})
    r = analyze(str(path), "--json")
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    got = json.loads(r.stdout)
    assert got["complete"] is False and reason in got["incomplete_reason"]
    assert "the run did not complete: " in r.stderr and reason in r.stderr
    rc, out, _err = cli(capsys, "analyze", str(path))
    assert rc == 3 and "INCOMPLETE RUN" in out and reason in out
    if how == "killed":  # the files written by --out say it too
        assert cli(capsys, "analyze", str(path), "--out", str(tmp_path / "out"))[0] == 3
        assert json.loads((tmp_path / "out" / "summary.json").read_text())["complete"] is False
        assert f"the run did not complete: {reason}" in (tmp_path / "out" / "report.html").read_text()


def test_completed_run_is_complete(tmp_path, capsys):
    path = tmp_path / "ok.mcap"
    write_run(path)
    rc, out, err = cli(capsys, "analyze", str(path), "--json")
    assert rc == 0, err
    assert json.loads(out)["complete"] is True


def test_damaged_record_header_skips_to_the_next_intact_chunk(damaged, tmp_path):
    good, _bad, total, in_c2, _ = damaged
    raw = bytearray(good.read_bytes())
    with open(good, "rb") as fh:
        c2 = make_reader(fh).get_summary().chunk_indexes[1]
    raw[c2.chunk_start_offset + 1:c2.chunk_start_offset + 9] = b"\xff" * 8  # the chunk's length field
    f = tmp_path / "header.mcap"
    f.write_bytes(bytes(raw))
    rec = open_recording(f)
    assert "bytes skipped to the next intact chunk" in rec.problem
    kept = sum(rec.counts().values())
    assert kept == total - in_c2  # chunk 2 and nothing else


def test_random_damage_never_escapes_as_a_traceback(damaged):
    """Flipped bytes and cuts anywhere: the analysis works or raises the documented error tree (exit 2)."""
    import random

    from absorber_ros.analysis.reconstruct import reconstruct
    from absorber_ros.errors import AbsorberError
    from absorber_ros.recording import parse_recording

    good, _bad, _total, _in_c2, _ = damaged
    raw = good.read_bytes()
    rng = random.Random(7)
    outcomes = {"analysed": 0, "refused": 0}
    for _ in range(40):
        b = bytearray(raw)
        for _ in range(rng.choice((1, 3))):
            b[rng.randrange(len(b))] = rng.randrange(256)
        if rng.random() < 0.2:
            b = b[:rng.randrange(len(b))]
        try:
            reconstruct(parse_recording(bytes(b), "fuzz.mcap"))
            outcomes["analysed"] += 1
        except AbsorberError:
            outcomes["refused"] += 1
    assert outcomes["analysed"] > 20, outcomes
