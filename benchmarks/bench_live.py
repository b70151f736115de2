"""Live view benchmark: does serving Foxglove disturb a run? Runs with and without `--live`, interleaved.

    PYTHONPATH=. nice python benchmarks/bench_live.py [--pairs N] [--client-nice N] [--update-results]

1. Lockstep (default scenario, assumed_kinematics): `absorber run` without `--live`, then with `--live` and one
   Foxglove-protocol client (tests/test_live_client.py) subscribed to every channel (`--live-wait`, so the impact
   starts once it subscribed), N pairs. The run's numbers must be bit-identical to the in-process simulation's
   (every key of `simulate().metrics` but the wall-clock ones); the wall time ratio is the median over the pairs
   of the run's own `wall_time_s` with / without (target <= 1.10), the whole command's wall time beside it.
2. Realtime at real_time_factor 0.1: the missed-deadline share (missed / steps) with and without, N pairs
   (target: with <= 1.2x without).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests"))

from common import COMMAND, write_results  # noqa: E402

from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402

TIMING_KEYS = {"controller_step_us", "version"}
URL = re.compile(r"live view at (ws://[^\s:]+:\d+)")
P1 = "/absorber/sensors/p1"


def env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONPATH=str(ROOT), MPLBACKEND="Agg")


def run(out: Path, live: bool, *argv: str, client_nice: int = 0) -> dict[str, Any]:
    """One `absorber run` (with `--live` and a subscribed client process if `live`, at `client_nice`); its summary
    and wall times."""
    cmd = [sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--json", *argv]
    if live:
        cmd += ["--live", "127.0.0.1:0", "--live-wait", "45"]
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=ROOT, env=env(next_domain_id()), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    client = None
    err: list[str] = []
    assert p.stderr is not None and p.stdout is not None
    if live:
        while True:
            line = p.stderr.readline()
            err.append(line)
            m = URL.search(line)
            if m or not line:
                break
        assert m, "".join(err)
        client = subprocess.Popen(["nice", "-n", str(client_nice), sys.executable,
                                   str(Path(__file__).resolve().parent / "live_client.py"), m.group(1)],
                                  stdout=subprocess.PIPE, text=True)
        assert client.stdout is not None and client.stdout.readline().strip() == "subscribed"
    drain = threading.Thread(target=lambda: err.append(p.stderr.read()), daemon=True)  # type: ignore[union-attr]
    drain.start()
    stdout = p.stdout.read()
    p.wait(600)
    wall = time.perf_counter() - t0
    drain.join(5)
    if p.returncode != 0:
        raise SystemExit(f"run failed ({p.returncode}):\n{''.join(err)[-3000:]}")
    summary = json.loads(stdout)
    received = None
    if client is not None:
        out_c, _ = client.communicate(timeout=60)
        received = json.loads(out_c.strip().splitlines()[-1]).get(P1, 0)
    recorded = json.loads((out / "recording.json").read_text())["recorded_counts"].get(P1)
    return {"summary": summary, "command_wall_s": wall, "run_wall_s": summary.get("wall_time_s"),
            "client_p1": received, "recorded_p1": recorded}


WALL_COUNTERS = {"late_commands", "foreign_messages"}
"""Counters of what the machine did, not of the physics: a command later than --command-timeout (load), sensor
messages of another run on the same domain. Listed per run, not part of "bit-identical"."""


def identical(summary: dict[str, Any], ref: dict[str, Any]) -> tuple[bool, float, dict[str, Any]]:
    """Bit-identical to the in-process metrics (but the wall-clock keys and counters)? The largest relative
    difference, and the counters that differed ({key: (in-process, this run)})."""
    same, worst, counters = True, 0.0, {}
    for k, v in ref.items():
        if k in TIMING_KEYS:
            continue
        w = summary.get(k)
        if k in WALL_COUNTERS:
            if w != v:
                counters[k] = (v, w)
        elif isinstance(v, float) and isinstance(w, float):
            if not (v == w or (math.isnan(v) and math.isnan(w))):
                same = False
                worst = max(worst, abs(v - w) / max(abs(v), abs(w), 1e-300))
        elif v != w:
            same = False
    return same, worst, counters


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=9)
    ap.add_argument("--client-nice", type=int, default=0, metavar="N",
                    help="the client process' niceness (default 0; a viewer on its own machine costs the rig none)")
    args = ap.parse_args()
    ref = simulate(load_scenario("default"), "assumed_kinematics").metrics
    tmp = Path(tempfile.mkdtemp(prefix="bench_live_"))
    lock: dict[str, list[dict[str, Any]]] = {"without": [], "with": []}
    rt: dict[str, list[dict[str, Any]]] = {"without": [], "with": []}
    for i in range(args.pairs):
        for key, live in (("without", False), ("with", True)):
            lock[key].append(run(tmp / f"lock_{key}_{i}", live, client_nice=args.client_nice))
    for i in range(args.pairs):
        for key, live in (("without", False), ("with", True)):
            rt[key].append(run(tmp / f"rt_{key}_{i}", live, "--timing", "realtime", "--real-time-factor", "0.1",
                               client_nice=args.client_nice))
    ident = [identical(r["summary"], ref) for r in lock["with"] + lock["without"]]
    ratios = [w["run_wall_s"] / o["run_wall_s"] for w, o in zip(lock["with"], lock["without"], strict=True)]
    cmd_ratios = [w["command_wall_s"] / o["command_wall_s"] for w, o in zip(lock["with"], lock["without"],
                                                                            strict=True)]

    def share(r: dict[str, Any]) -> float:
        s = r["summary"]
        return s["missed_deadlines"] / max(1, s["steps"])

    sh_with = [share(r) for r in rt["with"]]
    sh_without = [share(r) for r in rt["without"]]
    mean_with, mean_without = statistics.fmean(sh_with), statistics.fmean(sh_without)
    share_ratio = mean_with / mean_without if mean_without > 0 else (1.0 if mean_with == 0 else math.inf)
    load = os.getloadavg()
    data = {
        "pairs": args.pairs, "load_average_at_end": load, "client_nice": args.client_nice,
        "lockstep": {"identical_to_in_process": [s for s, _, _ in ident], "max_rel_diff": max(w for _, w, _ in ident),
                     "counters_differing": {"with": [c for _, _, c in ident[:args.pairs]],
                                            "without": [c for _, _, c in ident[args.pairs:]]},
                     "run_wall_s": {k: [r["run_wall_s"] for r in v] for k, v in lock.items()},
                     "command_wall_s": {k: [r["command_wall_s"] for r in v] for k, v in lock.items()},
                     "run_wall_ratio": ratios, "run_wall_ratio_median": statistics.median(ratios),
                     "command_wall_ratio_median": statistics.median(cmd_ratios),
                     "client_p1_received": [r["client_p1"] for r in lock["with"]],
                     "recorded_p1": [r["recorded_p1"] for r in lock["with"]],
                     "steps": lock["with"][0]["summary"]["steps"]},
        "realtime_0.1": {"missed_share": {"without": sh_without, "with": sh_with},
                         "mean_share": {"without": mean_without, "with": mean_with}, "share_ratio": share_ratio,
                         "steps": rt["with"][0]["summary"]["steps"]},
    }
    lk = data["lockstep"]
    md = f"""# Live view: a run with and without `--live` (one subscribed Foxglove client)

