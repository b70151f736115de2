"""The one wait-set module: wait on a few subscriptions and dispatch what they took, for the hot loops.

rclpy's executors rebuild their wait set from every entity of the node (parameter services, QoS
event handlers, timers) on each wait, which costs a few hundred µs in Python; at 10 kHz that is the
whole budget. `TakeSet` waits on just the few subscriptions of a loop (the nodes' control loop, the
recorder's topics) plus the SIGINT guard condition and calls their callbacks directly, as
`rclpy.wait_for_message` does; a node still spins its executor between steps for services,
parameters and timers.

rclpy has no public wait set, so the fast path uses the private one (``rclpy_implementation.WaitSet``
and the subscription handles' ``take_message``, as `rclpy.wait_for_message` does) behind a guard:
it is taken only when the installed rclpy is a tested version (`TESTED_RCLPY`) and has every member
used here. Otherwise, or with ``ABSORBER_PUBLIC_WAIT=1``, `TakeSet` falls back to the public API: the
node's executor (or an own `SingleThreadedExecutor`) ``spin_once`` — the same messages and
callbacks, slower per wait. `wait_path()` says which path is in use.

The writer of each message (``publisher_gid`` in the info dict, 16 bytes, the same GID that
`Node.get_publishers_info_by_topic` shows as ``endpoint_gid``) is what `partner.Partner` pins.
rclpy 7.1 (Jazzy) drops it from the info it returns, so the private path takes the serialized message
through rcl's own ``rcl_take_serialized_message`` (ctypes on the already-loaded librcl) into one
reused buffer per subscription, with the full ``rmw_message_info_t`` (`GidTake`); on the public path
``publisher_gid`` is absent and the writer cannot be checked (`partner` says so).

The cyclic garbage collector is held off the loop as well (`held_collector`): measured in the plant
during a realtime run, its automatic passes came every 3–4 steps, 20–170 µs each, and every ~40
steps a generation-1 pass of 340–690 µs, inside 1 ms deadlines. Reference counting still frees
everything acyclic at once; the cycles wait for `collect_when_idle`.
"""

from __future__ import annotations

import ctypes
import gc
import importlib.metadata
import inspect
import os
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

from rclpy.executors import Executor, ExternalShutdownException, ShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerGuardCondition

TESTED_RCLPY = ("7.1.",)
"""rclpy versions (prefixes) whose private wait set the fast path was tested with (Jazzy)."""
PUBLIC_ENV = "ABSORBER_PUBLIC_WAIT"
"""``1`` forces the public executor path (tests, or an rclpy whose private API misbehaves)."""
_WAITSET_MEMBERS = ("clear_entities", "add_subscription", "add_guard_condition", "wait", "get_ready_entities")


def _rclpy_version() -> str:
    for dist in ("rclpy", "ros-jazzy-rclpy", "ros_rclpy"):
        try:
            return importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return "unknown"


def _private_waitset() -> tuple[Any, str]:
    """rclpy's private WaitSet class, or None and the reason the public path is used."""
    if os.environ.get(PUBLIC_ENV, "") == "1":
        return None, f"{PUBLIC_ENV}=1"
    version = _rclpy_version()
    if not version.startswith(TESTED_RCLPY):
        return None, f"rclpy {version} is not a tested version ({', '.join(TESTED_RCLPY)}x)"
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation as impl

        ws = impl.WaitSet
    except (ImportError, AttributeError) as exc:
        return None, f"rclpy {version} has no private WaitSet ({exc})"
    missing = [m for m in _WAITSET_MEMBERS if not hasattr(ws, m)]
    if missing:
        return None, f"rclpy {version} WaitSet lacks {', '.join(missing)}"
    return ws, f"private rclpy {version} WaitSet"


def _rcl_error() -> type[Exception]:
    """rclpy's RCLError (the C layer's failures: publish, take, init) or, without it, its base RuntimeError."""
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation as impl

        err = impl.RCLError
    except (ImportError, AttributeError):
        return RuntimeError
    return err if isinstance(err, type) and issubclass(err, Exception) else RuntimeError


RCLError = _rcl_error()
"""What rclpy raises when an rcl call fails (no public name for it; RuntimeError where it is missing)."""


def wait_path() -> str:
    """``"private"`` or ``"public"`` and why: the path a `TakeSet` created now takes."""
    ws, why = _private_waitset()
    return f"{'private' if ws is not None else 'public'}: {why}"


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rmw_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


GID_SIZE = 16
"""RMW_GID_STORAGE_SIZE in Jazzy's rmw (7.x)."""


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t (rmw 7.x)
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401


def _loaded_library(name: str) -> str | None:
    """The path of the shared library `name` this process has loaded (rclpy loads rcl and rcutils)."""
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                path = line.rsplit(None, 1)[-1]
                if path.endswith("/" + name):
                    return path
    except OSError:
        return None
    return None


