"""Issue 27, row 0: a partner is a writer, not a tag (real processes, own domains)."""

from __future__ import annotations

import json
import threading

import pytest
from support import start

from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros


def test_a_stranger_copying_the_run_id_does_not_take_over_the_valve(tmp_path):
    """A stranger reads the run id from each sensor sample's `frame_id` and answers it at once with a
    well-formed command in that run (the valve nearly closed): before writer pinning the plant took those
    commands and the absorber bottomed with `foreign_messages: 0`. Now each is dropped as foreign (its
    writer is not the controller_node's), counted, and the run ends as the controller alone would."""
    from sensor_msgs.msg import FluidPressure
    from trajectory_msgs.msg import JointTrajectory

    from absorber_ros.ros.convert import CommandMessage, qos, spec, stamp_ns
    from absorber_ros.ros.graph import Probe
    from absorber_ros.scenario_file import load_scenario

    v = load_scenario("default").valve
    mark = v.area_min + 1.23457e-3 * (v.area_max - v.area_min)  # nearly closed, and recognisable in the trace
    dom = next_domain_id()
    out = tmp_path / "run"
    with Probe(dom, "stranger") as probe:
        n = probe.node
        pub = n.create_publisher(JointTrajectory, "/absorber/valve/command", qos(spec("valve/command").qos))
        cm = CommandMessage(1e-4)
        sent = [0]

        def answer(m: FluidPressure) -> None:
            tag = m.header.frame_id.split("/", 1)[0]
            sent[0] += 1
            pub.publish(cm.fill(stamp_ns(m.header.stamp), (mark,), tag))

        sub = n.create_subscription(FluidPressure, "/absorber/sensors/p1", answer, qos(spec("sensors/p1").qos))
        p = start(dom, "run", "--out", str(out), "--json", "--no-record", "--timing", "realtime",
                  "--real-time-factor", "0.01")
        assert probe.spin_until(lambda: sub.get_publisher_count() > 0, 60)
        stop = threading.Event()
        th = threading.Thread(target=lambda: probe.spin_until(stop.is_set, 120), daemon=True)
        th.start()
        try:
            o, err = p.communicate(timeout=120)
        finally:
            stop.set()
            th.join(5)
    assert p.returncode == 0, err
    d = json.loads(o)
    assert sent[0] > 100, sent
    import csv

    with open(out / "trace.csv") as fh:
        applied = [r for r in csv.DictReader(fh) if abs(float(r["cmd_start"]) - mark) < 1e-6 * mark]
    assert not applied, f"{len(applied)} steps ran under the stranger's command"
    assert not d["bottomed"], json.dumps(d)
    assert d["foreign_messages"] >= 100, json.dumps(d)
    log = (out / "plant_node.log").read_text()
    assert "another writer on /absorber/valve/command: /stranger" in log, log[-3000:]
    assert "foreign" in err and "/stranger" in err, err


def test_the_partner_policy_pins_the_partner_node_writer_only():
    """`Partner` (fake graph): the partner node's writer passes, a stranger with any name but the partner's
    is dropped and listed, a restarted partner (new writer) is pinned in its place, no GID is 'unverified'."""
    from absorber_ros.ros.partner import Partner, Writer

    graph = {"/absorber/valve/command": [Writer(b"c" * 16, "controller_node", "/absorber"),
                                         Writer(b"s" * 16, "stranger", "/"),
                                         Writer(b"x" * 16, "controller_node", "/other")]}
    p = Partner(["/absorber/valve/command"], "controller_node", "/absorber", lambda t: graph.get(t, []))
    assert p.accepts(0, b"c" * 16) and p.pins[0] == b"c" * 16
    assert not p.accepts(0, b"s" * 16) and not p.accepts(0, b"x" * 16)  # wrong node; right name, other namespace
    assert not p.accepts(0, b"?" * 16)  # a writer the graph does not know
    assert p.foreign == 3 and {w.label() for w in p.strangers.values()} >= {"/stranger", "/other/controller_node"}
    graph["/absorber/valve/command"].append(Writer(b"d" * 16, "controller_node", "/absorber"))
    assert p.accepts(0, b"d" * 16) and p.pins[0] == b"d" * 16
    assert p.accepts(0, None) and p.unverified == 1
    assert [w.node for w in p.other_writers(0)] == ["stranger", "controller_node"]


def test_a_stranger_reported_before_the_graph_named_it_is_named_once_it_does():
    """`Gate` (fake graph): a stranger's first message came before the graph knew its node, so the report said
    "a node the graph does not name (yet)" and the stranger was never named (a test looking for `/stranger` in
    the log failed on a loaded machine). Now `watch` names it once the graph does, once."""
    from absorber_ros.ros.partner import UNKNOWN, Gate, Partner, Writer

    t = "/absorber/valve/command"
    graph = {t: [Writer(b"c" * 16, "controller_node", "/absorber"), Writer(b"s" * 16, UNKNOWN, "")]}
    said: list[str] = []
    gate = Gate(Partner([t], "controller_node", "/absorber", lambda topic: graph.get(topic, [])),
                lambda level, msg: said.append(msg))
    assert gate.admit(0, {"publisher_gid": b"c" * 16})
    assert not gate.admit(0, {"publisher_gid": b"s" * 16})
    assert len(said) == 1 and "does not name (yet)" in said[0]
    gate.watch(0, 2)
    assert len(said) == 1  # still unnamed: nothing new to say
    graph[t][1] = Writer(b"s" * 16, "stranger", "/")
    gate.watch(0, 2)
    gate.watch(0, 2)
    assert len(said) == 2 and "another writer on /absorber/valve/command: /stranger" in said[1]


def test_the_wait_set_hands_over_the_writer_gid_the_graph_shows():
    """`TakeSet` on the private path: each message's ``publisher_gid`` is its writer's ``endpoint_gid``."""
    import time

    from sensor_msgs.msg import FluidPressure

    from absorber_ros.ros.fastwait import TakeSet
    from absorber_ros.ros.graph import Probe

    with Probe(next_domain_id(), "gid_writer") as a, Probe(a.context.get_domain_id(), "gid_reader") as b:
        pub = a.node.create_publisher(FluidPressure, "/gid_t", 10)
        got: list = []
        sub = b.node.create_subscription(FluidPressure, "/gid_t", lambda m, i: got.append((m, i)), 10, raw=True)
        assert b.spin_until(lambda: sub.get_publisher_count() > 0, 20)
        assert a.spin_until(lambda: pub.get_subscription_count() > 0, 20)  # a writer sends only to matched readers
        ts = TakeSet(b.node, [sub])
        try:
            if ts.public:
                pytest.skip(f"public wait path here: {ts.why}")
            for k in range(3):
                pub.publish(FluidPressure(fluid_pressure=float(k)))
            t_end = time.monotonic() + 10
            while len(got) < 3 and time.monotonic() < t_end:
                ts.poll(100_000_000)
        finally:
            ts.close()
        (w,) = b.node.get_publishers_info_by_topic("/gid_t")
        assert [i["publisher_gid"] for _, i in got] == [bytes(w.endpoint_gid)] * 3
        assert [i["publication_sequence_number"] for _, i in got] == [1, 2, 3]
        assert all(isinstance(m, bytes) and len(m) > 16 for m, _ in got)
