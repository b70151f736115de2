"""Readers of the per-step messages straight from their CDR bytes (raw subscriptions on the hot path).

rclpy's typed take builds a Python message object per sample (measured ~11 µs for a FluidPressure,
against ~1.5 µs for the raw take); the loop needs only the stamp and one or a few numbers of each.
These readers decode exactly those from the standard CDR encoding (XCDR1, either byte order) of the
common_interfaces types, so the wire format and the topic types stay the standard ones.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from ..errors import CommandError

NS_PER_S = 1_000_000_000
_ENDIAN = {0: ">", 1: "<"}  # second byte of the encapsulation header: CDR_BE / CDR_LE


class WireError(ValueError):
    """The bytes are not a CDR message of the expected type."""


def _order(buf: bytes) -> str:
    if len(buf) < 16 or buf[1] not in _ENDIAN:
        raise WireError(f"not a CDR message ({len(buf)} bytes, encapsulation {bytes(buf[:2]).hex()})")
    return _ENDIAN[buf[1]]


def _header(buf: bytes, e: str) -> tuple[int, int]:
    """(stamp in ns, offset after std_msgs/Header); offsets count from the start of `buf`."""
    sec, nsec, n = struct.unpack_from(e + "iII", buf, 4)
    return sec * NS_PER_S + nsec, 16 + n


def _align(off: int, size: int) -> int:
    return off + (-(off - 4) % size)


def _f64(buf: bytes, off: int, e: str) -> tuple[float, int]:
    off = _align(off, 8)
    return struct.unpack_from(e + "d", buf, off)[0], off + 8


def _u32(buf: bytes, off: int, e: str) -> tuple[int, int]:
    off = _align(off, 4)
    return struct.unpack_from(e + "I", buf, off)[0], off + 4


def _skip_strings(buf: bytes, off: int, e: str) -> int:
    n, off = _u32(buf, off, e)
    for _ in range(n):
        k, off = _u32(buf, off, e)
        off += k
    return off


def frame_tag(buf: bytes) -> str:
    """The run id a per-step message carries: `header.frame_id` up to its first ``/`` ('' if it has none).

    The plant stamps its frames ``<run id>/<frame>`` (a tf-prefix), the controller answers with
    ``<run id>/valve``; see msgs_doc/protocol.md, Identity."""
    try:
        e = _order(buf)
        n = struct.unpack_from(e + "I", buf, 12)[0]
    except struct.error as exc:
        raise WireError(f"truncated message: {exc}") from None
    if n == 0 or 16 + n > len(buf):
        return ""
    frame = bytes(buf[16:16 + n - 1])
    cut = frame.find(b"/")
    return frame[:cut].decode("ascii", "replace") if cut > 0 else ""


def stamped_f64(buf: bytes) -> tuple[int, float]:
    """(stamp ns, first float64 after the header): FluidPressure.fluid_pressure, Temperature.temperature,
    AccelStamped.accel.linear.x."""
    try:
        e = _order(buf)
        ns, off = _header(buf, e)
        return ns, _f64(buf, off, e)[0]
    except struct.error as exc:
        raise WireError(f"truncated message: {exc}") from None


def joint_position0(buf: bytes) -> tuple[int, float]:
    """(stamp ns, position[0] or NaN if empty) of a sensor_msgs/JointState."""
    try:
        e = _order(buf)
        ns, off = _header(buf, e)
        off = _skip_strings(buf, off, e)
        n, off = _u32(buf, off, e)
        return ns, (_f64(buf, off, e)[0] if n else math.nan)
    except struct.error as exc:
        raise WireError(f"truncated message: {exc}") from None


def trajectory_profile(buf: bytes) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, positions[0] of every point) of a trajectory_msgs/JointTrajectory valve command;
    `CommandError` if it has no points or a point without positions."""
    try:
        e = _order(buf)
        ns, off = _header(buf, e)
        off = _skip_strings(buf, off, e)  # joint_names
        n_pts, off = _u32(buf, off, e)
        if n_pts == 0:
            raise CommandError("valve command has no points")
        prof = []
        for i in range(n_pts):
            first = math.nan
            for field in range(4):  # positions, velocities, accelerations, effort
                k, off = _u32(buf, off, e)
                if k:
                    if field == 0:
                        first = _f64(buf, off, e)[0]
                    off = _align(off, 8) + 8 * k
                elif field == 0:
                    raise CommandError(f"`points[{i}].positions` is empty")
            off = _align(off, 4) + 8  # time_from_start: int32 sec, uint32 nanosec
            prof.append(first)
        if off > len(buf):
            raise WireError(f"truncated message: needs {off} bytes, has {len(buf)}")
        return ns, tuple(prof)
    except struct.error as exc:
        raise WireError(f"truncated message: {exc}") from None


READERS: dict[str, Callable[[bytes], tuple[int, float]]] = {
    "sensor_msgs/msg/FluidPressure": stamped_f64,
    "sensor_msgs/msg/Temperature": stamped_f64,
    "geometry_msgs/msg/AccelStamped": stamped_f64,
    "sensor_msgs/msg/JointState": joint_position0,
}
"""The stamp-and-value reader of each sensor topic type."""
