"""`plant_node` entry point (Jazzy idiom: init, spin, clean shutdown; exit 2 on a bad scenario)."""

from __future__ import annotations

import gc
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

from absorber_ros.errors import AbsorberError
from absorber_ros.ros import params as rp


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        from .node import PlantNode

        node = PlantNode()
        executor = rp.make_executor(node)
        gc.collect()
        gc.freeze()  # long-lived objects out of the collector's way: no multi-ms gen-2 pauses mid-run
        node.spin(executor)
        code = node.exit_code
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except _rclpy.RCLError:
        if rclpy.ok():
            raise
        # else SIGINT's shutdown of the context won the race with a publish: a clean stop like the others
    except AbsorberError as exc:
        print(f"plant_node: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None:
            code = code or node.exit_code
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
