"""A stand-in for plant_node + controller_node (no tests here): publishes the contract topics with real
rclpy messages, built from an in-process run, then prints the published counts as JSON.

    python tests/test_recording_publisher.py [--scenario default] [--rate STEPS_PER_S] [--wait-subs S]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import rclpy  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState, Temperature  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from absorber_ros.ros.convert import qos  # noqa: E402
from absorber_ros.ros.recorder import message_class  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402
from absorber_ros.topics import NS, SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS  # noqa: E402


def _stamp(msg, ns: int) -> None:
    msg.sec, msg.nanosec = divmod(ns, 1_000_000_000)


def messages(trace, k: int, dt: float):
    c = trace.columns
    ns = int(round(c["t"][k] * 1e9))
    clk = Clock()
    _stamp(clk.clock, ns)
    yield "/clock", clk
    for name, key, frame in (("p1", "s_p1", "chamber1"), ("p2", "s_p2", "chamber2")):
        m = FluidPressure(fluid_pressure=float(c[key][k]))
        m.header.frame_id = frame
        _stamp(m.header.stamp, ns)
        yield f"{NS}/sensors/{name}", m
    for name, key, frame in (("T1", "s_T1", "chamber1"), ("T2", "s_T2", "chamber2")):
        m = Temperature(temperature=float(c[key][k]) - 273.15)
        m.header.frame_id = frame
        _stamp(m.header.stamp, ns)
        yield f"{NS}/sensors/{name}", m
    a = AccelStamped()
    a.header.frame_id = "piston"
    a.accel.linear.x = float(c["s_a"][k])
    _stamp(a.header.stamp, ns)
    yield f"{NS}/sensors/acceleration", a

    def js(names, vals, frame=""):
        m = JointState(name=list(names), position=[float(v) for v in vals])
        m.header.frame_id = frame
        _stamp(m.header.stamp, ns)
        return m

    yield f"{NS}/sensors/displacement", js(["piston"], [c["s_u"][k]], "piston")
    vals = {f: c[f][k] for f in TRUTH_FIELDS if f in c}
    vals.update(F_stop=0.0, mass=0.0, energy=0.0, impacted=float(c["t"][k] >= trace.impact_time),
                bottomed=float(trace.bottomed and k == len(c["t"]) - 1))
    yield f"{NS}/truth", js(TRUTH_FIELDS, [vals[f] for f in TRUTH_FIELDS])
    yield f"{NS}/valve/actual", js(["valve"], [c["Av"][k]], "valve")
    if math.isfinite(c["cmd_start"][k]):
        jt = JointTrajectory(joint_names=["valve"])
        jt.header.frame_id = "valve"
        _stamp(jt.header.stamp, ns)
        for i, area in enumerate((c["cmd_start"][k], c["cmd_end"][k])):
            d = Duration()
            _stamp(d, int(round(i * dt * 1e9)))
            jt.points.append(JointTrajectoryPoint(positions=[float(area)], time_from_start=d))
        yield f"{NS}/valve/command", jt
        known = {"a_opt": c["ctrl_a_opt"][k], "dF": c["ctrl_dF"][k], "a_pred": c["ctrl_a_pred"][k],
                 "stage": c["ctrl_stage"][k], "compute_us": c["compute_us"][k]}
        sig = [known.get(name, 0.0) for name in SIGNAL_FIELDS]
        yield f"{NS}/controller/signals", js(SIGNAL_FIELDS, sig)
    if k % 100 == 0:
        d = DiagnosticArray()
        _stamp(d.header.stamp, ns)
        d.status.append(DiagnosticStatus(level=DiagnosticStatus.OK, name="plant_node", message="ok",
                                         values=[KeyValue(key="step", value=str(k))]))
        yield "/diagnostics", d


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--controller", default="passive")
    ap.add_argument("--rate", type=float, default=0.0, help="steps per second (0 = as fast as possible)")
    ap.add_argument("--repeat", type=int, default=1, help="publish the run this many times (time shifted)")
    ap.add_argument("--wait-subs", type=float, default=20.0)
    ap.add_argument("--summary-json")
    a = ap.parse_args()
    s = load_scenario(a.scenario)
    res = simulate(s, a.controller)
    if a.summary_json:
        Path(a.summary_json).write_text(json.dumps(res.metrics))
    rclpy.init()
    node = rclpy.create_node("fixture_publisher", namespace=NS)
    pubs = {t.name: node.create_publisher(message_class(t.type), t.name, qos(t.qos)) for t in TOPICS}
    t_end = time.monotonic() + a.wait_subs
    while time.monotonic() < t_end and any(p.get_subscription_count() < 1 for p in pubs.values()):
        time.sleep(0.05)
    unmatched = [n for n, p in pubs.items() if p.get_subscription_count() < 1]
    counts: dict[str, int] = {}
    n = len(res.trace.columns["t"])
    t0 = time.monotonic()
    for r in range(a.repeat):
        for k in range(n):
            for topic, msg in messages(res.trace, k, s.control.step):
                if r:  # later repetitions continue the clock
                    for st in (getattr(getattr(msg, "header", None), "stamp", None), getattr(msg, "clock", None)):
                        if st is not None:
                            _stamp(st, st.sec * 1_000_000_000 + st.nanosec + r * n * 100_000)
                pubs[topic].publish(msg)
                counts[topic] = counts.get(topic, 0) + 1
            if a.rate > 0:
                delay = t0 + (r * n + k + 1) / a.rate - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
    wall = time.monotonic() - t0
    from rclpy.duration import Duration

    acked = all(p.wait_for_all_acked(Duration(seconds=10)) for p in pubs.values())  # reliable delivery first
    print(json.dumps({"published_counts": counts, "unmatched": unmatched, "wall_s": wall,
                      "acked": acked}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