{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, `PYTHONPATH=. {COMMAND}`,
runs interleaved (without, with, without, with, ...); with `--live` the recorder serves the view (one set of
subscriptions, msgs_doc/live.md) to one client process (`benchmarks/live_client.py`, niceness {args.client_nice}). Load average at the end {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on
{os.cpu_count()} cores (other jobs on the machine make wall times and deadline misses noisy).

| lockstep, default, assumed_kinematics | value | target |
| --- | --- | --- |
| numbers bit-identical to in-process (every run, with and without; all metrics but wall-clock ones) | {all(lk['identical_to_in_process'])} (max rel. diff {lk['max_rel_diff']:.3g}) | identical |
| machine counters that differed (late commands, other runs' messages), with / without | {lk['counters_differing']['with']} / {lk['counters_differing']['without']} | — |
| run wall time with / without (`wall_time_s`, median of {args.pairs} pairs) | {lk['run_wall_ratio_median']:.3f} ({', '.join(f'{x:.3f}' for x in ratios)}) | <= 1.10 |
| whole command wall time with / without (median) | {lk['command_wall_ratio_median']:.3f} | — |
| p1 samples the client received / the recording holds | {', '.join(f'{a} / {b}' for a, b in zip(lk['client_p1_received'], lk['recorded_p1'], strict=True))} | all |

| realtime, real_time_factor 0.1 | without | with | ratio (target <= 1.2) |
| --- | --- | --- | --- |
| missed-deadline share, mean of {args.pairs} runs | {mean_without:.4f} | {mean_with:.4f} | {share_ratio:.3f} |
| per run | {', '.join(f'{x:.3f}' for x in sh_without)} | {', '.join(f'{x:.3f}' for x in sh_with)} | |
"""
    write_results("live", data, md)


if __name__ == "__main__":
    main()
