"""Helpers for the recording tests (no tests here): contract messages as CDR bytes without rclpy.

`sim_messages(s, controller)` runs the in-process loop and encodes, step by step, what the plant
and controller nodes publish (topics.py), serialized by rosbags' Jazzy type store.
`decode_with_both_readers(path)` decodes every message of a file with two independent readers.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from absorber_ros.control import make_controller
from absorber_ros.params import Scenario
from absorber_ros.provenance import run_metadata
from absorber_ros.recording import RecordingWriter
from absorber_ros.sim import Trace, run_loop, simulate
from absorber_ros.topics import NS, SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
TOPIC_TYPES = {t.name: t.type for t in TOPICS}


def stamp(t_ns: int):
    return T["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def header(t_ns: int, frame: str = ""):
    return T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id=frame)


def joint_state(t_ns: int, names: tuple[str, ...], values, frame: str = ""):
    return T["sensor_msgs/msg/JointState"](header=header(t_ns, frame), name=list(names),
                                           position=np.asarray(values, dtype=np.float64),
                                           velocity=np.zeros(0), effort=np.zeros(0))


def cdr(msg, msgtype: str) -> bytes:
    return bytes(TS.serialize_cdr(msg, msgtype))


def step_messages(trace: Trace, k: int, dt: float) -> Iterator[tuple[str, int, object]]:
    """(topic, t_ns, message) for row k of a trace, in publishing order."""
    c = trace.columns
    t_ns = int(round(c["t"][k] * 1e9))
    yield "/clock", t_ns, T["rosgraph_msgs/msg/Clock"](clock=stamp(t_ns))
    fp = T["sensor_msgs/msg/FluidPressure"]
    tm = T["sensor_msgs/msg/Temperature"]
    yield f"{NS}/sensors/p1", t_ns, fp(header=header(t_ns, "chamber1"), fluid_pressure=c["s_p1"][k], variance=0.0)
    yield f"{NS}/sensors/p2", t_ns, fp(header=header(t_ns, "chamber2"), fluid_pressure=c["s_p2"][k], variance=0.0)
    yield f"{NS}/sensors/T1", t_ns, tm(header=header(t_ns, "chamber1"), temperature=c["s_T1"][k] - 273.15, variance=0.0)
    yield f"{NS}/sensors/T2", t_ns, tm(header=header(t_ns, "chamber2"), temperature=c["s_T2"][k] - 273.15, variance=0.0)
    v3 = T["geometry_msgs/msg/Vector3"]
    acc = T["geometry_msgs/msg/Accel"](linear=v3(x=c["s_a"][k], y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=0.0))
    accel = T["geometry_msgs/msg/AccelStamped"](header=header(t_ns, "piston"), accel=acc)
    yield f"{NS}/sensors/acceleration", t_ns, accel
    yield f"{NS}/sensors/displacement", t_ns, joint_state(t_ns, ("piston",), [c["s_u"][k]], "piston")
    truth = {f: c[f][k] for f in TRUTH_FIELDS if f in c}
    truth.update(F_stop=0.0, mass=0.0, energy=0.0, impacted=float(c["t"][k] >= trace.impact_time),
                 bottomed=float(trace.bottomed and k == len(c["t"]) - 1))
    yield f"{NS}/truth", t_ns, joint_state(t_ns, TRUTH_FIELDS, [truth[f] for f in TRUTH_FIELDS])
    yield f"{NS}/valve/actual", t_ns, joint_state(t_ns, ("valve",), [c["Av"][k]], "valve")
    if math.isfinite(c["cmd_start"][k]):
        pt = T["trajectory_msgs/msg/JointTrajectoryPoint"]
        dur = T["builtin_interfaces/msg/Duration"]
        pts = [pt(positions=np.array([a]), velocities=np.zeros(0), accelerations=np.zeros(0), effort=np.zeros(0),
                  time_from_start=dur(sec=0, nanosec=int(round(i * dt * 1e9))))
               for i, a in enumerate((c["cmd_start"][k], c["cmd_end"][k]))]
        yield f"{NS}/valve/command", t_ns, T["trajectory_msgs/msg/JointTrajectory"](
            header=header(t_ns, "valve"), joint_names=["valve"], points=pts)
        known = {"a_opt": c["ctrl_a_opt"][k], "dF": c["ctrl_dF"][k], "a_pred": c["ctrl_a_pred"][k],
                 "stage": c["ctrl_stage"][k], "compute_us": c["compute_us"][k]}
        sig = [known.get(name, 0.0) for name in SIGNAL_FIELDS]
        yield f"{NS}/controller/signals", t_ns, joint_state(t_ns, SIGNAL_FIELDS, sig)
    if k % 100 == 0:
        ds = T["diagnostic_msgs/msg/DiagnosticStatus"]
        kv = T["diagnostic_msgs/msg/KeyValue"]
        yield "/diagnostics", t_ns, T["diagnostic_msgs/msg/DiagnosticArray"](
            header=header(t_ns), status=[ds(level=b"\x00"[0], name="plant_node", message="ok", hardware_id="sim",
                                            values=[kv(key="step", value=str(k))])])


def write_sim_recording(path: str | Path, s: Scenario, controller: str = "passive",
                        skip_topics: tuple[str, ...] = (), full_metadata: bool = True) -> tuple[dict, dict[str, int]]:
    """Record an in-process run as the nodes would publish it; returns (live summary, published counts)."""
    res = simulate(s, controller)
    trace = res.trace
    counts: dict[str, int] = {}
    with RecordingWriter(path) as w:
        w.start(run_metadata(s, controller) if full_metadata else
                {"scenario": s.to_dict(), "scenario_name": s.name, "controller": controller, "seed": s.control.seed})
        for t in TOPICS:
            if t.name not in skip_topics:
                w.add_topic(t.name, t.type, t.qos)
        for k in range(len(trace.columns["t"])):
            for topic, t_ns, msg in step_messages(trace, k, s.control.step):
                if topic in skip_topics:
                    continue
                w.write(topic, cdr(msg, TOPIC_TYPES[topic]), t_ns)
                counts[topic] = counts.get(topic, 0) + 1
        w.finish({"summary": res.metrics, "published_counts": counts})
    return res.metrics, counts


__all__ = ["TS", "cdr", "run_loop", "make_controller", "step_messages", "write_sim_recording"]


def decode_with_both_readers(path: str | Path) -> tuple[dict[str, int], dict[str, int], dict[str, tuple[str, str]]]:
    """Decode every message with rosbags' AnyReader and with mcap + mcap-ros2-support: the two per-topic
    counts, and {topic: (type, schema text)} as rosbags read the channels."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    n1: dict[str, int] = {}
    with AnyReader([Path(path)], default_typestore=TS) as r:
        for c, _t, d in r.messages():
            r.deserialize(d, c.msgtype)
            n1[c.topic] = n1.get(c.topic, 0) + 1
        defs = {c.topic: (c.msgtype, c.msgdef.data) for c in r.connections}
    n2: dict[str, int] = {}
    with open(path, "rb") as fh:
        for _s, ch, _m, _ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            n2[ch.topic] = n2.get(ch.topic, 0) + 1
    return n1, n2, defs
