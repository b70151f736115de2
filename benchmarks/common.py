"""Helpers for the benchmarks: machine description and result files."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict[str, Any]:
    """Python version and the interpreter behind the venv (builds differ: Debian's has PGO and LTO), machine,
    cores, date."""
    return {"python": platform.python_version(), "interpreter": os.path.realpath(sys.executable),
            "machine": platform.machine(), "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}


def write_results(name: str, data: dict[str, Any], markdown: str) -> None:
    """benchmarks/results/NAME.json and NAME.md."""
    RESULTS.mkdir(exist_ok=True)
    data = {"machine": machine(), **data}
    (RESULTS / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown.rstrip() + "\n")
    print(markdown)


def best_of(fn, repeat: int = 7) -> float:
    """Smallest wall time of `repeat` calls (s): the least disturbed measurement."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
