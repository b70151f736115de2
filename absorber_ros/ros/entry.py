"""The nodes' `main()` (Jazzy idiom: init, spin, clean shutdown), shared by plant_node and controller_node."""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..errors import AbsorberError
from . import params as rp
from .fastwait import RCLError


def run_node(make: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """Create the node, spin it until shutdown; the exit code: 2 for a bad scenario or parameter (the
    message names it), else the node's own `exit_code` (0 unless it failed a run)."""
    rclpy.init(args=args)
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
        if node is not None:
            node.destroy_node()  # (a plant stopped mid-run writes the run here, marked aborted: exit 1)
            code = code or int(getattr(node, "exit_code", 0))
        rclpy.try_shutdown()
    return code
