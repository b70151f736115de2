"""The same runs on several Python interpreters: speed and identical numbers.

`python benchmarks/bench_interpreter.py [PYTHON ...]` (default: the interpreter running it), each a venv's python with the project's
dependencies (`make setup VENV=DIR PY=INTERPRETER`). For each: a fixed pure-Python loop, the 8 IPC strategies
of one robustness grid point (6 impacts, best of 3), and a digest of 60 runs (default, noisy and realistic,
two impacts each, every strategy incl. passive_tuned: summaries without wall times, every trace column but
`compute_us`). Alternated in rounds, so that the VM's changing speed falls on all of them alike. Writes
results/interpreter.{json,md}.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from common import write_results

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import hashlib, json, math, os, platform, sys, time
from dataclasses import replace
from absorber_ros.campaign.spec import all_strategies
from absorber_ros.scenario_file import load_scenario
from absorber_ros.sim import simulate
from absorber_ros.tuning import tuned_area

def loop(n=300_000):
    s, d = 0.0, {}
    for i in range(n):
        a, b, c = i * 0.5, i + 1.0, math.sqrt(i + 1.0)
        s += a * b - c if a < b else c
        d[i & 255] = s
    return s

def at(s0, m, v, k=0.0):
    return replace(s0, impact=replace(s0.impact, mass=m, velocity=v), disturbance=replace(s0.disturbance, stiffness=k))

ipc = [n for n in all_strategies() if n not in ("passive", "passive_tuned")]
d0 = load_scenario("default")
point = [at(d0, m, v) for m in (3.0, 5.0, 7.0) for v in (3.5, 5.0)]
for s in point[:2]:
    for n in ipc:
        simulate(s, n)
loop_ms = ipc_ms = math.inf
for _ in range(3):
    t0 = time.perf_counter(); loop(); loop_ms = min(loop_ms, (time.perf_counter() - t0) * 1e3)
    t0 = time.perf_counter()
    for s in point:
        for n in ipc:
            simulate(s, n)
    ipc_ms = min(ipc_ms, (time.perf_counter() - t0) * 1e3 / len(point))
h = hashlib.sha256()
for base in ("default", "noisy", "realistic"):
    b = load_scenario(base)
    for s in (at(b, 3.0, 3.5), at(b, 6.5, 5.5, 2000.0)):
        for n in all_strategies():
            if n == "passive_tuned":
                r = simulate(replace(s, passive=replace(s.passive, area=tuned_area(s))), "passive")
            else:
                r = simulate(s, n)
            m = {k: v for k, v in r.metrics.items() if k != "timing" and "us" not in k and "wall" not in k}
            h.update(json.dumps(m, sort_keys=True, default=str).encode())
            for c in sorted(r.trace.columns):
                if c != "compute_us":
                    h.update(c.encode() + r.trace.columns[c].tobytes())
print(json.dumps({"python": platform.python_version(), "interpreter": os.path.realpath(sys.executable),
                  "loop_ms": loop_ms, "ipc_point_ms": ipc_ms, "digest_60_runs": h.hexdigest()[:16]}))
"""


def probe(python: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([python, "-c", PROBE], capture_output=True, text=True, env=env, cwd=ROOT, timeout=1200)
    if out.returncode != 0:
        raise SystemExit(f"{python}: {out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pythons", nargs="*", default=[sys.executable],
                   help="venv interpreters with the project's dependencies (default: this one, alone)")
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    rounds = [[probe(py) for py in a.pythons] for _ in range(a.rounds)]
    rows = []
    for i, py in enumerate(a.pythons):
        got = [r[i] for r in rounds]
        rows.append({**got[0], "venv": py, "loop_ms": min(g["loop_ms"] for g in got),
                     "ipc_point_ms": min(g["ipc_point_ms"] for g in got),
                     "digests": sorted({g["digest_60_runs"] for g in got})})
    ref = rows[0]
    lines = ["# The same runs on several interpreters", "",
             f"`python benchmarks/bench_interpreter.py {' '.join(a.pythons)}` ({a.rounds} alternated rounds, "
             "best of each). Pure-Python loop: a fixed 300 000-iteration loop. IPC point: the 8 IPC strategies "
             "over 6 default impacts, per impact. Digest: 60 runs' summaries and traces (wall times left out).", "",
             "| venv | interpreter | pure-Python loop | IPC point | vs the first | digest of 60 runs |",
             "| --- | --- | ---: | ---: | ---: | --- |"]
    for r in rows:
        lines.append(f"| {r['venv']} | {r['interpreter']} ({r['python']}) | {r['loop_ms']:.1f} ms | "
                     f"{r['ipc_point_ms']:.1f} ms | {r['ipc_point_ms'] / ref['ipc_point_ms']:.3f} | "
                     f"{', '.join(r['digests'])} |")
    same = len({d for r in rows for d in r["digests"]}) == 1
    lines += ["", "Identical numbers on every interpreter: " + ("**yes**" if same else "**NO**")]
    write_results("interpreter", {"rows": rows, "identical": same}, "\n".join(lines))
    sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