class _Rcl:
    """The two rcl/rcutils calls `GidTake` needs, bound once (None when they cannot be found)."""

    def __init__(self) -> None:
        rcl_path, rcutils_path = _loaded_library("librcl.so"), _loaded_library("librcutils.so")
        if rcl_path is None or rcutils_path is None:
            raise OSError("librcl.so / librcutils.so are not loaded")
        rcl, rcutils = ctypes.CDLL(rcl_path), ctypes.CDLL(rcutils_path)
        self.take = rcl.rcl_take_serialized_message
        self.take.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.POINTER(_MessageInfo),
                              ctypes.c_void_p]
        self.take.restype = ctypes.c_int32
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        self.allocator = rcutils.rcutils_get_default_allocator()
        self.init = rcutils.rcutils_uint8_array_init
        self.init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        self.init.restype = ctypes.c_int32
        self.fini = rcutils.rcutils_uint8_array_fini
        self.fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        self.fini.restype = ctypes.c_int32


_RCL: list[_Rcl | None] = []


def _rcl() -> _Rcl | None:
    if not _RCL:
        try:
            _RCL.append(_Rcl())
        except (OSError, AttributeError):
            _RCL.append(None)
    return _RCL[0]


class GidTake:
    """Take one subscription's messages serialized, with the writer's GID (``rcl_take_serialized_message``).

    `take()` returns (CDR bytes, info dict) or None when nothing is queued; the dict has the keys rclpy's
    take gives plus ``publisher_gid`` (bytes). Typed subscriptions get their message deserialized."""

    def __init__(self, sub: Any, rcl: _Rcl) -> None:
        self.rcl = rcl
        self.sub = sub
        self.pointer = sub.handle.pointer
        self.raw = bool(sub.raw)
        self.msg_type = sub.msg_type
        self.arr = _Uint8Array()
        self.info = _MessageInfo()
        if rcl.init(ctypes.byref(self.arr), 256, ctypes.byref(rcl.allocator)) != RCL_RET_OK:
            raise OSError("rcutils_uint8_array_init failed")
        self._open = True

    def take(self) -> tuple[Any, dict[str, Any]] | None:
        r = self.rcl.take(self.pointer, ctypes.byref(self.arr), ctypes.byref(self.info), None)
        if r == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if r != RCL_RET_OK:
            raise RCLError(f"rcl_take_serialized_message failed ({r}) on {self.sub.topic_name}")
        data = ctypes.string_at(self.arr.buffer, self.arr.buffer_length)
        i = self.info
        info = {"source_timestamp": i.source_timestamp, "received_timestamp": i.received_timestamp,
                "publication_sequence_number": i.publication_sequence_number,
                "reception_sequence_number": i.reception_sequence_number or None,
                "publisher_gid": bytes(i.publisher_gid.data)}
        if self.raw:
            return data, info
        from rclpy.serialization import deserialize_message

        return deserialize_message(data, self.msg_type), info

    def close(self) -> None:
        if self._open:
            self._open = False
            self.rcl.fini(ctypes.byref(self.arr))


def _wants_info(callback: Callable[..., Any]) -> bool:
    """Whether `callback` takes (message, message_info), as rclpy decides for subscriptions."""
    try:
        inspect.signature(callback).bind(object())
        return False
    except TypeError:
        return True


