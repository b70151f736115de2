"""`make bench`: every benchmark (`bench_*.py`) in turn at its defaults; each writes NAME.{json,md} into
benchmarks/results/local/ (git-ignored), or into the committed benchmarks/results/ with `--update-results`.

    python benchmarks/run_all.py [--quick] [--update-results] [--only NAME ...]

`--quick` passes `--quick` to the benchmarks that have it (a smoke run: not the figures the docs quote). The
ROS benchmarks use your `ROS_DOMAIN_ID` (bench_ros: it and the next one; bench_recording and bench_memory as
their docstrings say).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
QUICK = frozenset({"bench_campaign.py", "bench_ros.py"})
"""The benchmarks that take `--quick`."""


def scripts() -> list[Path]:
    return sorted(HERE.glob("bench_*.py"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke runs where a benchmark has --quick")
    ap.add_argument("--update-results", action="store_true",
                    help="write the committed benchmarks/results/ (default: benchmarks/results/local/)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="these benchmarks only (e.g. plant analyze)")
    a = ap.parse_args(argv)
    chosen = scripts()
    if a.only:
        names = {f"bench_{n.removeprefix('bench_').removesuffix('.py')}.py" for n in a.only}
        unknown = names - {s.name for s in chosen}
        if unknown:
            ap.error(f"--only: no benchmark {', '.join(sorted(unknown))}; have {', '.join(s.name for s in chosen)}")
        chosen = [s for s in chosen if s.name in names]
    failed = []
    for script in chosen:
        argv_ = [sys.executable, str(script)] + (["--quick"] if a.quick and script.name in QUICK else []) + (
            ["--update-results"] if a.update_results else [])
        print(f"=== {script.name}", flush=True)
        t0 = time.perf_counter()
        rc = subprocess.run(argv_, cwd=HERE.parent).returncode
        print(f"=== {script.name}: exit {rc} after {time.perf_counter() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(script.name)
    if failed:
        print("failed:", ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
