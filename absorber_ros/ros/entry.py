"""The nodes' `main()` (Jazzy idiom: init, spin, clean shutdown), shared by plant_node and controller_node."""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..errors import AbsorberError
from . import params as rp
from .dds import use_profile
from .fastwait import RCLError, Waker
from .names import RosNameError, check_environment

SHUTDOWN_REPORT_S = 3.0
"""A node still alive this long after SIGINT/SIGTERM writes every thread's stack to stderr (its log), so
a stop that hangs (the launcher kills it after its grace) says where it hung."""


class StopRequest:
    """A stop asked for by a signal handler or the lifeline's thread, carried out by the node's spin loop.

    A Python signal handler runs in the main thread between two bytecodes, wherever it is: also
    inside `Context.ok()`, which holds the context's lock (a plain `threading.Lock`) and which the
    loops call on every wait. A `try_shutdown` from the handler then waits for that lock for ever: a
    controller_node outlived its launcher that way (CI, 2026-12-21). And rclpy's own handler shuts the
    context down from its signal thread, concurrently with whatever the main thread is publishing; a
    stop mid-run then crashed the plant now and then (SIGSEGV seen in CI). So the handler only records
    the reason (one assignment, no lock) and writes a byte to the `Waker`'s pipe, the loop's wait ends at once
    (`running`), and
    `run_node` destroys the node and shuts the context down from the main thread."""

    def __init__(self) -> None:
        self.reason: str | None = None
        self.wake_fd: int | None = None
        """Written to on a request (`fastwait.Waker`): the loop's wait returns at once, however long it is."""

    def request(self, reason: str) -> None:
        if self.reason is None:
            self.reason = reason
        if self.wake_fd is not None:
            try:
                os.write(self.wake_fd, b"\0")  # async-signal-safe, no lock
            except OSError:
                pass


STOP = StopRequest()
"""This process's one stop request (a node process holds one node)."""


def running(context: Context) -> bool:
    """The spin loops' condition: no stop asked for and the context still up."""
    return STOP.reason is None and context.ok()


def constructed(node: Node, construct: Callable[[], None]) -> None:
    """Run `construct` (the rest of a node's `__init__`, after rclpy's); if it raises (a refused parameter), the
    partly built node's ROS entities are destroyed (rclpy's `Node.destroy_node`) before the error goes on. Else
    they live as long as the error's traceback (which holds the node: a handler or a log record may keep it) and
    are torn down whenever its last reference goes, maybe after the context's shutdown."""
    try:
        construct()
    except BaseException:
        Node.destroy_node(node)
        machine = getattr(node, "_state_machine", None)  # a managed node's: it holds the node handle too
        if machine is not None:
            machine.destroy_when_not_in_use()
        raise


def transition(node: Node, name: str, work: Callable[[], str | None],
               undo: Callable[[], None] | None = None) -> TransitionCallbackReturn:
    """One lifecycle transition's work (a node's ``on_configure`` etc.): `work` returns None when done
    (SUCCESS) or the reason it refuses now (FAILURE: the node stays where it was, the reason is logged). A
    `work` that raises (a refused scenario or parameter) is undone (`undo`) and refused with its message,
    which `autostart` re-raises (exit 2). rclpy itself would swallow the exception and say nothing."""
    try:
        why = work()
    except Exception as exc:  # every failure is reported; the node stays where it was
        node.refusal = exc  # type: ignore[attr-defined]
        if undo is not None:
            undo()
        node.get_logger().error(f"{name} refused: {exc}")
        return TransitionCallbackReturn.FAILURE
    if why:
        node.get_logger().warn(f"{name} refused: {why}")
        return TransitionCallbackReturn.FAILURE
    return TransitionCallbackReturn.SUCCESS


class Transitions:
    """The lifecycle callbacks a managed node of the rig shares: each transition's work is the node's
    `_configure` / `_activate` / `_deactivate` / `_unconfigure` through `transition`; `on_shutdown` is the node's."""

    def on_configure(self, state: Any) -> TransitionCallbackReturn:
        return transition(self, "configure", self._configure, self._unconfigure)  # type: ignore[arg-type, attr-defined]

    def on_activate(self, state: Any) -> TransitionCallbackReturn:
        return transition(self, "activate", self._activate)  # type: ignore[arg-type, attr-defined]

    def on_deactivate(self, state: Any) -> TransitionCallbackReturn:
        return transition(self, "deactivate", self._deactivate)  # type: ignore[arg-type, attr-defined]

    def on_cleanup(self, state: Any) -> TransitionCallbackReturn:
        return transition(self, "cleanup", self._unconfigure)  # type: ignore[arg-type, attr-defined]

    def on_error(self, state: Any) -> TransitionCallbackReturn:
        self._unconfigure()  # type: ignore[attr-defined]
        return TransitionCallbackReturn.SUCCESS


