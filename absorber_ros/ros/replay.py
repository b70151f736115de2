"""Replay a recording onto the ROS graph: the recorded serialized bytes, with recorded timing and /clock.

    python -m absorber_ros.ros.replay RUN.mcap [--rate X] [--topics T ...] [--loop] [--wait-subscribers S]

Each topic gets a publisher of its recorded type with its recorded QoS (``offered_qos_profiles``),
and its messages are published as raw CDR (no decode). Time: message i goes out at
t0 + (log_time_i - log_time_0) / rate of wall time (``--rate 0``: as fast as possible). ``/clock``
is replayed as recorded; if it is not among the replayed topics it is generated from the log times.
With ``--loop`` the recording starts over (the clock jumps back, as ``ros2 bag play --loop``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from typing import Any

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from absorber_ros.recording import Recording, open_recording
from absorber_ros.ros.dds import use_profile
from absorber_ros.ros.fastwait import RCLError
from absorber_ros.ros.recorder import message_class
from absorber_ros.ros.replay_plan import (
    PARTIAL_EXIT,
    Plan,
    ReplayRefused,
    add_replay_arguments,
    check_timing,
    make_plan,
)

CLOCK = "/clock"
TICK_S = 0.05
ACK_WAIT_S = 30.0
"""The longest the replay waits, after its last message, for the subscribers to acknowledge every one (reliable
QoS): a subscriber that fell behind gets what it lacks by repair, at the writer's heartbeats, which a loaded
machine spreads out (5 s lost the last quarter of a --rate 0 replay's messages there)."""
"""Longest uninterrupted sleep: SIGINT stops a replay within this (plus one publish)."""


def recorded_qos(metadata: dict[str, str]) -> QoSProfile:
    """The first offered QoS profile of a channel (rosbag2 YAML), reliable depth 1000 if absent."""
    prof: dict[str, Any] = {}
    try:
        profs = yaml.safe_load(metadata.get("offered_qos_profiles", "")) or []
        prof = profs[0] if isinstance(profs, list) and profs and isinstance(profs[0], dict) else {}
    except yaml.YAMLError:
        prof = {}
    rel = str(prof.get("reliability", "reliable"))
    dur = str(prof.get("durability", "volatile"))
    hist = str(prof.get("history", "keep_last"))
    depth = int(prof.get("depth", 1000) or 1000)
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if hist in ("keep_all", "2") else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if rel in ("best_effort", "2") else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if dur in ("transient_local", "1") else DurabilityPolicy.VOLATILE,
    )


class Player:
    """Publishers for the selected topics and the timed publishing loop."""

    def __init__(self, node: Node, rec: Recording, plan: Plan, classes: dict[str, Any]) -> None:
        self.node = node
        self.pubs = {t: node.create_publisher(classes[t], t, recorded_qos(rec.topics[t].metadata)) for t in plan.topics}
        self.clock_pub = None
        if CLOCK not in self.pubs:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = node.create_publisher(Clock, CLOCK, 1000)
            self._clock_msg = Clock()
        self.stream = plan.stream
        self.counts: dict[str, int] = dict.fromkeys(plan.topics, 0)

    def wait_for_subscribers(self, timeout_s: float) -> list[str]:
        """Wait until every publisher, the generated /clock's too, has a subscriber (or `timeout_s`);
        returns the unmatched topics."""
        pubs = {**self.pubs, **({CLOCK: self.clock_pub} if self.clock_pub is not None else {})}
        t_end = time.monotonic() + timeout_s
        while True:
            unmatched = [t for t, p in pubs.items() if p.get_subscription_count() < 1]
            if not unmatched or time.monotonic() >= t_end or not self.ok():
                return unmatched
            time.sleep(0.02)

    def ok(self) -> bool:
        return self.node.context.ok()

    def sleep(self, seconds: float) -> bool:
        """Sleep `seconds` in slices of at most `TICK_S`; False as soon as the context is shut down (SIGINT)."""
        t_end = time.monotonic() + seconds
        while self.ok():
            left = t_end - time.monotonic()
            if left <= 0:
                return True
            time.sleep(min(left, TICK_S))
        return False

    def wait_acked(self, timeout_s: float) -> bool:
        """Until every subscriber acknowledged everything (reliable QoS), `timeout_s` passed or the context shut
        down (SIGINT); True if all was acknowledged. Waits in slices of `TICK_S`."""
        from rclpy.duration import Duration

        t_end = time.monotonic() + timeout_s
        pending = [*self.pubs.values(), *([self.clock_pub] if self.clock_pub else [])]
        while pending and self.ok():
            pending = [p for p in pending if not p.wait_for_all_acked(Duration(nanoseconds=int(TICK_S * 1e9)))]
            if time.monotonic() >= t_end:
                break
        return not pending

    def play_once(self, rate: float) -> bool:
        """Publish the stream once with its recorded timing; False if interrupted."""
        t_first = self.stream[0][0]
        w0 = time.monotonic()
        last_clock = -1
        for log_time, topic, data in self.stream:
            if rate > 0:
                delay = w0 + (log_time - t_first) * 1e-9 / rate - time.monotonic()
                if delay > 0 and not self.sleep(delay):
                    return False
            elif not self.ok():
                return False
            if self.clock_pub is not None and log_time != last_clock:
                self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(log_time, 1_000_000_000)
                self.clock_pub.publish(self._clock_msg)
                last_clock = log_time
            self.pubs[topic].publish(data)
            self.counts[topic] += 1
        return True


