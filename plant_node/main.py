"""`plant_node` entry point: `absorber_ros.ros.entry.run_node` (exit 2 on a bad scenario)."""

from __future__ import annotations

import sys

from absorber_ros.ros.entry import run_node


def main(args: list[str] | None = None) -> int:
    from .node import PlantNode

    return run_node(PlantNode, "plant_node", args)


if __name__ == "__main__":
    sys.exit(main())
