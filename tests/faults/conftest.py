"""Fault tests (issue 9): the tests/ folder's helpers importable from here too."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
