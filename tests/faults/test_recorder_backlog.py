"""A recorder that falls behind loses nothing (issue 9 §3): the publisher keeps every message the recorder
has not acknowledged, up to the contract depth, so a recorder that gets no CPU for a while catches up.

With the former keep-last 1000 this lost 18 489 of 20 000 messages published while the recorder was stopped.
"""

from __future__ import annotations

import json
import signal
import time

import pytest
from test_recording_ros import start_recorder, stop

from absorber_ros.recording import open_recording
from absorber_ros.ros.graph import next_domain_id
from absorber_ros.topics import DATA_QOS

pytestmark = pytest.mark.ros
BACKLOG = 4000  # messages per topic published while the recorder is stopped: 4x the former depth


def test_stopped_recorder_catches_up_without_loss(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from sensor_msgs.msg import FluidPressure, JointState

    from absorber_ros.ros.convert import qos

    assert DATA_QOS.depth > BACKLOG
    domain = next_domain_id()
    p, out = start_recorder(tmp_path, domain, "--topics", "truth", "sensors/p1")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("backlog", context=ctx)
        pubs = [node.create_publisher(JointState, "/absorber/truth", qos(DATA_QOS)),
                node.create_publisher(FluidPressure, "/absorber/sensors/p1", qos(DATA_QOS))]
        t_end = time.monotonic() + 20
        while any(x.get_subscription_count() < 1 for x in pubs) and time.monotonic() < t_end:
            time.sleep(0.05)
        truth, p1 = JointState(name=["u"] * 19, position=[0.0] * 19), FluidPressure()
        for pub, msg in zip(pubs, (truth, p1), strict=True):  # the match is complete both ways
            pub.publish(msg)
            assert pub.wait_for_all_acked(Duration(seconds=10))
        p.send_signal(signal.SIGSTOP)
        try:
            for k in range(BACKLOG):
                truth.header.stamp.nanosec = p1.header.stamp.nanosec = (k + 1) * 100_000
                pubs[0].publish(truth)
                pubs[1].publish(p1)
        finally:
            p.send_signal(signal.SIGCONT)
        for pub in pubs:
            assert pub.wait_for_all_acked(Duration(seconds=30))
    finally:
        rclpy.try_shutdown(context=ctx)
    stdout, err = stop(p, signal.SIGINT)
    assert p.returncode == 0, err
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["lost"] == {}
    assert doc["recorded_counts"] == {"/absorber/truth": BACKLOG + 1, "/absorber/sensors/p1": BACKLOG + 1}
    assert open_recording(out).counts() == doc["recorded_counts"]
