"""`absorber run`: one impact over ROS 2 with plant_node and controller_node as separate processes.

Exit codes: 0 the run completed; 1 it failed or was aborted (the folder keeps what was recorded, the
summary says `complete: false` and why); 2 refused before it started (a bad flag or scenario, an
output folder in the way, another run on the domain and namespace): nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..control import controller_names
from ..errors import ScenarioError
from ..launcher import SCHED_FIFO_RANGE
from ..topics import check_namespace
from .common import add_scenario_args, load_cli_scenario, print_summary

FLAG_RANGES = {
    "real_time_factor": ("--real-time-factor", 0.0, 100.0, True),
    "command_timeout": ("--command-timeout", 0.0, 3600.0, True),
    "timeout": ("--timeout", 0.0, 7 * 86400.0, True),
    "abort_after": ("--abort-after", 0.0, 3600.0, True),
}
"""Flag -> (name, low, high, low open): checked before anything starts, NaN included."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run one impact over ROS 2 (plant_node + controller_node processes)")
    add_scenario_args(p)
    p.add_argument("--controller", default=None, choices=controller_names(),
                   help="control law (default: the scenario's controller.strategy, assumed_kinematics)")
    p.add_argument("--out", type=Path, help="run folder for summary.json, trace.csv, run.mcap and the node logs "
                   "(default: runs/<UTC time>_<scenario>_<strategy>/ here); an existing run is refused")
    p.add_argument("--overwrite", action="store_true", help="replace the run folder --out as a whole")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: each step waits for its command (the numbers of absorber sim); realtime: the "
                        "plant paced by the wall clock")
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="X",
                   help="realtime mode: simulated seconds per wall second (0.1 = ten times slower), (0, 100]")
    p.add_argument("--command-timeout", type=float, default=2.0, metavar="S",
                   help="lockstep: wall seconds before a missing command counts as a missed deadline")
    p.add_argument("--abort-after", type=float, default=10.0, metavar="S",
                   help="watchdog: abort the run after this many wall seconds without a valve command")
    p.add_argument("--timeout", type=float, default=300.0, metavar="S", help="wall seconds for the whole run")
    p.add_argument("--no-record", action="store_true", help="do not record the run (default: OUT/run.mcap)")
    p.add_argument("--namespace", default="absorber", metavar="NS",
                   help="ROS namespace of the rig (its clock and diagnostics move into it if not 'absorber')")
    p.add_argument("--domain-id", type=int, default=None, metavar="N",
                   help="ROS_DOMAIN_ID of the run's nodes, 0-232 (default: $ROS_DOMAIN_ID)")
    p.add_argument("--sched-fifo", type=int, default=0, metavar="PRIO",
                   help="run both nodes under SCHED_FIFO at this priority (1-99, via chrt; needs the privilege; "
                        "0: the normal scheduler)")
    p.set_defaults(func=cmd_run)


def check_flags(args: argparse.Namespace) -> None:
    """Every numeric flag finite and in range, the namespace and the domain valid: `ScenarioError` (exit 2)."""
    for attr, (flag, lo, hi, lo_open) in FLAG_RANGES.items():
        v = getattr(args, attr)
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
        if not ok:
            raise ScenarioError(flag, f"{v!r} is outside {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    lo, hi = SCHED_FIFO_RANGE
    if not lo <= args.sched_fifo <= hi:
        raise ScenarioError("--sched-fifo", f"{args.sched_fifo} is outside [{lo}, {hi}] (0 = normal scheduling)")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise ScenarioError("--domain-id", f"{args.domain_id} is outside [0, 232]")
    try:
        check_namespace(args.namespace)
    except ValueError as exc:
        raise ScenarioError("--namespace", str(exc)) from None


def cmd_run(args: argparse.Namespace) -> int:
    from ..launcher import RunConfig, RunError, RunRefused, run_nodes
    from ..run_recording import RECORDING, add_recording, recorder_process, recording_line

    check_flags(args)
    s = load_cli_scenario(args.scenario, args.overrides)  # refuse a bad scenario before starting
    cfg = RunConfig(scenario=args.scenario, controller=args.controller or s.controller.strategy,
                    overrides=list(args.overrides), out_dir=args.out, timing=args.timing,
                    real_time_factor=args.real_time_factor, command_timeout=args.command_timeout,
                    timeout=args.timeout, sched_fifo=args.sched_fifo, namespace=args.namespace,
                    domain_id=args.domain_id, overwrite=args.overwrite,
                    plant_params={"abort_after": float(args.abort_after)})
    extra_for = None if args.no_record else (lambda c, folder: [recorder_process(c, folder)])
    try:
        res = run_nodes(cfg, extra_for=extra_for)
    except RunRefused as exc:
        print(f"absorber run: refused: {exc}", file=sys.stderr)
        return 2
    except RunError as exc:
        print(f"absorber run: error: {exc}", file=sys.stderr)
        if exc.out_dir is not None:
            print(f"absorber run: what was recorded is in {exc.out_dir}", file=sys.stderr)
        if exc.summary is not None and args.json:
            print(json.dumps(exc.summary, indent=2))
        return 1
    summary = res.summary
    if not args.no_record:
        summary = add_recording(summary, res.out_dir)
        rec = summary.get("recording") or {}
        if rec.get("file"):
            rec["file"] = str(res.out_dir / RECORDING)
    print_summary(summary, args.json)
    if not args.json:
        if not args.no_record:
            print(recording_line(summary))
        print(f"  run folder             {res.out_dir}")
    return 0
