"""`absorber run`: one impact over ROS 2 with plant_node and controller_node as separate processes."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import add_scenario_args, print_summary
from ..control import controller_names
from ..errors import ScenarioError
from ..params import load_scenario, parse_overrides


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run one impact over ROS 2 (plant_node + controller_node processes)")
    add_scenario_args(p)
    p.add_argument("--controller", default=None, choices=controller_names(),
                   help="control law (default: the scenario's controller.strategy, assumed_kinematics)")
    p.add_argument("--out", type=Path, help="directory for summary.json, trace.csv and the node logs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="X",
                   help="realtime mode: simulated seconds per wall second (0.1 = ten times slower)")
    p.add_argument("--command-timeout", type=float, default=2.0, metavar="S",
                   help="lockstep: wall seconds before a missing command counts as a missed deadline")
    p.add_argument("--timeout", type=float, default=300.0, metavar="S", help="wall seconds for the whole run")
    p.add_argument("--no-record", action="store_true", help="do not record the run (default: OUT/run.mcap)")
    p.add_argument("--sched-fifo", type=int, default=0, metavar="PRIO",
                   help="run both nodes under SCHED_FIFO at this priority (1-99, via chrt; needs the privilege)")
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from ..launcher import RunConfig, run_nodes

    s = load_scenario(args.scenario, parse_overrides(args.overrides))  # refuse a bad scenario before starting
    if not args.real_time_factor > 0.0:
        raise ScenarioError("--real-time-factor", f"{args.real_time_factor:g} must be > 0")
    if not 0 <= args.sched_fifo <= 99:
        raise ScenarioError("--sched-fifo", f"{args.sched_fifo} is outside [0, 99] (0 = normal scheduling)")
    cfg = RunConfig(scenario=args.scenario, controller=args.controller or s.controller.strategy, overrides=list(args.overrides),
                    out_dir=args.out, timing=args.timing, real_time_factor=args.real_time_factor,
                    command_timeout=args.command_timeout, timeout=args.timeout, sched_fifo=args.sched_fifo)
    # recording (absorber_ros.recording.launch): every run writes OUT/run.mcap unless --no-record
    from ..recording.launch import add_recording, recorder_process, recording_line

    if not args.no_record and cfg.out_dir is None:
        import tempfile

        cfg.out_dir = Path(tempfile.mkdtemp(prefix="absorber_run_"))
    res = run_nodes(cfg, [] if args.no_record else [recorder_process(cfg, Path(cfg.out_dir))])
    if not args.no_record:
        add_recording(res.summary, res.out_dir)
    print_summary(res.summary, args.json)
    if not args.no_record and not args.json:
        print(recording_line(res.summary))
    return 0
