"""`absorber run`: one impact over ROS 2 with plant_node and controller_node as separate processes.

Exit codes: 0 the run completed; 1 it failed or was aborted (the folder keeps what was recorded, the
summary says `complete: false` and why); 2 refused before it started (a bad flag or scenario, an
output folder in the way, another run on the domain and namespace): nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..control import controller_names
from ..errors import ScenarioError
from ..launcher import SCHED_FIFO_RANGE
from ..live import LIVE_LOG, LiveAddress, add_live_flags, live_from_args, live_report
from .common import add_scenario_args, load_cli_scenario, print_summary

FLAG_RANGES = {
    "real_time_factor": ("--real-time-factor", 0.0, 100.0, True),
    "command_timeout": ("--command-timeout", 0.0, 3600.0, True),
    "timeout": ("--timeout", 0.0, 7 * 86400.0, True),
    "abort_after": ("--abort-after", 0.0, 3600.0, True),
}
"""Flag -> (name, low, high, low open): checked before anything starts, NaN included."""
LIVE_WAIT_MAX = 50.0
"""`--live-wait` stays under the plant's start timeout (60 s), which also bounds the wait for subscribers."""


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
    add_live_flags(p, 0.0, "with --live: start the impact only once a Foxglove client subscribed, waiting at most "
                   f"S s (0-{LIVE_WAIT_MAX:g}; default 0: start at once)")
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
    from ..ros.names import RosNameError, check_domain_id, check_namespace

    try:
        if args.domain_id is not None:
            check_domain_id(args.domain_id, "--domain-id")
        else:  # what the nodes inherit: refused here, not by a traceback in each node
            check_domain_id(os.environ.get("ROS_DOMAIN_ID"), "$ROS_DOMAIN_ID (no --domain-id given)")
    except RosNameError as exc:
        raise ScenarioError("--domain-id", str(exc)) from None
    try:
        check_namespace(args.namespace)  # rclpy's validator, and room for the rig's longest name
    except RosNameError as exc:
        raise ScenarioError("--namespace", str(exc)) from None


def cmd_run(args: argparse.Namespace) -> int:
    from ..launcher import RunConfig, RunError, RunRefused, recorder_process, run_nodes
    from ..run_recording import RECORDING, add_recording, recording_line, recording_problem

    check_flags(args)
    s = load_cli_scenario(args.scenario, args.overrides)  # refuse a bad scenario before starting
    cfg = RunConfig(scenario=args.scenario, controller=args.controller or s.controller.strategy,
                    overrides=list(args.overrides), out_dir=args.out, timing=args.timing,
                    real_time_factor=args.real_time_factor, command_timeout=args.command_timeout,
                    timeout=args.timeout, sched_fifo=args.sched_fifo, namespace=args.namespace,
                    domain_id=args.domain_id, overwrite=args.overwrite,
                    plant_params={"abort_after": float(args.abort_after)})
    live = live_from_args(args, LIVE_WAIT_MAX)  # a bad or busy --live address is refused here: nothing written
    if args.no_record:  # the live view node, alone
        makers = [live_process(live, args.live_wait, args.live_allow_privileged)] if live else []
    else:  # the recorder serves live too: one set of subscriptions for both (a second one slowed the run)
        makers = [recorder_process if live is None else live_recorder_process(live, args.live_wait,
                                                                              args.live_allow_privileged)]
    extra_for = (lambda c, folder: [make(c, folder) for make in makers]) if makers else None
    if live:
        print(f"absorber run: live view at {live.url} (listening once the nodes start; Foxglove: Open connection, "
              "Foxglove WebSocket; layout foxglove/absorber_live.json)", file=sys.stderr, flush=True)
    if _say_if_compiling():  # the nodes are ready only once compiled: the plant waits that long for them
        cfg.plant_params["start_timeout"] = COLD_START_TIMEOUT_S
        cfg.timeout += COLD_START_TIMEOUT_S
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
    _warn_foreign(summary, res.logs)
    if not args.json:
        if not args.no_record:
            print(recording_line(summary))
        print(f"  run folder             {res.out_dir}")
    if live:
        lr = live_report(res.out_dir) if args.no_record else _recorded_live(res.out_dir)
        log = res.out_dir / (LIVE_LOG if args.no_record else "recorder.log")
        print(f"absorber run: live view served {sum((lr.get('sent') or {}).values())} messages, "
              f"{lr.get('subscriptions', 0)} subscriptions, dropped clients: {lr.get('dropped_clients') or 'none'}"
              if lr and not lr.get("error") else f"absorber run: warning: the live view stopped during the run "
              f"(see {log}); the run went on without it", file=sys.stderr)
    problem = None if args.no_record else recording_problem(summary)
    if problem is not None:
        print(f"absorber run: error: {problem}; the run folder {res.out_dir} keeps what was recorded",
              file=sys.stderr)
        return 1
    return 0


