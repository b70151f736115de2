"""The raw CDR readers of the hot path against rclpy's own serialization of the standard types."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("rclpy")

from builtin_interfaces.msg import Duration  # noqa: E402
from geometry_msgs.msg import AccelStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState, Temperature  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from absorber_ros.errors import CommandError  # noqa: E402
from absorber_ros.ros import wire  # noqa: E402

FRAMES = ["", "a", "ab", "abc", "absorber_chamber_1", "x" * 7]


def _stamp(m, sec: int, nsec: int) -> None:
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec


@pytest.mark.parametrize("frame", FRAMES)
def test_stamped_value_readers_match_rclpy(frame: str) -> None:
    p = FluidPressure(fluid_pressure=123456.789, variance=4.0)
    t = Temperature(temperature=-12.5, variance=0.25)
    a = AccelStamped()
    a.accel.linear.x, a.accel.linear.y = -350.25, 7.0
    for i, m in enumerate((p, t, a)):
        m.header.frame_id = frame
        _stamp(m, 3 + i, 100_000 * (i + 1))
    assert wire.stamped_f64(serialize_message(p)) == (3 * wire.NS_PER_S + 100_000, 123456.789)
    assert wire.stamped_f64(serialize_message(t)) == (4 * wire.NS_PER_S + 200_000, -12.5)
    assert wire.stamped_f64(serialize_message(a)) == (5 * wire.NS_PER_S + 300_000, -350.25)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("names", [[], ["piston"], ["a", "bcd", "efghi"]])
def test_joint_state_reader_matches_rclpy(frame: str, names: list[str]) -> None:
    js = JointState(name=names, position=[0.0423, 1.0][: max(1, len(names))], velocity=[9.0])
    js.header.frame_id = frame
    _stamp(js, 0, 999_999_999)
    assert wire.joint_position0(serialize_message(js)) == (999_999_999, 0.0423)
    empty = JointState(name=names)
    ns, v = wire.joint_position0(serialize_message(empty))
    assert ns == 0 and math.isnan(v)


@pytest.mark.parametrize("frame", FRAMES)
def test_trajectory_reader_matches_rclpy(frame: str) -> None:
    pts = [JointTrajectoryPoint(positions=[1e-5 * (j + 1), 7.0], velocities=[1.0] * j, effort=[2.0],
                                time_from_start=Duration(sec=0, nanosec=25_000 * j)) for j in range(5)]
    msg = JointTrajectory(joint_names=["valve"], points=pts)
    msg.header.frame_id = frame
    _stamp(msg, 1, 500)
    ns, prof = wire.trajectory_profile(serialize_message(msg))
    assert ns == wire.NS_PER_S + 500
    assert prof == tuple(1e-5 * (j + 1) for j in range(5))


def test_trajectory_reader_refuses_what_the_plant_refuses() -> None:
    with pytest.raises(CommandError, match="no points"):
        wire.trajectory_profile(serialize_message(JointTrajectory(joint_names=["valve"])))
    bad = JointTrajectory(points=[JointTrajectoryPoint(positions=[1e-5]), JointTrajectoryPoint()])
    with pytest.raises(CommandError, match=r"points\[1\]\.positions"):
        wire.trajectory_profile(serialize_message(bad))


def test_truncated_or_foreign_bytes_are_a_wire_error() -> None:
    good = serialize_message(JointTrajectory(points=[JointTrajectoryPoint(positions=[1e-5, 2e-5])]))
    for cut in (3, 10, 20, 40, 66):  # the message proper ends at byte 72 (rclpy pads the buffer)
        with pytest.raises(wire.WireError):
            wire.trajectory_profile(good[:cut])
    with pytest.raises(wire.WireError, match="encapsulation"):
        wire.stamped_f64(b"\x00\x07" + bytes(30))