def guard_transitions(node: Any) -> None:
    """Refuse, with a reason in the log, a `change_state` request the node's state does not allow (activate
    while active, cleanup mid-run): rclpy would raise from the service callback and the node would die."""
    srv = node._service_change_state
    inner = srv.callback

    def change_state(req: Any, resp: Any) -> Any:
        allowed = {tid: label for tid, label, *_ in node._state_machine.available_transitions}
        wanted = req.transition.label or ""
        ok = wanted in allowed.values() if wanted else req.transition.id in allowed
        if not ok:
            node.get_logger().warn(f"transition {wanted or req.transition.id} refused: the node is "
                                   f"{state_label(node)}; allowed now: {', '.join(allowed.values())}")
            resp.success = False
            return resp
        return inner(req, resp)

    srv.callback = change_state


def start_managed(node: Any) -> None:
    """A managed node's start: transitions it cannot take now are refused (`guard_transitions`); with its
    `autostart` parameter (the default) it configures and activates now, as a plain ``ros2 run`` expects,
    and a refused configuration raises its error (`run_node`: exit 2 with the message). Without it, the node
    waits unconfigured for ``ros2 lifecycle set NODE configure`` (the launch file drives the transitions)."""
    guard_transitions(node)
    node.activate_when_spinning = False
    if not rp.value(node, "autostart"):
        node.get_logger().info("unconfigured; waiting for the lifecycle transitions (autostart false)")
        return
    node.refusal = None
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        exc = node.refusal
        raise exc if isinstance(exc, BaseException) else AbsorberError("configure failed (see the log)")
    node.activate_when_spinning = True  # `run_node` activates it right before its loop starts


def activate_now(node: Any) -> None:
    """Autostart's `activate`, the last thing before the spin loop: an active controller subscribes, and a plant
    waiting for it must never see it subscribed while it is still setting up (a cold first run then counted
    late and foreign messages)."""
    if getattr(node, "activate_when_spinning", False):
        node.activate_when_spinning = False
        if node.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise AbsorberError("activate failed (see the log)")


def state_label(node: Any) -> str:
    """The node's lifecycle state (``unconfigured``, ``inactive``, ``active``, ...)."""
    return str(node._state_machine.current_state[1])


def _stop_on(signum: int, frame: object) -> None:
    """SIGINT/SIGTERM/SIGHUP: ask the loop to stop (`StopRequest`); a stop that hangs reports its stacks."""
    STOP.request(signal.Signals(signum).name)
    faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S, exit=False)


def run_node(make: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """Create the node, spin it until shutdown; the exit code: 2 for a bad scenario or parameter (the
    message names it), else the node's own `exit_code` (0 unless it failed a run; 1 for an aborted run).
    A ROS_DOMAIN_ID or a namespace remap that ROS would refuse is refused before `rclpy.init` (`names`)."""
    try:
        check_environment(os.environ, sys.argv[1:] if args is None else args)
    except RosNameError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        return 2
    use_profile()  # reliable writers' heartbeat every 50 ms (`dds`)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: the terminal closed on the whole group
        signal.signal(sig, _stop_on)
    node = None
    code = 0
    try:
        node = make()
        if isinstance(node, Node):
            Waker(node, STOP)  # idle waits may be long: a signal or a stop request still ends them at once
        executor = rp.make_executor(node)
        gc.collect()
        gc.freeze()  # long-lived objects out of the collector's way: no multi-ms gen-2 pauses mid-run
        activate_now(node)
        node.spin(executor)  # type: ignore[attr-defined]  # PlantNode / ControllerNode.spin
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RCLError:
        if rclpy.ok():
            raise
        # else SIGINT's shutdown of the context won the race with a publish: a clean stop like the others
    except AbsorberError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        # a teardown that hangs says where (a controller refusing its strategy hung after its message once in CI)
        faulthandler.dump_traceback_later(SHUTDOWN_REPORT_S, exit=False)
        if node is not None:
            node.destroy_node()  # (a plant stopped mid-run writes the run here, marked aborted: exit 1)
            code = code or int(getattr(node, "exit_code", 0))
        rclpy.try_shutdown()
    return code
