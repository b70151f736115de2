"""`absorber analyze` on what goes wrong in practice: a damaged chunk costs only that chunk, malformed
messages are skipped and counted, and a run that did not complete exits 3 with `complete: false` and why."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT, scenario
from mcap.reader import make_reader
from test_recording_support import TOPIC_TYPES, cdr, step_messages

from absorber_ros.recording import RecordingWriter, open_recording, run_metadata
from absorber_ros.recording.reader import _records_of
from absorber_ros.sim import simulate
from absorber_ros.topics import NS, TOPICS

COMMAND = f"{NS}/valve/command"
TRUTH = f"{NS}/truth"


def write_run(path: Path, *, until: float | None = None, mangle=None, result: str | dict = "summary",
              chunk_size: int = 16 * 1024) -> dict[str, int]:
    """A recording of the default scenario as the nodes publish it.

    `until`: stop writing at this fraction of the steps; `mangle(topic, k, data) -> bytes` edits payloads;
    `result`: "summary" (finished run), "abort" (recorder killed: no result record) or a live summary dict.
    """
    s = scenario("default")
    res = simulate(s, "passive")
    n = len(res.trace.columns["t"])
    last = n if until is None else int(n * until)
    counts: dict[str, int] = {}
    w = RecordingWriter(path, chunk_size=chunk_size)
    w.start(run_metadata(s, "passive"))
    for t in TOPICS:
        w.add_topic(t.name, t.type, t.qos)
    for k in range(last):
        for topic, t_ns, msg in step_messages(res.trace, k, s.control.step):
            data = cdr(msg, TOPIC_TYPES[topic])
            if mangle is not None:
                data = mangle(topic, k, data)
            w.write(topic, data, t_ns)
            counts[topic] = counts.get(topic, 0) + 1
    if result == "abort":
        w.abort()
    else:
        live = res.metrics if result == "summary" else {**res.metrics, **result}
        w.finish({"summary": live, "published_counts": counts})
    return counts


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

    def mangle(topic: str, k: int, data: bytes) -> bytes:
        if topic == COMMAND and k % 50 == 7:
            return data[:30]  # a cut payload
        if topic == COMMAND and k % 50 == 9:
            return bytes(len(data))  # zeros: decodes, but a command with no points... or garbage lengths
        if topic == TRUTH and k == 11:
            return b"\x00\x01\x00\x00" + b"\xff" * 40
        return data

    counts = write_run(path, mangle=mangle)
    r = analyze(str(path), "--json")
    assert "Traceback" not in r.stderr
    assert r.returncode == 3, r.stderr
    got = json.loads(r.stdout)
    bad = got["recording"]["malformed_messages"]
    n_cmd = counts[COMMAND]
    expect_cut = sum(1 for k in range(n_cmd) if k % 50 == 7)
    assert bad[TRUTH] == 1
    assert expect_cut <= bad[COMMAND] <= 2 * expect_cut + 1
    assert f"malformed message(s) on {COMMAND}" in r.stderr
    assert got["peak_deceleration"] > 0 and got["complete"] is True


@pytest.mark.parametrize(("how", "reason"), [
    ("killed", "no final result record"),
    ("cut", "ends mid-stroke"),
    ("aborted", "the run was aborted: run aborted by reset"),
])
def test_run_that_did_not_complete_exits_3_with_the_reason(tmp_path, how, reason):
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
    text = analyze(str(path))
    assert text.returncode == 3 and "INCOMPLETE RUN" in text.stdout and reason in text.stdout


def test_completed_run_is_complete(tmp_path):
    path = tmp_path / "ok.mcap"
    write_run(path)
    r = analyze(str(path), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["complete"] is True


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
