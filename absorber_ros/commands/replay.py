"""`absorber replay RUN.mcap [--rate X] [--topics ...] [--loop]` onto the ROS graph, or
`absorber replay RUN.mcap --controller NAME [--json]`: the recorded sensor stream through a controller
offline (no ROS), reporting how its commands and predicted decelerations differ from the recorded ones.

Exit status: 0 = replayed everything; 3 = replayed what could be read (truncated or damaged file,
malformed payloads skipped and counted); 2 = nothing replayable (not MCAP, foreign encodings, no
message or no complete chunk, only garbage payloads, bad flags), with the reason. SIGINT stops a
replay within ~0.1 s and still prints the counts.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any

PARTIAL_EXIT = 3


def register(sub: Any) -> None:
    from ..control import controller_names
    from ..ros.replay_plan import add_replay_arguments

    p = sub.add_parser("replay", help="publish a recording onto ROS 2, or replay its sensors through a controller")
    add_replay_arguments(p)
    p.add_argument("--controller", choices=controller_names(),
                   help="offline: feed the recorded sensor stream to this controller (no ROS) and compare")
    p.add_argument("--json", action="store_true", help="(with --controller) print one JSON object")
    from ..live import add_live_flags

    add_live_flags(p, 60.0, "with --live: wait at most S s for a Foxglove client to subscribe before playing "
                   "(default 60; then it plays anyway)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    if args.controller:
        return _offline(args)
    if args.live is not None:  # to Foxglove over WebSocket: no ROS graph
        return replay_live(args)
    # the ROS corner, imported only here so that the CLI works without rclpy
    replay = importlib.import_module("absorber_ros.ros.replay")
    return int(replay.run(args)["exit"])


def _offline(args: argparse.Namespace) -> int:
    from ..analysis.offline import replay_controller
    from ..recording import open_recording
    from .common import json_clean

    rec = open_recording(args.mcap)
    r = replay_controller(rec, args.controller, args.namespace)
    d = r.as_dict()
    partial = not rec.complete or bool(rec.malformed)
    if not rec.complete:
        d["recording_problem"] = rec.problem
        print(f"absorber replay: {rec.problem}", file=sys.stderr)
    if rec.malformed:
        d["malformed_messages"] = dict(rec.malformed)
        print(f"absorber replay: skipped malformed messages: {rec.malformed}", file=sys.stderr)
    if args.json:
        print(json.dumps(json_clean(d), indent=2))
        return PARTIAL_EXIT if partial else 0
    c, p = d["command_diff"], d["a_pred_diff"]

    def f(x: Any, fmt: str = "{:.4g}") -> str:
        return "—" if x is None else fmt.format(x)

    print(f"offline replay of {rec.path}: {r.controller} on the samples recorded under {r.recorded_controller}")
    print(f"  steps                  {r.steps} ({r.compared} with a recorded command)")
    print(f"  valve command          max |Δ| {f(c['max_abs'])} mm²   rms {f(c['rms'])} mm²   "
          f"{c['steps_differing']} steps differ")
    print(f"  predicted accel a_pred max |Δ| {f(p['max_abs'])} m/s²   rms {f(p['rms'])} m/s²")
    print(f"  stage mismatches       {r.stage_mismatches}")
    if r.first_difference:
        fd = r.first_difference
        was, now = fd["recorded_command"] * 1e6, fd["command"] * 1e6
        if was == now:  # the stage differs, not the command
            what = f"stage {fd['recorded_stage']} -> {fd['stage']}, the same command ({was:.4g} mm²)"
        else:
            digits = next((n for n in range(4, 17) if f"{was:.{n}g}" != f"{now:.{n}g}"), 17)  # enough to tell apart
            what = (f"command {was:.{digits}g} -> {now:.{digits}g} mm² (Δ {now - was:+.3g} mm²), stage "
                    f"{fd['recorded_stage']} -> {fd['stage']}")
        print(f"  first difference       step {fd['step']} (t = {fd['t'] * 1e3:.2f} ms): {what}")
    else:
        print("  first difference       none: identical commands and stages")
    return PARTIAL_EXIT if partial else 0


def replay_live(args: Any) -> int:
    """`absorber replay RUN.mcap --live [HOST:PORT] [--rate R] [--topics ...] [--loop] [--live-wait S]`.

    Everything is checked before the server starts (the flags, the address, the recording: `make_plan`);
    then it waits for a client's subscription (at most `--live-wait` s), sends every message in order at
    `--rate` times the recorded sim speed, serves until the clients took it all, and prints one JSON line.
    Exit as `absorber replay`: 0, 3 for a partial recording, 2 refused."""
    from ..live import LiveServer, live_from_args, replay, say
    from ..recording import open_recording
    from ..ros.replay_plan import PARTIAL_EXIT, check_timing, make_plan
    from ..topics import matching

    check_timing(args)
    addr = live_from_args(args, 3600.0)
    assert addr is not None
    rec = open_recording(args.mcap)
    plan = make_plan(rec, args.topics)
    for problem in plan.problems:
        say(f"absorber replay: {problem}")
    server = LiveServer(addr, [(t, rec.topics[t].type) for t in plan.topics],
                        schemas={t: rec.topics[t].schema_text for t in plan.topics})
    say(f"absorber replay: live view at {server.addr.url}: {len(plan.stream)} messages on {len(plan.topics)} "
        f"topics at --rate {args.rate:g} (Foxglove: Open connection, Foxglove WebSocket; layout "
        "foxglove/absorber_recording.json)")
    clock = next(iter(matching("/clock", plan.topics)), None)
    meta = rec.run_metadata()
    if meta:
        server.set_run_info(meta)
    loops, interrupted, waited = 0, False, True
    try:
        if args.live_wait > 0:
            waited = server.wait_for_subscriber(args.live_wait)
            if not waited:
                say(f"absorber replay: no client subscribed within --live-wait {args.live_wait:g} s; playing anyway")
        while replay(server, plan.stream, args.rate, clock):
            loops += 1
            if not args.loop:
                break
        drained = server.drain(5.0)
    except KeyboardInterrupt:
        interrupted, drained = True, False
    finally:
        server.close()
    doc = {"file": rec.path, **server.report(), "loops": loops, "waited_for_client": waited, "drained": drained,
           "complete_recording": rec.complete, "skipped_malformed": plan.skipped, "interrupted": interrupted,
           "exit": PARTIAL_EXIT if plan.partial else 0}
    print(json.dumps(doc), flush=True)
    return int(doc["exit"])