def _warn_foreign(summary: dict[str, Any], logs: dict[str, str]) -> None:
    """Messages of strangers dropped during the run: say how many and which writers (the nodes' WARN lines)."""
    n = summary.get("foreign_messages") or 0
    if not n:
        return
    print(f"absorber run: warning: {n} foreign message(s) dropped (not from this run's partner node); the run "
          "kept to its own nodes, but something else publishes on this rig's topics", file=sys.stderr)
    for name in ("plant_node", "controller_node"):
        try:
            lines = Path(logs[name]).read_text(errors="replace").splitlines()
        except (KeyError, OSError):
            continue
        for line in lines:
            if "dropped: not the" in line or "another writer on" in line:
                print(f"  {name}: {line.split(']: ', 1)[-1]}", file=sys.stderr)


COLD_START_TIMEOUT_S = 900.0
"""A first run's plant waits this long for its controller (compiling on a loaded 2-core machine: ~3 min
measured) instead of `start_timeout`; the run's `--timeout` grows by as much."""


def _say_if_compiling() -> bool:
    """A first run (numba's cache empty or stale): one line, before the nodes spend ~30 s compiling; True then."""
    from ..control import kernel as control_kernel
    from ..physics.kernel import COMPILE_NOTE

    if control_kernel.cold():
        print(f"absorber run: {COMPILE_NOTE}", file=sys.stderr, flush=True)
        return True
    return False


def _recorded_live(folder: Path) -> dict[str, Any] | None:
    """The live half's report in the recorder's counts document (`recording.json` ``live``), None if none."""
    from ..run_recording import COUNTS

    try:
        doc = json.loads((folder / COUNTS).read_text())
    except (OSError, ValueError):
        return None
    lr = doc.get("live") if isinstance(doc, dict) else None
    return lr if isinstance(lr, dict) else None


def live_recorder_process(addr: LiveAddress, wait_s: float, allow_privileged: bool) -> Callable[[Any, Any], Any]:
    """For `absorber run --live` with a recording: the recorder's `ProcessSpec` maker, the recorder also serving
    `addr` (`absorber_ros.live.Tee`); with `wait_s` > 0 it subscribes, and so the plant starts, once a client
    subscribed."""
    def make(cfg: Any, folder: Any) -> Any:
        from dataclasses import replace

        from ..launcher import recorder_process

        spec = recorder_process(cfg, folder)
        return replace(spec, argv=(*spec.argv, "--live", str(addr), "--live-wait", repr(float(wait_s)),
                                   *(("--live-allow-privileged",) if allow_privileged else ())))
    return make


def live_process(addr: LiveAddress, wait_s: float, allow_privileged: bool) -> Callable[[Any, Any], Any]:
    """For `absorber run --live`: the launcher `ProcessSpec` maker of the live view node (`absorber_ros.ros.live`).

    It counts as a subscriber of every topic, so the plant starts the impact only once the server is up and
    subscribed (after a client, with `wait_s` > 0)."""
    def make(cfg: Any, folder: Any) -> Any:
        from pathlib import Path

        from ..launcher import ProcessSpec

        argv = (cfg.python, "-m", "absorber_ros.ros.live", "--address", str(addr), "--namespace",
                str(getattr(cfg, "namespace", "absorber")), "--wait-client", repr(float(wait_s)),
                "--metadata-json", str(Path(folder) / "run_metadata.json"),  # the recorder's (run_recording)
                *(("--allow-privileged",) if allow_privileged else ()))
        return ProcessSpec(LIVE_LOG.removesuffix(".log"), argv, subscribes_all=True, must_exit_zero=False,
                           essential=False)  # a dead viewer is reported after the run, never ends it
    return make
