"""Issue 27, principle 1: a recording is complete. The plant waited for its extra subscribers (a recorder) on the data
topics but not on /clock: a recorder that subscribed late (`absorber run --live --live-wait`, subscribing once a
viewer did) missed the first clock tick and the run failed as incomplete (`/clock lacks 1 (publisher sequence 1)`,
seen in benchmarks/bench_live.py). Now the plant starts only once /clock has its subscribers too."""

from __future__ import annotations

import subprocess

import pytest
from support import PY, env

from absorber_ros.ros.graph import Probe, next_domain_id
from absorber_ros.topics import TOPICS

pytestmark = pytest.mark.ros


def test_the_plant_waits_for_a_recorder_on_the_clock_too(tmp_path):
    from rclpy.qos import QoSProfile

    from absorber_ros.ros.recorder import message_class

    dom = next_domain_id()
    params = [x for kv in (f"out_dir:={tmp_path}", "wait_for_subscribers:=1", "auto_start:=true",
                           "exit_when_done:=true") for x in ("-p", kv)]
    plant = subprocess.Popen([PY, "-m", "plant_node", "--ros-args", *params], env=env(dom),
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # the controller as `absorber run` starts it: on the simulated clock, so it subscribes to /clock itself
    ctrl = subprocess.Popen([PY, "-m", "controller_node", "--ros-args", "-p", "use_sim_time:=true"], env=env(dom),
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    got: dict[str, int] = {}
    try:
        with Probe(dom, "late_recorder") as probe:
            def sub(topic: str, msgtype: str) -> None:
                got[topic] = 0
                probe.node.create_subscription(message_class(msgtype), topic,
                                               lambda _m, t=topic: got.__setitem__(t, got[t] + 1),
                                               QoSProfile(depth=100_000), raw=True)

            for t in TOPICS:
                if t.publisher == "plant_node" and t.name != "/clock" and t.name != "/diagnostics":
                    sub(t.name, t.type)
            probe.spin_until(lambda: False, 10.0)  # every data topic subscribed, /clock not: no impact may start
            assert plant.poll() is None and not any(got.values()), got
            sub("/clock", "rosgraph_msgs/msg/Clock")
            assert probe.spin_until(lambda: plant.poll() is not None, 120.0), "the plant did not run"
            probe.spin_until(lambda: False, 1.0)
        out = plant.stdout.read() if plant.stdout else ""
        assert plant.returncode == 0, out
    finally:
        for q in (plant, ctrl):
            if q.poll() is None:
                q.kill()
                q.wait(10)
    import json

    published = json.loads((tmp_path / "summary.json").read_text())["published_seq"]
    assert got["/clock"] == published["/clock"][1] - published["/clock"][0] + 1 > 100  # every tick, the first too
