"""How long the README's two commands take: `make demo` (and, with `--with-test`, `make test`), as a user runs them.

    python benchmarks/bench_make.py [--with-test] [--update-results]

Runs `make demo` twice from the checkout (the first may include `make setup`'s reinstall when the sources changed;
the second has `.venv` up to date) and, with `--with-test`, `make test` once (the whole suite: run it on a machine
of its own). Writes make.{json,md}; the README's timing line is rendered from it (`benchmarks/render.py`).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import write_results  # noqa: E402


def timed(target: str) -> dict[str, object]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    t0 = time.perf_counter()
    r = subprocess.run(["make", target], cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    tail = (r.stdout + r.stderr).strip().splitlines()[-1:] or [""]
    return {"target": target, "wall_s": wall, "exit": r.returncode, "reinstalled": "pip install" in r.stdout,
            "last_line": tail[0][:300]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--with-test", action="store_true", help="also time `make test` (the whole suite)")
    a = ap.parse_args()
    data: dict[str, object] = {"demo": [timed("demo"), timed("demo")], "load": os.getloadavg()}
    if a.with_test:
        data["test"] = timed("test")
    lines = ["# The README's two commands", "", "| command | wall | exit | reinstalled first |", "| --- | ---: | ---: | --- |"]
    for r in [*data["demo"], *([data["test"]] if "test" in data else [])]:  # type: ignore[list-item]
        lines.append(f"| `make {r['target']}` | {r['wall_s']:.0f} s | {r['exit']} | {r['reinstalled']} |")
    write_results("make", data, "\n".join(lines))
    return 0 if all(r["exit"] == 0 for r in data["demo"]) else 1  # type: ignore[union-attr]


if __name__ == "__main__":
    sys.exit(main())