def _message_class(rec: Recording, topic: str) -> Any:
    """The rclpy class of a recorded topic's type; `ReplayRefused` if this ROS install has none."""
    msgtype = rec.topics[topic].type
    try:
        return message_class(msgtype)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ReplayRefused(f"{rec.path}: topic {topic} has type {msgtype!r}, which this ROS 2 install does not "
                            f"provide ({type(exc).__name__}: {exc})") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m absorber_ros.ros.replay", description=__doc__.splitlines()[0])
    add_replay_arguments(p)
    return p


def run(args: argparse.Namespace, init_args: list[str] | None = None) -> dict[str, Any]:
    """Check, then play; the JSON line printed (and returned) has the counts and `exit` (0, or 3 if partial)."""
    check_timing(args)
    rec = open_recording(args.mcap)
    plan = make_plan(rec, args.topics, getattr(args, "namespace", None))
    classes = {t: _message_class(rec, t) for t in plan.topics}
    for problem in plan.problems:
        print(f"absorber replay: {problem}", file=sys.stderr)
    use_profile()  # reliable writers' heartbeat every 50 ms (`dds`)
    rclpy.init(args=init_args)
    node = Node("absorber_replay")
    player = Player(node, rec, plan, classes)
    loops = 0
    unmatched: list[str] = []
    interrupted = False
    acked = False
    try:
        if player.sleep(max(0.0, args.delay)) and args.wait_subscribers > 0:
            unmatched = player.wait_for_subscribers(args.wait_subscribers)
        while player.ok() and player.play_once(args.rate):
            loops += 1
            if not args.loop:
                break
        interrupted = not player.ok()
        if not interrupted:  # reliable delivery of the tail before the publishers go away
            acked = player.wait_acked(ACK_WAIT_S)
            if not acked and player.ok():
                print(f"absorber replay: warning: the subscribers had not acknowledged every message {ACK_WAIT_S:g} s "
                      "after the last one (a subscriber too slow, or gone); what they lack is lost",
                      file=sys.stderr, flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    except RCLError:
        if rclpy.ok():
            raise
        interrupted = True  # SIGINT's shutdown of the context won the race with a publish
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    doc = {"file": rec.path, "published_counts": player.counts, "loops": loops,
           "unmatched": unmatched, "complete_recording": rec.complete, "skipped_malformed": plan.skipped,
           "interrupted": interrupted, "acknowledged": acked, "exit": PARTIAL_EXIT if plan.partial else 0}
    print(json.dumps(doc), flush=True)
    return doc


def main(args: Sequence[str] | None = None) -> int:
    from absorber_ros.errors import AbsorberError

    argv = ["replay", *(sys.argv[1:] if args is None else args)]
    try:
        return int(run(build_parser().parse_args(remove_ros_args(argv)[1:]), argv)["exit"])
    except AbsorberError as exc:
        print(f"absorber replay: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
