"""Messages <-> core types at the node boundary, with pre-allocated messages (one object per topic).

Units convert here only: Temperature messages carry °C (`topics.kelvin_to_celsius`), everything
else is SI as in the core. Stamps are exact integer nanoseconds: ``step * dt_ns``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import AccelStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState, Temperature
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..physics.plant import SensorSample, Truth
from ..topics import SIGNAL_FIELDS, TRUTH_FIELDS, QosSpec, kelvin_to_celsius, spec

NS_PER_S = 1_000_000_000


def qos(spec: QosSpec) -> QoSProfile:
    """The rclpy profile of a contract `QosSpec`."""
    return QoSProfile(
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
        history=HistoryPolicy.KEEP_LAST if spec.history == "keep_last" else HistoryPolicy.KEEP_ALL,
    )


def relative(name: str) -> str:
    """Contract names under ``/absorber`` become node-namespace relative (so ``__ns`` remaps them)."""
    from ..topics import NS

    return name[len(NS) + 1:] if name.startswith(NS + "/") else name


def dt_ns_of(dt: float) -> int:
    return int(round(dt * NS_PER_S))


def set_stamp(stamp: Time, ns: int) -> None:
    stamp.sec, stamp.nanosec = divmod(ns, NS_PER_S)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * NS_PER_S + stamp.nanosec


class SensorMessages:
    """The plant's per-step messages, allocated once and refilled each step."""

    def __init__(self, variances: Sequence[float]) -> None:
        self.p1, self.p2 = FluidPressure(), FluidPressure()
        self.T1, self.T2 = Temperature(), Temperature()
        self.acc = AccelStamped()
        self.disp = JointState(name=["piston"], position=[0.0])
        self.actual = JointState(name=["valve"], position=[0.0])
        self.truth = JointState(name=list(TRUTH_FIELDS), position=[0.0] * len(TRUTH_FIELDS))
        self.clock = Clock()
        self._framed = [(m, spec(short).frame) for m, short in (
            (self.p1, "sensors/p1"), (self.p2, "sensors/p2"), (self.T1, "sensors/T1"), (self.T2, "sensors/T2"),
            (self.acc, "sensors/acceleration"), (self.disp, "sensors/displacement"), (self.actual, "valve/actual"))]
        self.tag = ""
        self.set_run("")
        self.p1.variance, self.p2.variance, self.T1.variance, self.T2.variance = (float(v) for v in variances[:4])
        self.sensors = (self.p1, self.p2, self.T1, self.T2, self.acc, self.disp)

    def set_run(self, tag: str) -> None:
        """Frames of run `tag`: ``<tag>/<frame>`` (a tf-prefix; the plain frame when `tag` is '')."""
        self.tag = tag
        for m, frame in self._framed:
            m.header.frame_id = f"{tag}/{frame}" if tag else frame

    def fill(self, ns: int, sample: SensorSample, truth: Truth) -> None:
        sec, nsec = divmod(ns, NS_PER_S)
        for m in (*self.sensors, self.actual, self.truth):
            st = m.header.stamp
            st.sec, st.nanosec = sec, nsec
        self.clock.clock.sec, self.clock.clock.nanosec = sec, nsec
        self.p1.fluid_pressure = sample.p1
        self.p2.fluid_pressure = sample.p2
        self.T1.temperature = kelvin_to_celsius(sample.T1)
        self.T2.temperature = kelvin_to_celsius(sample.T2)
        self.acc.accel.linear.x = sample.a
        self.disp.position[0] = sample.u
        self.actual.position[0] = truth.area
        self.truth.position = truth_vector(truth)


def truth_vector(tr: Truth) -> list[float]:
    """`Truth` as the TRUTH_FIELDS vector (bools as 0/1)."""
    return [tr.u, tr.v, tr.a, tr.p1, tr.p2, tr.T1, tr.T2, tr.m1, tr.m2, tr.area, tr.F_pneu, tr.F_dist, tr.F_ext,
            tr.F_stop, tr.F_abs, tr.mass, tr.energy, float(tr.impacted), float(tr.bottomed)]


class CommandMessage:
    """The controller's JointTrajectory valve command, reused step to step."""

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.msg = JointTrajectory(joint_names=["valve"])
        self.msg.header.frame_id = spec("valve/command").frame
        self._n = -1

    def fill(self, ns: int, profile: Sequence[float], tag: str = "") -> JointTrajectory:
        """The command for the sample stamped `ns` of run `tag` (frame ``<tag>/valve``)."""
        frame = f"{tag}/valve" if tag else "valve"
        if self.msg.header.frame_id != frame:
            self.msg.header.frame_id = frame
        n = len(profile)
        if n != self._n:
            pts = []
            for j in range(n):
                t = 0.0 if n == 1 else self.dt * j / (n - 1)
                sec, nsec = divmod(int(round(t * NS_PER_S)), NS_PER_S)
                pts.append(JointTrajectoryPoint(positions=[0.0], time_from_start=Duration(sec=sec, nanosec=nsec)))
            self.msg.points = pts
            self._n = n
        set_stamp(self.msg.header.stamp, ns)
        for p, a in zip(self.msg.points, profile, strict=True):
            p.positions[0] = a
        return self.msg


class SignalMessage:
    """The controller's SIGNAL_FIELDS vector, reused step to step."""

    def __init__(self) -> None:
        self.msg = JointState(name=list(SIGNAL_FIELDS), position=[math.nan] * len(SIGNAL_FIELDS))

    def fill(self, ns: int, values: Sequence[float], tag: str = "") -> JointState:
        self.msg.header.frame_id = f"{tag}/controller" if tag else ""
        set_stamp(self.msg.header.stamp, ns)
        self.msg.position = list(values)
        return self.msg


LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


def diagnostics(ns: int, name: str, level: str, message: str, values: dict[str, object]) -> DiagnosticArray:
    st = DiagnosticStatus(level=LEVELS[level], name=name, message=message, hardware_id="absorber_rig",
                          values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
    arr = DiagnosticArray(status=[st])
    set_stamp(arr.header.stamp, ns)
    return arr


class CountingPublisher:
    """An rclpy publisher that counts what it publishes: its n-th message has DDS sequence number n, so
    `sent` (this run: the first and last sequence number) is what a recorder must hold (`SentLog`)."""

    __slots__ = ("pub", "n", "first")

    def __init__(self, pub: Any) -> None:
        self.pub = pub
        self.n = 0
        self.first = 1

    def publish(self, msg: Any) -> None:
        self.pub.publish(msg)
        self.n += 1

    def begin(self) -> None:
        """A new run: its messages start with the next sequence number."""
        self.first = self.n + 1

    def sent(self) -> list[int]:
        """[first, last] sequence number published this run (last < first: none)."""
        return [self.first, self.n]

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pub, name)


def sent_ranges(pubs: Sequence[Any]) -> dict[str, list[int]]:
    """topic -> [first, last] sequence number each `CountingPublisher` of `pubs` sent this run
    (``published_seq`` in the plant's summary.json; the recorder checks its recording against it)."""
    return {p.topic_name: p.sent() for p in pubs if isinstance(p, CountingPublisher)}
