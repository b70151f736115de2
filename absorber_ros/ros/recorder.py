"""The recorder process: subscribes to every contract topic (serialized CDR, ``raw=True``) -> one MCAP.

    python -m absorber_ros.ros.recorder --out RUN.mcap [--topics T ...] [--metadata-json FILE]
        [--result-json FILE] [--counts-json FILE] [--ready-file FILE] [--idle-exit S]

Nothing is decoded or re-encoded: the bytes rclpy takes are the bytes written. Subscriptions are
reliable with the contract's depth (1000), drained through one wait set (no per-message executor
dispatch). ``log_time`` = ``publish_time`` = the message's header stamp (simulated clock, ns);
for messages without a sensible stamp, the last ``/clock`` value.

Stopping: SIGINT/SIGTERM -> drain what is queued, write the `--result-json` content (if the file
exists then) into the ``absorber_result`` record, finish the file (summary, statistics, ``rosbag2``
metadata), write `--counts-json`, print the counts as one JSON line, exit 0. SIGKILL -> the chunks
completed so far are on disk (see `absorber_ros.recording.writer`); recover with
``absorber analyze RUN.mcap --recover FIXED.mcap``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy._rclpy_pybind11 import WaitSet  # type: ignore[attr-defined]
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from absorber_ros.commands.record import add_recorder_arguments
from absorber_ros.recording import RecordingWriter, stamp_ns
from absorber_ros.topics import TOPICS, QosSpec, TopicSpec, select_unique

WALL_SANITY_NS = 3600 * 1_000_000_000
"""A stamp further than this from the last /clock is not simulated time (e.g. a wall-clock stamp)."""


def message_class(msgtype: str) -> Any:
    """``sensor_msgs/msg/FluidPressure`` -> the rclpy message class."""
    pkg, sub, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def qos_profile(q: QosSpec) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST if q.history == "keep_last" else HistoryPolicy.KEEP_ALL,
        depth=q.depth,
        reliability=ReliabilityPolicy.RELIABLE if q.reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if q.durability == "transient_local" else DurabilityPolicy.VOLATILE,
    )


def select_topics(names: Sequence[str] | None) -> list[TopicSpec]:
    """Contract topics by full name or unique suffix (``truth``, ``sensors/p1``); all when `names` is empty."""
    if not names:
        return list(TOPICS)
    by_name = {t.name: t for t in TOPICS}
    try:
        return [by_name[n] for n in select_unique(names, list(by_name))]
    except ValueError as exc:
        raise SystemExit(f"absorber recorder: error: {exc} (the contract)") from None


class Recorder:
    """Subscriptions + writer. `spin_until_stopped` is the whole loop; `stop()` may be called from a signal."""

    def __init__(self, node: Node, writer: RecordingWriter, topics: Sequence[TopicSpec]) -> None:
        self.node = node
        self.writer = writer
        self.topics = list(topics)
        self.subs = []
        self.last_clock: int | None = None
        self.first_wall: float | None = None
        self.last_wall: float | None = None
        self.stopping = False
        self.seq_max: dict[str, int] = {}
        self.seq_single: dict[str, bool] = {}
        for t in self.topics:
            writer.add_topic(t.name, t.type, t.qos)
            sub = node.create_subscription(message_class(t.type), t.name, lambda _m: None, qos_profile(t.qos),
                                           raw=True)
            self.subs.append((t.name, sub))
        self._ws = WaitSet(len(self.subs), 0, 0, 0, 0, 0, node.context.handle)

    def _log_time(self, topic: str, data: bytes) -> int:
        st = stamp_ns(data)
        if topic == "/clock" and st is not None:
            self.last_clock = st
            return st
        if st is None or (self.last_clock is not None and abs(st - self.last_clock) > WALL_SANITY_NS):
            return self.last_clock or 0
        return st

    def drain(self) -> int:
        """Take every queued message of every subscription; returns how many."""
        n = 0
        for name, sub in self.subs:
            while True:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                data, info = got
                seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
                if seq is not None:
                    prev = self.seq_max.get(name)
                    if prev is not None and seq <= prev:
                        self.seq_single[name] = False  # several publishers (e.g. /diagnostics)
                    self.seq_max[name] = max(seq, prev or 0)
                self.writer.write(name, data, self._log_time(name, data), sequence=seq)
                n += 1
        if n:
            now = time.monotonic()
            self.first_wall = self.first_wall or now
            self.last_wall = now
        return n

    def wait(self, timeout_s: float) -> None:
        ws = self._ws
        ws.clear_entities()
        for _, sub in self.subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout_s * 1e9))

    def spin_until_stopped(self, idle_exit_s: float | None = None, max_duration_s: float | None = None) -> None:
        t0 = time.monotonic()
        while not self.stopping and rclpy.ok(context=self.node.context):
            self.wait(0.05)
            self.drain()
            now = time.monotonic()
            if idle_exit_s is not None and self.last_wall is not None and now - self.last_wall > idle_exit_s:
                break
            if max_duration_s is not None and now - t0 > max_duration_s:
                break
            if self.writer.flush_interval_s >= 0 and now - self.writer._last_flush >= self.writer.flush_interval_s:
                self.writer.flush()
        # what is still queued or in flight: drain until 0.1 s pass without a message (at most 2 s)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            self.wait(0.1)
            if not self.drain():
                break

    def stop(self, *_: Any) -> None:
        self.stopping = True

    def published_counts(self) -> dict[str, int | None]:
        """Messages published per topic as the publishers' sequence numbers tell (None: several publishers).

        A single publisher numbers its messages 1, 2, ...: the highest number seen is how many it sent,
        so ``published - recorded`` is what was lost (including what went out before the match).
        """
        return {name: (self.seq_max.get(name) if self.seq_single.get(name, True) else None)
                for name, _ in self.subs}


def _read_json(path: str | None) -> dict[str, Any]:
    if not path:
        return {}
    p = Path(path)
    if not p.exists():
        return {}
    try:
        data = json.loads(p.read_text())
    except ValueError as exc:
        print(f"absorber recorder: warning: {path} is not JSON ({exc}); ignored", file=sys.stderr)
        return {}
    return data if isinstance(data, dict) else {"value": data}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m absorber_ros.ros.recorder",
                                description="Record the absorber topics (raw CDR) into one rosbag2-compatible MCAP")
    add_recorder_arguments(p)
    return p


def run(args: argparse.Namespace, init_args: list[str] | None = None) -> dict[str, Any]:
    """Record until a signal / idle / max duration; returns the counts document."""
    topics = select_topics(args.topics)
    meta = _read_json(args.metadata_json)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rclpy.init(args=init_args, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("absorber_recorder")
    writer = RecordingWriter(out, chunk_size=args.chunk_size, flush_interval_s=args.flush_interval)
    writer.start(meta)
    rec = Recorder(node, writer, topics)
    old = {s: signal.signal(s, rec.stop) for s in (signal.SIGINT, signal.SIGTERM)}
    if args.ready_file:
        Path(args.ready_file).write_text(str(out))
    print(f"absorber recorder: ready, {len(topics)} topics -> {out}", file=sys.stderr, flush=True)
    cpu0 = time.process_time()
    try:
        rec.spin_until_stopped(args.idle_exit, args.max_duration)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        live = _read_json(args.result_json)
        result: dict[str, Any] = {"summary": live} if live else {}
        cpu = time.process_time() - cpu0
        span = (rec.last_wall - rec.first_wall) if rec.first_wall and rec.last_wall else 0.0
        result.setdefault("recorder", {"cpu_s": cpu, "active_wall_s": span})
        published = rec.published_counts()
        result.setdefault("published_counts_seen", published)
        stats = writer.finish(result)
        node.destroy_node()
        rclpy.try_shutdown()
    lost = {t: published[t] - n for t, n in stats.counts.items() if published.get(t) is not None
            and published[t] != n}
    doc = {"file": str(out), "complete": True, "recorded_counts": stats.counts,
           "published_counts_seen": published, "lost": lost,
           "messages": sum(stats.counts.values()), "size_bytes": stats.size_bytes,
           "sim_duration_s": (stats.end_ns - stats.start_ns) * 1e-9, "recorder_cpu_s": cpu,
           "recorder_active_wall_s": span}
    if args.counts_json:
        Path(args.counts_json).write_text(json.dumps(doc, indent=2))
    print(json.dumps(doc), flush=True)
    return doc


def main(args: Sequence[str] | None = None) -> int:
    argv = ["recorder", *(sys.argv[1:] if args is None else args)]
    run(build_parser().parse_args(remove_ros_args(argv)[1:]), argv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
