"""A dedicated wait set for the per-step topics: the hot path without the executor's per-wait rebuild.

rclpy's executors rebuild their wait set from every entity of the node (parameter services, QoS
event handlers, timers) on each wait, which costs a few hundred µs in Python; at 10 kHz that is the
whole budget. `TakeSet` waits on just the few subscriptions of the control loop (plus the SIGINT
guard condition) and calls their callbacks directly, as `rclpy.wait_for_message` does; the node
still spins its executor between steps for services, parameters and timers.

The cyclic garbage collector is held off the loop as well (`held_collector`): measured in the plant
during a realtime run, its automatic passes came every 3–4 steps, 20–170 µs each, and every ~40
steps a generation-1 pass of 340–690 µs, inside 1 ms deadlines. Reference counting still frees
everything acyclic at once; the cycles wait for `collect_when_idle`.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition


class TakeSet:
    """Wait on `subs` only and dispatch every message taken to the subscription's callback."""

    def __init__(self, node: Node, subs: Sequence[Any]) -> None:
        self.subs = list(subs)
        self.context = node.context
        self.ws = _rclpy.WaitSet(len(self.subs), 1, 0, 0, 0, 0, self.context.handle)
        self.gc = SignalHandlerGuardCondition(context=self.context)
        self._stack = ExitStack()
        self.handles = [s.handle for s in self.subs]
        for h in self.handles:
            self._stack.enter_context(h)  # keep the handles alive while the wait set refers to them
        self._gc_handle = self.gc.handle
        self._stack.enter_context(self._gc_handle)
        self._entries = [(h, s.msg_type, s.raw, s.callback) for h, s in zip(self.handles, self.subs, strict=True)]

    def poll(self, timeout_ns: int) -> int:
        """Wait up to `timeout_ns` (ns), dispatch what arrived; the number of messages, or -1 on shutdown."""
        ws = self.ws
        ws.clear_entities()
        for h in self.handles:
            ws.add_subscription(h)
        ws.add_guard_condition(self._gc_handle)
        ws.wait(max(0, int(timeout_ns)))
        if ws.get_ready_entities("guard_condition") or not self.context.ok():
            return -1
        if not ws.get_ready_entities("subscription"):
            return 0
        # drain every subscription, not only the ready ones: the messages of one step arrive in a burst,
        # and a take that finds nothing is far cheaper than another wait-set round
        n = 0
        for h, typ, raw, cb in self._entries:
            while True:
                got = h.take_message(typ, raw)
                if got is None:
                    break
                cb(got[0])
                n += 1
        return n

    def close(self) -> None:
        self._stack.close()
        self.gc.destroy()


IDLE_COLLECT_PENDING = 1000
"""Young objects pending before `collect_when_idle` runs a collection."""


@contextmanager
def held_collector() -> Iterator[None]:
    """No automatic garbage collection inside the block (restored after); see `collect_when_idle`."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def collect_when_idle() -> None:
    """Collect the cycles now, between runs or steps, if enough young objects are pending."""
    if gc.get_count()[0] >= IDLE_COLLECT_PENDING:
        gc.collect()


def scheduler() -> str:
    """This thread's scheduling policy and priority as a user sets them (e.g. ``chrt -f 50``)."""
    import os

    pol = os.sched_getscheduler(0)
    names = {os.SCHED_OTHER: "SCHED_OTHER", os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}
    name = names.get(pol, f"policy {pol}")
    prio = os.sched_getparam(0).sched_priority
    return f"{name} {prio}" if pol in (os.SCHED_FIFO, os.SCHED_RR) else name
