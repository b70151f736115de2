"""Helpers for the benchmarks: machine description, the command line and result files.

Results go to `benchmarks/results/local/` (git-ignored) unless the command line says `--update-results`; then to
`benchmarks/results/`, the committed files the README's and the guide's tables are rendered from
(`python benchmarks/render.py`). Every script takes the flag, since this module takes it off `sys.argv` on import.
"""

from __future__ import annotations

import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
"""The committed results (the docs' source)."""
LOCAL = RESULTS / "local"
"""Where a benchmark writes by default: git-ignored, so a run changes no tracked file."""
UPDATE_FLAG = "--update-results"
COMMAND = shlex.join(["python", f"benchmarks/{Path(sys.argv[0]).name}", *sys.argv[1:]])
"""The command line as run (with `--update-results` if given), stored in each result file."""
UPDATE = UPDATE_FLAG in sys.argv[1:]
if UPDATE:
    sys.argv.remove(UPDATE_FLAG)


def out_dir() -> Path:
    """`RESULTS` with `--update-results`, else `LOCAL`; created."""
    d = RESULTS if UPDATE else LOCAL
    d.mkdir(parents=True, exist_ok=True)
    return d


def machine() -> dict[str, Any]:
    """Python version and the interpreter behind the venv (builds differ: Debian's has PGO and LTO), machine,
    cores, date."""
    return {"python": platform.python_version(), "interpreter": os.path.realpath(sys.executable),
            "machine": platform.machine(), "cpus": os.cpu_count(),
            "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}


def write_results(name: str, data: dict[str, Any], markdown: str) -> Path:
    """NAME.json (with the machine, the date and the command) and NAME.md in `out_dir()`; returns the JSON's path."""
    d = out_dir()
    data = {"machine": machine(), "command": COMMAND, **{k: v for k, v in data.items() if k != "command"}}
    (d / f"{name}.json").write_text(json.dumps(data, indent=2) + "\n")
    (d / f"{name}.md").write_text(markdown.rstrip() + "\n")
    print(markdown)
    print(f"wrote {d / name}.json and .md" + ("" if UPDATE else f" (untracked; {UPDATE_FLAG} writes {RESULTS})"))
    return d / f"{name}.json"


def best_of(fn, repeat: int = 7) -> float:
    """Smallest wall time of `repeat` calls (s): the least disturbed measurement."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
