"""The live view node: every topic of one rig, as published (raw CDR), served to Foxglove over WebSocket.

    ros2 run absorber_ros live_view [--address HOST:PORT] [--namespace NS] [--wait-client S] [--linger S]
        [--allow-privileged] [--ready-file FILE]
    (same: python -m absorber_ros.ros.live ...; `absorber run --live` starts it beside the recorder)

The subscriptions are the recorder's (`recorder.Recorder`: the contract's topics of the namespace, its QoS,
``raw=True``, one `fastwait.TakeSet`, log time = the header stamp in simulated time); instead of a file,
each message goes to `absorber_ros.live.LiveServer` as the bytes rclpy took, and ``/clock`` drives the time
broadcast. ``--wait-client S`` holds the subscriptions back until a WebSocket client subscribed (at most S s),
so that a run whose plant waits for this node's subscriptions (`absorber run --live-wait`) starts only once
someone watches. At SIGINT/SIGTERM or the launcher's death: drain the subscriptions (as the recorder), keep
serving until the clients' sockets took everything (at most ``--linger`` s), stop, print one JSON line.

Exit: 0 after a clean stop; 2 for a bad option or an address that cannot be served (the message names it).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from absorber_ros.errors import AbsorberError
from absorber_ros.lifeline import watch_parent
from absorber_ros.live import (
    DEFAULT_ADDRESS,
    LiveError,
    LiveServer,
    LiveSink,
    check_bindable,
    parse_address,
    say,
)
from absorber_ros.recording.options import recorder_topics
from absorber_ros.ros.recorder import Recorder, _read_json
from absorber_ros.topics import NS, check_namespace, matching

from .dds import use_profile


def add_live_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--address", default=DEFAULT_ADDRESS, metavar="HOST:PORT",
                   help=f"where the WebSocket server listens (default {DEFAULT_ADDRESS}, loopback only; port 0 = a "
                   "free port, printed)")
    p.add_argument("--allow-privileged", action="store_true", help="allow a port below 1024")
    p.add_argument("--namespace", default=NS.strip("/"), metavar="NS", help="the rig's namespace (default absorber)")
    p.add_argument("--wait-client", type=float, default=0.0, metavar="S",
                   help="subscribe on ROS only after a WebSocket client subscribed, waiting at most S s (default 0)")
    p.add_argument("--linger", type=float, default=5.0, metavar="S",
                   help="at the end, serve at most S s more until the clients took every message (default 5)")
    p.add_argument("--metadata-json", metavar="FILE",
                   help="the run's metadata (run_metadata.json: scenario, controller, feasible optimum), served as "
                   "JSON on <namespace>/live/run if the file exists")
    p.add_argument("--ready-file", metavar="FILE", help="write the server's URL here once the subscriptions exist")


def check_args(args: argparse.Namespace) -> None:
    for flag, v, hi in (("--wait-client", args.wait_client, 3600.0), ("--linger", args.linger, 3600.0)):
        if not 0.0 <= v <= hi:
            raise LiveError(f"`{flag}` must be a number of seconds in [0, {hi:g}], got {v}")
    try:
        check_namespace(args.namespace)
    except ValueError as exc:
        raise LiveError(f"`--namespace`: {exc}") from None


def run(args: argparse.Namespace, init_args: list[str] | None = None) -> dict[str, Any]:
    """Serve until a signal or the launcher's death; the report (also printed as one JSON line)."""
    check_args(args)
    addr = check_bindable(parse_address(args.address, "--address", args.allow_privileged, "--allow-privileged"),
                          "--address")
    topics = recorder_topics(args.namespace, None)
    server = LiveServer(addr, [(t.name, t.type) for t in topics], flag="--address")
    meta = _read_json(args.metadata_json)
    if meta:
        server.set_run_info(meta)
    say(f"live_view: serving {len(topics)} topics of /{args.namespace.strip('/')} at {server.addr.url}")
    use_profile()  # reliable writers' heartbeat every 50 ms (`dds`)
    rclpy.init(args=init_args, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("absorber_live_view", namespace=check_namespace(args.namespace))
    rec: Recorder | None = None
    stopping: list[str] = []

    def stop(signum: int, *_: Any) -> None:
        stopping.append(signal.Signals(signum).name)
        if rec is not None:
            rec.stop(signum)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    drained = True
    try:
        if args.wait_client > 0 and not server.wait_for_subscriber(args.wait_client, lambda: bool(stopping)):
            say(f"live_view: no client subscribed within {args.wait_client:g} s; subscribing anyway")
        clock = next(iter(matching("/clock", [t.name for t in topics])), None)
        rec = Recorder(node, LiveSink(server, clock), topics)  # type: ignore[arg-type]
        watch_parent(rec.parent_died, rec.parent)
        if stopping:
            rec.stop(None)
        if args.ready_file:
            Path(args.ready_file).write_text(server.addr.url)
        rec.spin_until_stopped()
        drained = server.drain(args.linger)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if rec is not None:
            rec.close()
        node.destroy_node()
        rclpy.try_shutdown()
        server.close()
    doc = {**server.report(), "drained": drained, "stopped_by": rec.stopped_by if rec else "a signal"}
    print(json.dumps(doc), flush=True)
    return doc


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="live_view", description="Serve one rig's topics to Foxglove (WebSocket, "
                                "ROS 2 cdr/ros2msg, raw bytes)")
    add_live_arguments(p)
    return p


def main(args: Sequence[str] | None = None) -> int:
    """`ros2 run absorber_ros live_view ...`: 0 after a clean stop, 2 for a bad option (the message names it)."""
    argv = ["live_view", *(sys.argv[1:] if args is None else args)]
    try:
        run(build_parser().parse_args(remove_ros_args(argv)[1:]), argv)
    except AbsorberError as exc:
        print(f"absorber live_view: error: {exc}", file=sys.stderr, flush=True)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
