"""`python -m plant_node [--ros-args ...]`."""

import sys

from plant_node.main import main

sys.exit(main(sys.argv))