class TakeSet:
    """Wait on `subs` only and dispatch every message taken to the subscription's callback.

    A callback of one argument gets the message, of two the message and its info dict
    (``publication_sequence_number``, ...), as with rclpy's executors; on the private path the dict
    also holds ``publisher_gid`` (`GidTake`).
    """

    def __init__(self, node: Node, subs: Sequence[Any], services: Sequence[Any] = ()) -> None:
        self.subs = list(subs)
        self.services = list(services)
        self.service_ready = False
        """After `poll`: a request to one of `services` is waiting (the node spins its executor for it now)."""
        self.context = node.context
        waitset, self.why = _private_waitset()
        self.public = waitset is None
        self._stack = ExitStack()
        if self.public:
            self._init_public(node)
            return
        self.node_guards = [g.handle for g in node.guards]  # e.g. the `Waker`'s: a stop ends the wait at once
        self.ws = waitset(len(self.subs), 1 + len(self.node_guards), 0, 0, len(self.services), 0,
                          self.context.handle)
        self.gc = SignalHandlerGuardCondition(context=self.context)
        self._stack.callback(self.gc.destroy)
        self.handles = [s.handle for s in self.subs]
        self.service_handles = [s.handle for s in self.services]
        for h in (*self.handles, *self.service_handles, *self.node_guards):
            self._stack.enter_context(h)  # keep the handles alive while the wait set refers to them
        self._gc_handle = self.gc.handle
        self._stack.enter_context(self._gc_handle)
        self._gc_ptr = self._gc_handle.pointer
        rcl = _rcl()
        self.writers_known = rcl is not None
        """Whether the info dicts carry ``publisher_gid`` (the private path with rcl's own take)."""
        self._entries = []
        for h, s in zip(self.handles, self.subs, strict=True):
            info = _wants_info(s.callback)
            gid = None
            if info and rcl is not None:
                gid = GidTake(s, rcl)
                self._stack.callback(gid.close)
            self._entries.append((h, s.msg_type, s.raw, s.callback, info, gid))

    # -- public fallback: the executor dispatches, counting wrappers tell how many messages came -----
    def _init_public(self, node: Node) -> None:
        self.writers_known = False
        self._count = 0
        executor = node.executor
        if executor is None:
            executor = SingleThreadedExecutor(context=self.context)
            executor.add_node(node)
            self._stack.callback(executor.shutdown)
            self._stack.callback(executor.remove_node, node)
        self.executor: Executor = executor
        for s in self.subs:
            original = s.callback
            s.callback = self._counting(original)
            self._stack.callback(setattr, s, "callback", original)

    def _counting(self, cb: Callable[..., Any]) -> Callable[..., Any]:
        if _wants_info(cb):
            def counted_info(msg: Any, info: Any) -> None:
                self._count += 1
                cb(msg, info)
            return counted_info

        def counted(msg: Any) -> None:
            self._count += 1
            cb(msg)
        return counted

    def _poll_public(self, timeout_ns: int) -> int:
        before = self._count
        try:
            self.executor.spin_once(timeout_sec=max(0, int(timeout_ns)) * 1e-9)
            while self.context.ok():  # the rest of the burst, without waiting
                n = self._count
                self.executor.spin_once(timeout_sec=0)
                if self._count == n:
                    break
        except (ExternalShutdownException, ShutdownException):
            return -1
        if not self.context.ok():
            return -1
        return self._count - before

    def poll(self, timeout_ns: int) -> int:
        """Wait up to `timeout_ns` (ns), dispatch what arrived; the number of messages, or -1 on shutdown."""
        if self.public:
            return self._poll_public(timeout_ns)
        ws = self.ws
        ws.clear_entities()
        for h in self.handles:
            ws.add_subscription(h)
        for h in self.service_handles:
            ws.add_service(h)
        ws.add_guard_condition(self._gc_handle)
        for h in self.node_guards:
            ws.add_guard_condition(h)
        ws.wait(max(0, int(timeout_ns)))
        guards = ws.get_ready_entities("guard_condition")
        if self._gc_ptr in guards or not self.context.ok():
            return -1
        self.service_ready = bool(self.service_handles) and bool(ws.get_ready_entities("service"))
        if not ws.get_ready_entities("subscription"):
            return 0
        # drain every subscription, not only the ready ones: the messages of one step arrive in a burst,
        # and a take that finds nothing is far cheaper than another wait-set round
        n = 0
        for h, typ, raw, cb, info, gid in self._entries:
            while True:
                got = h.take_message(typ, raw) if gid is None else gid.take()
                if got is None:
                    break
                if info:
                    cb(got[0], got[1])
                else:
                    cb(got[0])
                n += 1
        return n

    def close(self) -> None:
        self._stack.close()


class Waker:
    """Ends a node's waits at once on a signal or a stop request, so that idle waits can be long (no polling).

    rclpy's own signal handling is off in the nodes (`entry.StopRequest`): a Python signal handler runs
    only after the C wait returns. Here the C-level handler's wakeup byte (`signal.set_wakeup_fd`) and
    `StopRequest.request` (from the lifeline's thread) go to one pipe; a thread reading it triggers a guard
    condition of the node, which the executor and every `TakeSet` of the node wait on."""

    def __init__(self, node: Node, stop: Any) -> None:
        self.guard = node.create_guard_condition(lambda: None)
        r, w = os.pipe()
        os.set_blocking(w, False)
        self._r = r
        if threading.current_thread() is threading.main_thread():
            signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        stop.wake_fd = w
        threading.Thread(target=self._run, name="absorber-waker", daemon=True).start()

    def _run(self) -> None:
        while True:
            try:
                if not os.read(self._r, 64):
                    return
            except OSError:
                return
            try:
                self.guard.trigger()
            except Exception:  # the node or context is gone: nothing left to wake
                return


IDLE_WAIT_S = 1.0
"""How long an idle node waits for anything (services, parameters, messages and `Waker` all end it at once)."""
BUSY_WAIT_S = 0.005
"""The wait while a start waits for its subscribers or a run finishes (the watch timer's period)."""


def idle_wait(timer: Any, idle: bool) -> float:
    """The executor's wait for a node that is `idle` (nothing to watch) or not; the node's 5 ms watch
    `timer` runs only when there is something to watch (an idle plant polled at 200 Hz: 0.13 s CPU/s)."""
    if idle:
        if not timer.is_canceled():
            timer.cancel()
        return IDLE_WAIT_S
    if timer.is_canceled():
        timer.reset()
    return BUSY_WAIT_S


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
