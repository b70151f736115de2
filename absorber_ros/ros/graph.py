"""Graph checks for tests and tools: wait for topics with types (launch_testing_ros `WaitForTopics` style)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node

from ..lifeline import proc_stat
from .dds import use_profile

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
        use_profile()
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


TEST_DOMAINS = 120
"""How many domains a test run cycles through when it takes them from `ROS_DOMAIN_ID`: with 4 xdist workers, 30
each. A participant killed without its goodbye stays in the others' graph until its lease ends (Fast DDS: 20 s); a
run on a domain used seconds before saw a killed run's controller_node and refused to start ("another absorber
run"), so `next_domain_id` also keeps a domain out of use for `REUSE_S` after it handed it out."""


def _domain_range() -> tuple[int, int]:
    """The domains tests use: `ABSORBER_TEST_DOMAINS=lo-hi` if set; else the `TEST_DOMAINS` domains from
    `ROS_DOMAIN_ID` on (moved down to end at 232), so a user who keeps to a domain keeps the tests near it; else
    21-140. Separate ranges let test runs share one machine; under pytest-xdist each worker takes its own share
    (`worker_share`), so parallel tests never meet either."""
    return worker_share(*_whole_range())


def _whole_range() -> tuple[int, int]:
    """The range of the whole test run (`_domain_range` before the xdist split)."""
    text = os.environ.get("ABSORBER_TEST_DOMAINS")
    if text is None:
        base = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if not base:
            return 21, 20 + TEST_DOMAINS
        if not base.isdigit() or not 0 <= int(base) <= 232:
            raise ValueError(f"ROS_DOMAIN_ID must be an integer 0-232, got {base!r} (or set ABSORBER_TEST_DOMAINS)")
        lo = min(int(base), 233 - TEST_DOMAINS)
        return lo, lo + TEST_DOMAINS - 1
    try:
        lo, hi = (int(x) for x in text.split("-"))
    except ValueError:
        raise ValueError(f"ABSORBER_TEST_DOMAINS must be 'lo-hi' with 0 <= lo <= hi <= 232, got {text!r}") from None
    if not 0 <= lo <= hi <= 232:
        raise ValueError(f"ABSORBER_TEST_DOMAINS must be 'lo-hi' with 0 <= lo <= hi <= 232, got {text!r}")
    return lo, hi


MIN_WORKER_DOMAINS = 2
"""The fewest domains an xdist worker may have: with one, each test would start its nodes in the domain where the
previous test's are still being torn down (the cycling is what keeps consecutive tests apart)."""


def worker_share(lo: int, hi: int) -> tuple[int, int]:
    """This pytest-xdist worker's slice of `lo`-`hi`: worker ``gwK`` of ``N`` (`PYTEST_XDIST_WORKER`,
    `PYTEST_XDIST_WORKER_COUNT`, which xdist sets in each worker) takes the K-th of N equal consecutive slices, the
    last one the remainder too; outside xdist, the whole range."""
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None:
        return lo, hi
    count_text = os.environ.get("PYTEST_XDIST_WORKER_COUNT", "")
    if not (worker.startswith("gw") and worker[2:].isdigit() and count_text.isdigit()
            and int(worker[2:]) < int(count_text)):
        raise ValueError(f"PYTEST_XDIST_WORKER must be gwK with K below PYTEST_XDIST_WORKER_COUNT, got "
                         f"{worker!r} of {count_text!r} (pytest-xdist sets both)")
    k, n = int(worker[2:]), int(count_text)
    size = (hi - lo + 1) // n
    if size < MIN_WORKER_DOMAINS:
        raise ValueError(f"ABSORBER_TEST_DOMAINS {lo}-{hi} is {hi - lo + 1} domains: too few for {n} xdist "
                         f"workers (each needs at least {MIN_WORKER_DOMAINS}); give a wider range or fewer "
                         "workers (-n)")
    first = lo + k * size
    return first, hi if k == n - 1 else first + size - 1


_NEXT: list[int] = []
_RANGE: list[tuple[int, int]] = []
"""The range, read once: a test that sets `ROS_DOMAIN_ID` for its child processes must not move it."""


def next_domain_id() -> int:
    """A fresh ROS_DOMAIN_ID per test (cycling through `_domain_range`) so tests never see each other: the next
    one that no live process was started on (`busy_domains`: a node an earlier test left stopping, another test
    run's); when every one is, the next in turn after `BUSY_WAIT_S` of waiting for one to end."""
    if not _RANGE:
        _RANGE.append(_domain_range())
    lo, hi = _RANGE[0]
    start = _NEXT[0] if _NEXT and lo <= _NEXT[0] <= hi else lo
    order = [*range(start, hi + 1), *range(lo, start)]
    t_end = time.monotonic() + BUSY_WAIT_S
    while True:
        busy, now = busy_domains(), time.monotonic()
        free = [x for x in order if x not in busy]
        d = next((x for x in free if now - _HANDED.get(x, -math.inf) >= REUSE_S), None)
        if d is not None or now > t_end:
            break
        time.sleep(0.2)
    if d is None:  # the least recently handed out of the free ones, else the next in turn
        d = min(free, key=lambda x: _HANDED.get(x, -math.inf)) if free else start
    _HANDED[d] = time.monotonic()
    _NEXT[:] = [lo if d >= hi else d + 1]
    return d


BUSY_WAIT_S = 20.0
"""How long `next_domain_id` waits for a domain of its range to be free of live processes and of recent use."""
REUSE_S = 25.0
"""A domain handed out this recently is not handed out again (`next_domain_id`): Fast DDS's 20 s lease, during
which a participant killed without its goodbye is still in the graph, and a margin."""
_HANDED: dict[int, float] = {}


def busy_domains() -> set[int]:
    """The domains a live process of this machine other than this one and its parents was started on
    (`ROS_DOMAIN_ID` in its environment, read from /proc; empty where there is no /proc)."""
    mine = {os.getpid()}
    pid = os.getppid()
    while pid > 1 and pid not in mine:
        mine.add(pid)
        st = proc_stat(pid)
        pid = 0 if st is None else st[1]
    out: set[int] = set()
    try:
        pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    except OSError:
        return out
    for p in pids:
        if p in mine:
            continue
        try:
            with open(f"/proc/{p}/environ", "rb") as fh:
                env = fh.read()
        except OSError:  # gone, a zombie, or not ours to read
            continue
        for item in env.split(b"\0"):
            if item.startswith(b"ROS_DOMAIN_ID="):
                v = item[len(b"ROS_DOMAIN_ID="):]
                if v.isdigit():
                    out.add(int(v))
                break
    return out

