"""Graph checks for tests and tools: wait for topics with types (launch_testing_ros `WaitForTopics` style)."""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node

ROS_INTERNAL = frozenset({"/rosout", "/parameter_events"})
LIFECYCLE_TOPIC = "transition_event"
"""Every managed node's own ``<node>/transition_event`` (lifecycle_msgs/TransitionEvent), as ROS 2 creates it."""


def ros_internal(name: str) -> bool:
    """A topic ROS 2 itself creates for every node (or every managed node), not one of the rig's contract."""
    return name in ROS_INTERNAL or name.endswith("/" + LIFECYCLE_TOPIC)


def missing_topics(node: Node, expected: Mapping[str, str]) -> dict[str, str]:
    """Expected topics (name -> type) that the graph does not show with that type right now."""
    have = dict(node.get_topic_names_and_types())
    return {n: t for n, t in expected.items() if t not in have.get(n, [])}


def wait_for_topics(node: Node, expected: Mapping[str, str], timeout: float) -> dict[str, str]:
    """Poll the graph until every expected topic has its type, or `timeout` s; returns what is missing."""
    deadline = time.monotonic() + timeout
    while True:
        miss = missing_topics(node, expected)
        if not miss or time.monotonic() > deadline:
            return miss
        time.sleep(0.05)


class Probe:
    """An rclpy node in its own `Context` on `domain_id` (with-statement); for tests and tools."""

    def __init__(self, domain_id: int, name: str = "absorber_probe", namespace: str | None = None) -> None:
        """`name`/`namespace`: a probe that stands in for a node's partner (a test playing the plant to a
        controller) takes the partner's name in the rig's namespace: the nodes take per-step messages only
        from their partner's writers (`ros.partner`)."""
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(name, context=self.context, namespace=namespace)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, cond: Any, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return bool(cond())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _domain_range() -> tuple[int, int]:
    """`ABSORBER_TEST_DOMAINS=lo-hi` (default 21-40): separate ranges let test runs share one machine."""
    text = os.environ.get("ABSORBER_TEST_DOMAINS", "21-40")
    try:
        lo, hi = (int(x) for x in text.split("-"))
    except ValueError:
        raise ValueError(f"ABSORBER_TEST_DOMAINS must be 'lo-hi' with 0 <= lo <= hi <= 232, got {text!r}") from None
    if not 0 <= lo <= hi <= 232:
        raise ValueError(f"ABSORBER_TEST_DOMAINS must be 'lo-hi' with 0 <= lo <= hi <= 232, got {text!r}")
    return lo, hi


_NEXT: list[int] = []


def next_domain_id() -> int:
    """A fresh ROS_DOMAIN_ID per test (cycling through `ABSORBER_TEST_DOMAINS`) so tests never see each other."""
    lo, hi = _domain_range()
    d = _NEXT[0] if _NEXT and lo <= _NEXT[0] <= hi else lo
    _NEXT[:] = [lo if d >= hi else d + 1]
    return d
