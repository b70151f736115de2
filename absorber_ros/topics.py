"""The ROS 2 interface contract as plain data (no rclpy): topics, types, units, QoS, named vectors.

`msgs_doc/` documents exactly this table; the nodes create exactly these topics; the recorder
writes their QoS and types into the MCAP. Topic names are relative to the node namespace
(default ``/absorber``) unless they start with ``/``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace

from .physics.plant import SensorSample, new_sample


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile in rosbag2's vocabulary."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 1000


DATA_QOS = QosSpec(depth=100_000)
"""Every data topic: reliable, volatile, keep-last 100 000. A reliable writer keeps each message until
every reader acknowledged it, up to this depth, so a recorder may fall that far behind (10 s of a
10 kHz run; ≥ 45 s of lockstep) and still get everything; acknowledged messages are dropped at once,
so the depth costs no memory while readers keep up (benchmarks/results/recording.md)."""
LATCHED_QOS = QosSpec(durability="transient_local", depth=1)


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract."""

    name: str
    type: str
    unit: str
    rate: str
    publisher: str
    subscribers: tuple[str, ...]
    description: str
    qos: QosSpec = DATA_QOS
    frame: str = ""


TRUTH_FIELDS = ("u", "v", "a", "p1", "p2", "T1", "T2", "m1", "m2", "Av", "F_pneu", "F_dist", "F_ext", "F_stop",
                "F_abs", "mass", "energy", "impacted", "bottomed")
"""Names (JointState.name) and order of the ground-truth vector, SI units (K for temperatures)."""

SIGNAL_FIELDS = ("a_opt", "dF", "a_pred", "stage", "compute_us", "fault", "A_act_pred", "M_eq", "foreign")
"""Names and order of the controller's signal vector; `stage` indexes control.STAGES, `fault` is 0/1,
`A_act_pred` the actual valve opening predicted for the end of the step (m²), `M_eq` the mass used (kg),
`foreign` counts the sensor messages from other runs the controller dropped so far."""

NS = "/absorber"

TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(f"{NS}/sensors/p1", "sensor_msgs/msg/FluidPressure", "Pa", "control rate", "plant_node",
              ("controller_node",), "chamber 1 (downstream) pressure; NaN = missing sample", frame="chamber1"),
    TopicSpec(f"{NS}/sensors/p2", "sensor_msgs/msg/FluidPressure", "Pa", "control rate", "plant_node",
              ("controller_node",), "chamber 2 (upstream) pressure; NaN = missing sample", frame="chamber2"),
    TopicSpec(f"{NS}/sensors/T1", "sensor_msgs/msg/Temperature", "degC", "control rate", "plant_node",
              ("controller_node",), "chamber 1 gas temperature (message unit °C; K inside)", frame="chamber1"),
    TopicSpec(f"{NS}/sensors/T2", "sensor_msgs/msg/Temperature", "degC", "control rate", "plant_node",
              ("controller_node",), "chamber 2 gas temperature (message unit °C; K inside)", frame="chamber2"),
    TopicSpec(f"{NS}/sensors/acceleration", "geometry_msgs/msg/AccelStamped", "m/s^2", "control rate",
              "plant_node", ("controller_node",), "piston acceleration along the stroke (accel.linear.x)",
              frame="piston"),
    TopicSpec(f"{NS}/sensors/displacement", "sensor_msgs/msg/JointState", "m", "control rate", "plant_node",
              ("controller_node",), "piston displacement u (position[0], joint 'piston')", frame="piston"),
    TopicSpec(f"{NS}/valve/command", "trajectory_msgs/msg/JointTrajectory", "m^2", "control rate",
              "controller_node", ("plant_node",),
              "valve opening over the coming step: points spaced over dt, positions[0] = area; "
              "header.stamp = the stamp of the sample it answers", frame="valve"),
    TopicSpec(f"{NS}/valve/actual", "sensor_msgs/msg/JointState", "m^2", "control rate", "plant_node", (),
              "actual effective valve area after the actuator (position[0], joint 'valve')", frame="valve"),
    TopicSpec(f"{NS}/truth", "sensor_msgs/msg/JointState", "SI", "control rate", "plant_node", (),
              "ground truth for analysis (name = TRUTH_FIELDS, position = values); the controller never "
              "subscribes"),
    TopicSpec(f"{NS}/controller/signals", "sensor_msgs/msg/JointState", "SI", "control rate", "controller_node",
              ("plant_node",), "controller internals (name = SIGNAL_FIELDS, position = values); the plant "
              "reads them into its run trace (parameter record_signals)"),
    TopicSpec("/clock", "rosgraph_msgs/msg/Clock", "s", "control rate", "plant_node",
              ("controller_node",), "simulated time"),
    TopicSpec("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", "-", "low rate (every 100 steps and on events)",
              "plant_node, controller_node", (), "status: missed deadlines, faults, bad input"),
)


