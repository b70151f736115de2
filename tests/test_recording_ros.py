"""The recorder as a real process: lossless raw-CDR recording, clean stop on SIGINT/SIGTERM, SIGKILL recovery.

Publisher: tests/test_recording_publisher.py (real rclpy messages on the contract topics). Each test
uses its own ROS_DOMAIN_ID (`next_domain_id`, localhost only).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from test_recording_support import TS, decode_with_both_readers

from absorber_ros.recording import definition, open_recording, recover
from absorber_ros.ros.graph import next_domain_id
from absorber_ros.topics import TOPICS

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable


def ros_env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(ROOT),
               PYTHONUNBUFFERED="1")
    return env


def start_recorder(tmp: Path, domain: int, *extra: str) -> tuple[subprocess.Popen, Path]:
    out = tmp / "run.mcap"
    ready = tmp / "ready"
    p = subprocess.Popen([PY, "-m", "absorber_ros.ros.recorder", "--out", str(out), "--ready-file", str(ready),
                          "--counts-json", str(tmp / "counts.json"), *extra],
                         cwd=ROOT, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 30
    while not ready.exists():
        if p.poll() is not None or time.monotonic() > t_end:
            p.kill()
            raise AssertionError(f"recorder did not become ready: {p.communicate()[1]}")
        time.sleep(0.05)
    return p, out


def publish(domain: int, *args: str) -> dict:
    r = subprocess.run([PY, str(ROOT / "tests" / "test_recording_publisher.py"), *args], cwd=ROOT,
                       env=ros_env(domain), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def stop(p: subprocess.Popen, sig: int) -> tuple[str, str]:
    p.send_signal(sig)
    out, err = p.communicate(timeout=30)
    return out, err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_is_lossless_and_closes_on_signal(tmp_path, sig):
    domain = next_domain_id()
    p, out = start_recorder(tmp_path, domain)
    pub = publish(domain)
    assert pub["unmatched"] == []
    time.sleep(0.3)
    stdout, err = stop(p, sig)
    assert p.returncode == 0, err
    assert "Traceback" not in err
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["recorded_counts"] == pub["published_counts"] and doc["lost"] == {}
    assert {t: n for t, n in doc["published_counts_seen"].items() if n is not None} == pub["published_counts"]
    assert json.loads((tmp_path / "counts.json").read_text())["recorded_counts"] == pub["published_counts"]
    rec = open_recording(out)
    assert rec.complete and rec.counts() == pub["published_counts"]
    # two independent readers deserialize everything
    n1, n2, defs = decode_with_both_readers(out)
    assert {t: text for t, (_, text) in defs.items()} == {t.name: definition(t.type).text for t in TOPICS}
    assert n1 == n2 == pub["published_counts"]
    # log_time is the simulated clock: the truth stream starts at 0 and steps by dt exactly
    lt = rec.log_times("/absorber/truth")
    assert lt[0] == 0 and set((lt[1:] - lt[:-1]).tolist()) == {100_000}


def test_sigkill_leaves_completed_chunks(tmp_path):
    domain = next_domain_id()
    from absorber_ros.provenance import run_metadata
    from absorber_ros.scenario_file import load_scenario

    meta = tmp_path / "meta.json"
    meta.write_text(json.dumps(run_metadata(load_scenario("default"), "passive")))
    p, out = start_recorder(tmp_path, domain, "--flush-interval", "0.1", "--chunk-size", "16384",
                            "--metadata-json", str(meta))
    pub = subprocess.Popen([PY, str(ROOT / "tests" / "test_recording_publisher.py"), "--rate", "1500",
                            "--repeat", "4"], cwd=ROOT, env=ros_env(domain), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    # kill the recorder mid-run, once it has written a few chunks
    t_end = time.monotonic() + 60
    while (not out.exists() or out.stat().st_size < 60_000) and time.monotonic() < t_end:
        time.sleep(0.02)
    p.send_signal(signal.SIGKILL)
    p.communicate(timeout=10)
    pub_out, _ = pub.communicate(timeout=120)
    published = json.loads(pub_out.strip().splitlines()[-1])["published_counts"]
    rec = open_recording(out)
    assert not rec.complete and rec.problem and "recover" in rec.problem
    got = rec.counts()
    assert 0 < sum(got.values()) < sum(published.values())
    assert rec.run_metadata()["time_base"].startswith("log_time")
    # `absorber analyze` on the killed file: what it can, and what is missing, exit 3, no traceback
    r = subprocess.run([PY, "-m", "absorber_ros", "analyze", str(out), "--json"], cwd=ROOT, env=ros_env(domain),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3 and "Traceback" not in r.stderr, r.stderr
    assert "truncated" in r.stderr and "absorber_result" in r.stderr and "--recover" in r.stderr
    assert json.loads(r.stdout)["recording"]["recorded_counts"] == got
    fixed = tmp_path / "fixed.mcap"
    assert recover(out, fixed) == got
    with AnyReader([fixed], default_typestore=TS) as r:
        assert sum(1 for c, _t, d in r.messages() if r.deserialize(d, c.msgtype)) == sum(got.values())


def test_type_hashes_equal_what_rclpy_reports():
    import rclpy
    from rclpy.context import Context

    from absorber_ros.ros.recorder import message_class

    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        node = rclpy.create_node("hash_probe", context=ctx)
        for i, msgtype in enumerate(sorted({t.type for t in TOPICS})):
            node.create_publisher(message_class(msgtype), f"/hash_probe_{i}", 1)
            info = node.get_publishers_info_by_topic(f"/hash_probe_{i}")[0]
            assert str(info.topic_type_hash) == definition(msgtype).rihs01, msgtype
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
