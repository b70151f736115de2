"""The nodes' `main()` (Jazzy idiom: init, spin, clean shutdown), shared by plant_node and controller_node."""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..errors import AbsorberError
from . import params as rp
from .fastwait import RCLError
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
    the reason (one assignment, no lock), the loop ends within one wait (<= 10 ms, `running`), and
    `run_node` destroys the node and shuts the context down from the main thread."""

    def __init__(self) -> None:
        self.reason: str | None = None

    def request(self, reason: str) -> None:
        if self.reason is None:
            self.reason = reason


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
        raise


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
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):  # SIGHUP: the terminal closed on the whole group
        signal.signal(sig, _stop_on)
    node = None
    code = 0
    try:
        node = make()
        executor = rp.make_executor(node)
        gc.collect()
        gc.freeze()  # long-lived objects out of the collector's way: no multi-ms gen-2 pauses mid-run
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
