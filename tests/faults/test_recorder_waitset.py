"""The one wait-set module (`absorber_ros.ros.fastwait`): private fast path and public fallback deliver alike.

The fallback is what runs when rclpy's private wait set is missing or the rclpy version is not a
tested one; here it is forced (``ABSORBER_PUBLIC_WAIT=1`` or a faked version) and must still hand
every message, with its info, to the subscriptions' callbacks: in-process, and in the recorder process.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import closing

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from sensor_msgs.msg import FluidPressure  # noqa: E402

from absorber_ros.ros import fastwait  # noqa: E402
from absorber_ros.ros.convert import qos  # noqa: E402
from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from absorber_ros.topics import DATA_QOS  # noqa: E402

pytestmark = pytest.mark.ros
N = 300


def _deliver(with_info: bool) -> tuple[dict[str, list[float]], list[int], bool]:
    """Publish N messages on each of 3 topics, take them through one TakeSet; what each callback got."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        pub_node = rclpy.create_node("ws_pub", context=ctx)
        sub_node = rclpy.create_node("ws_sub", context=ctx)
        got: dict[str, list[float]] = {f"/ws/t{i}": [] for i in range(3)}
        seqs: list[int] = []

        def cb_for(name: str):
            if with_info:
                def cb(m, info):
                    got[name].append(m.fluid_pressure)
                    seqs.append(info["publication_sequence_number"])
                return cb
            return lambda m: got[name].append(m.fluid_pressure)

        subs = [sub_node.create_subscription(FluidPressure, n, cb_for(n), qos(DATA_QOS)) for n in got]
        pubs = [pub_node.create_publisher(FluidPressure, n, qos(DATA_QOS)) for n in got]
        t_end = time.monotonic() + 10
        while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < t_end:
            time.sleep(0.02)
        with closing(fastwait.TakeSet(sub_node, subs)) as ts:
            public = ts.public
            for k in range(N):
                for p in pubs:
                    p.publish(FluidPressure(fluid_pressure=float(k)))
            counted = 0
            t_end = time.monotonic() + 20
            while counted < 3 * N and time.monotonic() < t_end:
                n = ts.poll(50_000_000)
                assert n >= 0
                counted += n
        assert counted == 3 * N  # poll's count is the number of callbacks run
        return got, seqs, public
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("with_info", [False, True])
@pytest.mark.parametrize("force_public", [False, True])
def test_both_paths_deliver_every_message_in_order(monkeypatch, force_public, with_info):
    monkeypatch.setenv(fastwait.PUBLIC_ENV, "1" if force_public else "0")
    got, seqs, public = _deliver(with_info)
    assert public is force_public
    for values in got.values():
        assert values == [float(k) for k in range(N)]
    if with_info:
        assert sorted(seqs) == sorted(list(range(1, N + 1)) * 3)


def test_an_untested_rclpy_version_takes_the_public_path(monkeypatch):
    monkeypatch.delenv(fastwait.PUBLIC_ENV, raising=False)
    assert fastwait.wait_path().startswith("private")
    monkeypatch.setattr(fastwait, "_rclpy_version", lambda: "99.0.0")
    why = fastwait.wait_path()
    assert why.startswith("public") and "99.0.0" in why
    got, _, public = _deliver(False)
    assert public and all(len(v) == N for v in got.values())


def test_recorder_on_the_public_path_records_everything(tmp_path):
    from test_recording_ros import publish, start_recorder, stop

    domain = next_domain_id()
    os.environ[fastwait.PUBLIC_ENV] = "1"  # inherited by the recorder process through ros_env
    try:
        p, out = start_recorder(tmp_path, domain)
    finally:
        del os.environ[fastwait.PUBLIC_ENV]
    pub = publish(domain)
    stdout, err = stop(p, 2)
    assert p.returncode == 0, err
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["wait_path"].startswith("public")
    assert doc["recorded_counts"] == pub["published_counts"] and doc["lost"] == {}