def check_namespace(namespace: str) -> str:
    """`namespace` as an absolute ROS namespace (``/absorber``, ``/rig2``), or a ValueError naming the rule."""
    ns = "/" + namespace.strip("/")
    parts = ns[1:].split("/")
    ok = ns != "/" and all(p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p)
                           for p in parts)
    if not ok:
        raise ValueError(f"namespace {namespace!r} is not a ROS namespace: one or more '/'-separated names of "
                         "letters, digits and '_', each starting with a letter or '_'")
    return ns


def contract(namespace: str = NS) -> tuple[TopicSpec, ...]:
    """The topic table of a rig in `namespace`.

    In the default ``/absorber`` the clock and the diagnostics are the ROS-wide ``/clock`` and
    ``/diagnostics``; in any other namespace they move into it (``/rig2/clock``), so that two rigs on one
    domain share nothing: each controller follows its own plant's clock, each recording holds one run.
    """
    ns = check_namespace(namespace)
    if ns == NS:
        return TOPICS
    return tuple(replace(t, name=ns + (t.name[len(NS):] if t.name.startswith(NS + "/") else t.name))
                 for t in TOPICS)


def matching(name: str, names: Iterable[str]) -> list[str]:
    """The names equal to `name` or ending in ``/name`` (``truth``, ``sensors/p1``)."""
    key = name.strip("/")
    return [n for n in names if n == name or n.endswith("/" + key)]


def select_unique(names: Iterable[str], available: Sequence[str]) -> list[str]:
    """Each of `names` resolved by `matching` to exactly one of `available`, or a ValueError saying which."""
    out = []
    for n in names:
        hits = matching(n, available)
        if len(hits) != 1:
            raise ValueError(f"topic {n!r} is {'ambiguous' if hits else 'unknown'}; known: {', '.join(available)}")
        out.append(hits[0])
    return out


def spec(short: str) -> TopicSpec:
    """The contract entry named `short` or ending in ``/short`` (``"sensors/p1"``, ``"/clock"``, ``"truth"``)."""
    hits = [t for t in TOPICS if t.name in matching(short, [t.name])]
    if len(hits) != 1:
        raise KeyError(short)
    return hits[0]


ZERO_CELSIUS = 273.15
"""K at 0 °C: sensor_msgs/Temperature is in °C by definition; the core works in K."""


def kelvin_to_celsius(T: float) -> float:
    return T - ZERO_CELSIUS


def celsius_to_kelvin(c: float) -> float:
    return c + ZERO_CELSIUS


def as_received(sample: SensorSample) -> SensorSample:
    """The sample as a controller sees it after the message boundary (T in K -> °C -> K).

    The in-process loop feeds its controller through this too, so a controller gets bit-identical
    inputs in-process and over ROS 2 (the K -> °C -> K round trip may change the last bit).
    """
    return received(sample.t, sample.step, sample.p1, sample.p2, sample.T1, sample.T2, sample.a, sample.u)


def received(t: float, step: int, p1: float, p2: float, T1: float, T2: float, a: float, u: float) -> SensorSample:
    """`as_received` of the sample with these values (the in-process loop's way, one object per step): the
    round trip of `kelvin_to_celsius` then `celsius_to_kelvin`, written out (two calls fewer per value)."""
    z = ZERO_CELSIUS
    return new_sample(t=t, step=step, p1=p1, p2=p2, T1=(T1 - z) + z, T2=(T2 - z) + z, a=a, u=u)
