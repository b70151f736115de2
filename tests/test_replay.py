"""`absorber replay`: onto the graph (a test subscriber receives the recorded bytes) and offline through a
controller."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import scenario
from test_recording_support import write_sim_recording

from absorber_ros.cli import main
from absorber_ros.control import PassiveController, register
from absorber_ros.recording import open_recording
from absorber_ros.ros.graph import next_domain_id
from absorber_ros.topics import NS

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rp") / "run.mcap"
    write_sim_recording(path, scenario())
    return path


def test_offline_same_controller_is_identical(recorded, capsys):
    assert main(["replay", str(recorded), "--controller", "passive", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["recorded_controller"] == "passive" and d["compared_steps"] == d["steps"] - 1
    assert d["command_diff"]["max_abs"] == 0.0 and d["first_difference"] is None and d["stage_mismatches"] == 0


def test_offline_other_controller_differences_are_reported(recorded, capsys):
    s = scenario()
    area = 5.0e-6
    register("test_narrow", lambda cfg: PassiveController(cfg, area=area))
    assert main(["replay", str(recorded), "--controller", "test_narrow", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    c = d["command_diff"]
    assert c["max_abs"] == pytest.approx(abs(s.passive.area - area) * 1e6, rel=1e-12)
    assert c["steps_differing"] == c["compared"] == d["compared_steps"]
    assert d["first_difference"]["step"] == 0
    assert main(["replay", str(recorded), "--controller", "test_narrow"]) == 0
    out = capsys.readouterr().out
    assert "first difference       step 0" in out and "steps differ" in out


class Listener:
    """In-process raw subscriber on its own Context (domain `domain`)."""

    def __init__(self, domain: int, topics: dict[str, str]) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from absorber_ros.ros.convert import qos
        from absorber_ros.ros.recorder import message_class
        from absorber_ros.topics import DATA_QOS

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("replay_listener", context=self.ctx)
        self.got: dict[str, list[bytes]] = {t: [] for t in topics}
        self.times: list[float] = []
        for t, typ in topics.items():
            self.node.create_subscription(message_class(typ), t, lambda m, t=t: self._cb(t, m),
                                          qos(DATA_QOS), raw=True)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _cb(self, topic: str, data: bytes) -> None:
        self.got[topic].append(data)
        self.times.append(time.monotonic())

    def _spin(self) -> None:
        while self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us
                return

    def wait_for(self, expected: dict[str, int], timeout_s: float = 30.0) -> None:
        """Until each topic has its expected count (the executor may lag the publisher on a loaded machine)."""
        t_end = time.monotonic() + timeout_s
        while any(len(self.got[t]) < n for t, n in expected.items()) and time.monotonic() < t_end:
            time.sleep(0.05)

    def close(self) -> None:
        import rclpy

        rclpy.try_shutdown(context=self.ctx)
        self.th.join(timeout=5)
        self.ex.shutdown(timeout_sec=1.0)


def _replay(domain: int, path: Path, *args: str) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "replay", str(path), "--wait-subscribers", "15",
                        *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _unpad(received: bytes, n: int) -> bytes:
    assert len(received) - n < 4 and not received[n:].strip(b"\0")
    return received[:n]


@pytest.mark.ros
def test_replay_publishes_what_was_recorded(recorded):
    rec = open_recording(recorded)
    dom = next_domain_id()
    lis = Listener(dom, {t: i.type for t, i in rec.topics.items()})
    try:
        doc = _replay(dom, recorded, "--rate", "0.1")
        lis.wait_for(rec.counts())
    finally:
        lis.close()
    assert doc["unmatched"] == [] and doc["published_counts"] == rec.counts()
    for topic, msgs in rec.messages.items():
        # same bytes, same order (the transport may pad the payload to a multiple of 4 bytes)
        assert [_unpad(d, len(m.data)) for d, m in zip(lis.got[topic], msgs, strict=True)] == [m.data for m in msgs]
    # recorded timing: 34.6 ms of sim time at rate 0.1 -> ~0.35 s of wall time
    span = max(lis.times) - min(lis.times)
    assert span > 0.25  # (upper bound: whatever the machine's load allows)


@pytest.mark.ros
def test_replay_topic_filter_generates_clock(recorded):
    rec = open_recording(recorded)
    truth = f"{NS}/truth"
    dom = next_domain_id()
    lis = Listener(dom, {truth: rec.topics[truth].type, "/clock": "rosgraph_msgs/msg/Clock",
                        f"{NS}/sensors/p1": rec.topics[f"{NS}/sensors/p1"].type})
    try:
        doc = _replay(dom, recorded, "--rate", "0", "--topics", "truth")
        n = len(rec.messages[truth])
        lis.wait_for({truth: n, "/clock": n})
        time.sleep(0.3)  # nothing else may arrive (p1 is not replayed)
    finally:
        lis.close()
    assert doc["published_counts"] == {truth: len(rec.messages[truth])} and doc["acknowledged"]
    assert len(lis.got[truth]) == len(rec.messages[truth]) and lis.got[f"{NS}/sensors/p1"] == []
    assert doc["unmatched"] == [] and len(lis.got["/clock"]) == len(rec.messages[truth])  # one /clock per log time


def test_replay_bad_input(tmp_path, capsys):
    f = tmp_path / "x.mcap"
    f.write_text("hello")
    assert main(["replay", str(f), "--controller", "passive"]) == 2
    assert "not an MCAP file" in capsys.readouterr().err


@pytest.mark.ros
def test_replay_loop_until_interrupted(recorded):
    import signal

    rec = open_recording(recorded)
    truth = f"{NS}/truth"
    n = len(rec.messages[truth])
    dom = next_domain_id()
    lis = Listener(dom, {truth: rec.topics[truth].type, "/clock": "rosgraph_msgs/msg/Clock"})
    env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "replay", str(recorded), "--loop", "--rate", "0.1",
                          "--topics", "truth", "--wait-subscribers", "15"], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t_end = time.monotonic() + 60
        while len(lis.got[truth]) < 2 * n + 1 and time.monotonic() < t_end:
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        lis.close()
    assert p.returncode == 0 and "Traceback" not in err, err
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["loops"] >= 2 and doc["published_counts"][truth] >= 2 * n
    from absorber_ros.recording import stamp_ns

    assert sum(1 for d in lis.got[truth] if stamp_ns(d) == 0) >= 2  # each loop starts over at t = 0
