"""Memory over a long run: a 100 000-step lockstep run over ROS 2, and the same impact in-process with --trace.

    python benchmarks/bench_memory.py [--steps N]

The run is the default impact with `control.post_stop` stretched so that it takes N steps (passive
controller: the controller's cost is not what is measured). The plant's resident set is sampled from
/proc every 50 ms; the growth is the peak minus the resident set when the run started (after the
kernel warm-up and the safe-area tuning). Target: <= 50 MB for 100 000 steps.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import write_results

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable


def rss_mb(pid: int) -> float | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    m = re.search(r"VmRSS:\s+(\d+) kB", text)
    return int(m.group(1)) / 1024 if m else None


def pid_of(fragment: str, module: str) -> int | None:
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if fragment in cmd and f"-m {module}" in cmd:
                return int(d.name)
    return None


def post_stop_for(steps: int) -> float:
    return min(10.0, max(0.0, (steps - 380) * 1e-4))


def ros_run(steps: int, tmp: Path) -> dict[str, float]:
    out = tmp / "ros"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONPATH=str(ROOT),
               ROS_DOMAIN_ID=os.environ.get("ROS_DOMAIN_ID", "77"))
    p = subprocess.Popen([PY, "-m", "absorber_ros", "run", "--controller", "passive", "--no-record", "--out", str(out),
                          "--set", f"control.post_stop={post_stop_for(steps)}", "--set", "control.duration_max=11.0",
                          "--json", "--timeout", "3600"],
                         cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    start = peak = None
    pid = None
    while p.poll() is None:
        if pid is None:
            pid = pid_of(str(out), "plant_node")
        if pid is not None:
            logs = list(tmp.glob("ros.partial-*/plant_node.log"))
            started = bool(logs) and " started" in logs[0].read_text()
            r = rss_mb(pid)
            if r is not None and started:
                start = r if start is None else start
                peak = r if peak is None else max(peak, r)
        time.sleep(0.05)
    o, e = p.communicate()
    if p.returncode != 0:
        raise SystemExit(f"absorber run failed: {e}")
    import json

    d = json.loads(o)
    return {"steps": d["steps"], "rss_start_mb": start or 0.0, "rss_peak_mb": peak or 0.0,
            "growth_mb": (peak or 0.0) - (start or 0.0), "steps_per_wall_s": d["steps_per_wall_s"]}


def sim_run(steps: int, tmp: Path) -> dict[str, float]:
    code = ("import resource, sys, time\n"
            "from absorber_ros.scenario_file import load_scenario\n"
            "from absorber_ros.sim import simulate\n"
            "simulate(load_scenario('default'), 'passive').trace.write_csv('/dev/null')  # imports, kernel, oracle\n"
            f"s = load_scenario('default', {{'control.post_stop': {post_stop_for(steps)}, "
            "'control.duration_max': 11.0})\n"
            "base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
            "r = simulate(s, 'passive')\n"
            f"r.trace.write_csv('{tmp / 'trace.csv'}')\n"
            "peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024\n"
            "print(r.summary.run.steps, base, peak)\n")
    o = subprocess.run([PY, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                       text=True, check=True).stdout.split()
    n, base, peak = int(o[0]), float(o[1]), float(o[2])
    return {"steps": n, "rss_start_mb": base, "rss_peak_mb": peak, "growth_mb": peak - base}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100_000)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        ros = ros_run(a.steps, tmp)
        sim = sim_run(a.steps, tmp)
    md = "\n".join([
        "# Memory over a long run (`python benchmarks/bench_memory.py`)", "",
        "| path | steps | RSS at start | peak RSS | growth | target |", "| --- | --- | --- | --- | --- | --- |",
        f"| plant_node, lockstep over ROS 2 | {ros['steps']} | {ros['rss_start_mb']:.0f} MB | "
        f"{ros['rss_peak_mb']:.0f} MB "
        f"| {ros['growth_mb']:.1f} MB ({ros['growth_mb'] * 1024 / max(ros['steps'], 1):.2f} kB/step) | <= 50 MB |",
        f"| in-process `simulate` + trace.csv | {sim['steps']} | {sim['rss_start_mb']:.0f} MB | "
        f"{sim['rss_peak_mb']:.0f} MB | {sim['growth_mb']:.1f} MB | <= 50 MB |", "",
        f"Lockstep speed over the long run: {ros['steps_per_wall_s']:.0f} steps/s.",
    ])
    write_results("memory", {"ros": ros, "sim": sim}, md)


if __name__ == "__main__":
    main()
