"""`absorber replay` of recordings it cannot replay exits 2 or 3 with the reason (real processes);
`--loop` on an empty recording refuses; SIGINT stops a replay within 1 s."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, scenario
from faults_support import cli, write_run
from mcap.writer import Writer

from absorber_ros.provenance import run_metadata
from absorber_ros.recording import RecordingWriter
from absorber_ros.ros.graph import next_domain_id
from absorber_ros.topics import NS, TOPICS


def env() -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONPATH=str(ROOT))


def replay(path: Path, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "absorber_ros", "replay", str(path), "--delay", "0", *args],
                          cwd=ROOT, env=env(), capture_output=True, text=True, timeout=timeout)


def refused(r: subprocess.CompletedProcess, *texts: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    for t in texts:
        assert t in r.stderr, r.stderr


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rpf") / "run.mcap"
    write_run(path)
    return path


def test_foreign_mcap_is_refused(tmp_path):
    f = tmp_path / "foreign.mcap"
    with open(f, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="someone else")
        sid = w.register_schema("Pose", "jsonschema", b'{"type": "object"}')
        cid = w.register_channel("/pose", "json", sid)
        for i in range(10):
            w.add_message(cid, i, b'{"x": 1}', i)
        w.finish()
    refused(replay(f), "topic /pose is 'json'/'jsonschema'", "ROS 2 cdr/ros2msg messages only")


def test_garbage_payloads_are_refused_or_skipped(tmp_path):
    allbad = tmp_path / "garbage.mcap"
    write_run(allbad, mangle=lambda topic, k, data: b"\x00\x01\x00\x00" + b"\xff" * 7)
    refused(replay(allbad, "--rate", "0"), "none of the", "decodes with its recorded schema")
    some = tmp_path / "some.mcap"
    counts = write_run(some, mangle=lambda topic, k, data: data[:9] if topic == f"{NS}/truth" and k % 10 == 3 else data)
    r = replay(some, "--rate", "0")
    assert r.returncode == 3, r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    n_bad = sum(1 for k in range(counts[f"{NS}/truth"]) if k % 10 == 3)
    assert doc["skipped_malformed"] == {f"{NS}/truth": n_bad}
    assert doc["published_counts"][f"{NS}/truth"] == counts[f"{NS}/truth"] - n_bad
    assert f"skipped {n_bad} message(s) on {NS}/truth" in r.stderr


def test_file_with_no_complete_chunk_is_refused(run_file, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(run_file.read_bytes()[:2500])
    refused(replay(cut), "truncated", "no complete chunk before that, so there is nothing to replay")


def test_loop_on_a_recording_without_messages_refuses_at_once(tmp_path):
    empty = tmp_path / "empty.mcap"
    s = scenario()
    with RecordingWriter(empty) as w:
        w.start(run_metadata(s, "passive"))
        for t in TOPICS:
            w.add_topic(t.name, t.type, t.qos)
        w.finish()
    t0 = time.monotonic()
    refused(replay(empty, "--loop", timeout=30), "no messages; nothing to replay")
    assert time.monotonic() - t0 < 20


@pytest.mark.timing
def test_sigint_stops_replay_within_1_s(run_file):
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "replay", str(run_file), "--loop", "--rate", "0.002",
                          "--delay", "0"], cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        time.sleep(4.0)  # imports, node, publishing (the recording lasts ~17 s of wall time at this rate)
        assert p.poll() is None, p.communicate()
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert "Traceback" not in err, err
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["interrupted"] is True and sum(doc["published_counts"].values()) > 0
    assert took < 1.0, took


@pytest.mark.parametrize(("flag", "value"), [("--rate", "nan"), ("--rate", "-1"), ("--delay", "inf"),
                                             ("--wait-subscribers", "-2")])
def test_bad_timing_flags_are_refused_before_any_node(run_file, capsys, flag, value):
    rc, out, err = cli(capsys, "replay", str(run_file), flag, value)
    assert rc == 2 and out == ""
    assert f"`{flag}` must be a finite number >= 0, got {float(value)}" in err
