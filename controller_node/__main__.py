"""`python -m controller_node [--ros-args ...]`."""

import sys

from controller_node.main import main

sys.exit(main(sys.argv))
