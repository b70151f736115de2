"""Soak: many consecutive impacts on one long-lived plant_node / controller_node pair (issue 27, Done when).

    PYTHONPATH=. nice python benchmarks/bench_soak.py [--runs 100] [--domain N] [--strategy S]

One pair of node processes (lockstep, `bench_ros.Session`) runs `--runs` impacts through `reset` and
`start_impact`. Per impact: the wall time from `start_impact` to the summary, the plant's own wall
time, and the resident memory (VmRSS) of both processes after it. Every impact must give the same
numbers (lockstep is deterministic); run time and memory must stay flat: the mean of the last ten
within 10 % of the mean of the first ten (the CPU time per impact; the wall times are reported, but on a
shared machine they follow its load). Writes benchmarks/results/soak.{json,md}.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_ros import Session  # noqa: E402
from common import write_results  # noqa: E402

WALL_KEYS = frozenset({"latency_us", "wall_time_s", "steps_per_wall_s", "controller_step_us", "published_seq"})
"""Summary keys that measure the machine, not the run (everything else must repeat exactly)."""
FLAT = 0.10
"""Last ten impacts' mean within this share of the first ten's (run time, memory)."""


def rss_kib(pid: int) -> int:
    """Resident memory of `pid` in KiB (/proc/PID/status VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for {pid}")


def cpu_s(pid: int) -> float:
    """CPU time (user + system) `pid` has used, s (/proc/PID/stat): a run's cost that the load does not inflate."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def numbers(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without what measures the machine."""
    return {k: v for k, v in summary.items() if k not in WALL_KEYS}


def soak(runs: int, out: Path, domain: int, strategy: str = "assumed_kinematics") -> list[dict[str, Any]]:
    """`runs` consecutive impacts on one node pair; one record per impact (numbers, times, memory)."""
    ses = Session("lockstep", out, domain=domain)
    records = []
    try:
        ses.set("controller_node", strategy=strategy)
        ses.set("plant_node", controller_label=strategy)
        ctrl, plant = ses.procs
        for i in range(runs):
            c0 = cpu_s(plant.pid) + cpu_s(ctrl.pid)
            t0 = time.monotonic()
            s = ses.run()
            wall = time.monotonic() - t0
            cpu = cpu_s(plant.pid) + cpu_s(ctrl.pid) - c0
            records.append({"run": i + 1, "numbers": numbers(s), "wall_s": wall, "plant_wall_s": s["wall_time_s"],
                            "cpu_s": cpu,
                            "rss_kib": {"plant_node": rss_kib(plant.pid), "controller_node": rss_kib(ctrl.pid)}})
    finally:
        ses.close()
    return records


def flatness(records: list[dict[str, Any]], key: Any) -> tuple[float, float, float]:
    """(mean of the first ten, of the last ten, last / first - 1) of `key(record)`."""
    first = statistics.mean(key(r) for r in records[:10])
    last = statistics.mean(key(r) for r in records[-10:])
    return first, last, last / first - 1.0


def report(records: list[dict[str, Any]], strategy: str) -> tuple[dict[str, Any], str, list[str]]:
    """The results document, its markdown and the list of what failed (empty: flat and identical)."""
    bad = []
    ref = records[0]["numbers"]
    differ = [r["run"] for r in records if r["numbers"] != ref]
    if differ:
        bad.append(f"runs {differ[:10]} gave other numbers than run 1")
    rows = {"run time (start_impact -> summary), s": lambda r: r["wall_s"],
            "plant wall time, s": lambda r: r["plant_wall_s"],
            "CPU time of both nodes, s": lambda r: r["cpu_s"],
            "plant_node RSS, MiB": lambda r: r["rss_kib"]["plant_node"] / 1024,
            "controller_node RSS, MiB": lambda r: r["rss_kib"]["controller_node"] / 1024}
    lines = [f"# Soak: {len(records)} consecutive impacts on one node pair ({strategy}, lockstep)", "",
             "`PYTHONPATH=. nice python benchmarks/bench_soak.py` (one run, on the shared 2-core machine).", "",
             "| per impact | first ten (mean) | last ten (mean) | change |", "| --- | --- | --- | --- |"]
    flat = {}
    for name, key in rows.items():
        a, b, d = flatness(records, key)
        flat[name] = {"first_ten": a, "last_ten": b, "change": d}
        lines.append(f"| {name} | {a:.3f} | {b:.3f} | {d * 100:+.1f} % |")
        if d > FLAT and "wall" not in name:  # more CPU or memory (less is fine); wall times follow the load
            bad.append(f"{name}: {d * 100:+.1f} % from the first ten to the last ten (allowed {FLAT * 100:.0f} %)")
    lines += ["", f"Numbers identical in every impact: {'yes' if not differ else 'no, runs ' + str(differ[:10])}.",
              f"Peak deceleration {ref.get('peak_deceleration', float('nan')):.3f} m/s², {ref.get('steps')} steps."]
    if bad:
        lines += ["", "**Not flat / not identical:** " + "; ".join(bad)]
    doc = {"runs": len(records), "strategy": strategy, "flat": flat, "identical": not differ, "problems": bad,
           "per_impact": [{k: v for k, v in r.items() if k != "numbers"} for r in records]}
    return doc, "\n".join(lines), bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--domain", type=int, default=38)
    ap.add_argument("--strategy", default="assumed_kinematics")
    a = ap.parse_args()
    if a.runs < 20:
        print("bench_soak: error: --runs must be at least 20 (first and last ten compared)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        records = soak(a.runs, Path(tmp) / "soak", a.domain, a.strategy)
    doc, md, bad = report(records, a.strategy)
    write_results("soak", doc, md)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
