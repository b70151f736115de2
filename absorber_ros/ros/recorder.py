"""The recorder process: subscribes to every contract topic of one rig (serialized CDR) -> one MCAP.

    ros2 run absorber_ros recorder --out RUN.mcap [--namespace NS] [--overwrite] [--topics T ...]
        [--metadata-json FILE] [--result-json FILE] [--counts-json FILE] [--ready-file FILE] [--idle-exit S]
        [--live [HOST:PORT] [--live-wait S] [--live-linger S] [--live-allow-privileged]]
    (same: python -m absorber_ros.ros.recorder ...; options in `absorber_ros.recording.options`; with ``--live``
    it also serves what it records to Foxglove, `absorber_ros.live.Tee`: what `absorber run --live` starts)

Nothing is decoded or re-encoded: the bytes rclpy takes are the bytes written. Subscriptions have
the contract's QoS (reliable, keep-last `topics.DATA_QOS.depth`, deep enough that the publisher
keeps every message the recorder has not acknowledged yet) and are drained through one
`fastwait.TakeSet` (no per-message executor dispatch). ``log_time`` = ``publish_time`` = the
message's header stamp (simulated clock, ns); for messages without a sensible stamp, the last
clock value.

Completeness: every message's writer and sequence number are noted (`SeqLog`); at the stop the plant's
``published_seq`` (its summary.json, `--result-json`: the first and last sequence number it published on
each topic this run) is compared with what was recorded from the plant's writer. What is not there is
listed as ``missing`` (sequence-number ranges per topic) and the counts document says ``complete:
false``; `absorber run` then exits 1.

Output: a new file only. An existing `--out` is refused (exit 2, untouched) unless `--overwrite`.

Stopping: SIGINT/SIGTERM, or the death of the launcher (`ABSORBER_PARENT_PID`, `lifeline`) -> drain
what is queued (at most 2 s), write the `--result-json` content (if the file exists then) into the
``absorber_result`` record, finish the file (summary, statistics, ``rosbag2`` metadata), write
`--counts-json`, print the counts as one JSON line, exit 0. SIGKILL -> the chunks completed so far
are on disk (see `absorber_ros.recording.writer`); recover with
``absorber analyze RUN.mcap --recover FIXED.mcap``.
"""

from __future__ import annotations

import argparse
import bisect
import importlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from absorber_ros.errors import STORAGE_ERRNOS, AbsorberError
from absorber_ros.lifeline import parent_alive, parent_pid_from_env, watch_parent
from absorber_ros.recording import RecordingWriter, stamp_ns
from absorber_ros.recording.options import add_recorder_arguments, check_numbers, claim_output, recorder_topics
from absorber_ros.ros.convert import qos
from absorber_ros.ros.fastwait import TakeSet
from absorber_ros.ros.partner import graph_lookup
from absorber_ros.topics import TopicSpec, check_namespace, matching

from .dds import use_profile

WALL_SANITY_NS = 3600 * 1_000_000_000
"""A stamp further than this from the last /clock is not simulated time (e.g. a wall-clock stamp)."""


def message_class(msgtype: str) -> Any:
    """``sensor_msgs/msg/FluidPressure`` -> the rclpy message class."""
    pkg, sub, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


class SeqLog:
    """The sequence numbers recorded per (topic, writer), as sorted closed intervals (a run is one or a few)."""

    def __init__(self) -> None:
        self.iv: dict[tuple[str, bytes | None], list[list[int]]] = {}

    def add(self, topic: str, writer: bytes | None, seq: int) -> None:
        ivs = self.iv.setdefault((topic, writer), [])
        if ivs and ivs[-1][0] <= seq:
            last = ivs[-1]
            if seq <= last[1]:
                return
            if seq == last[1] + 1:
                last[1] = seq
                return
            ivs.append([seq, seq])
            return
        i = bisect.bisect_left(ivs, [seq, seq])  # out of order (rare): insert and merge neighbours
        ivs.insert(i, [seq, seq])
        merged: list[list[int]] = []
        for a, b in ivs:
            if merged and a <= merged[-1][1] + 1:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        ivs[:] = merged

    def writers(self, topic: str) -> list[bytes | None]:
        return [w for t, w in self.iv if t == topic]

    def missing(self, topic: str, writer: bytes | None, first: int, last: int) -> list[list[int]]:
        """The ranges of [first, last] that `writer` published on `topic` and the recording lacks."""
        out: list[list[int]] = []
        nxt = first
        for a, b in self.iv.get((topic, writer), []):
            if b < nxt:
                continue
            if a > last:
                break
            if a > nxt:
                out.append([nxt, a - 1])
            nxt = max(nxt, b + 1)
        if nxt <= last:
            out.append([nxt, last])
        return out


PLANT = "plant_node"


class Recorder:
    """Subscriptions + writer. `spin_until_stopped` is the whole loop; `stop()` may be called from a signal."""

    def __init__(self, node: Node, writer: RecordingWriter, topics: Sequence[TopicSpec]) -> None:
        self.node = node
        self.writer = writer
        self.topics = list(topics)
        self.clock_topic = next(iter(matching("/clock", [t.name for t in self.topics])), None)
        self.subs = []
        self.last_clock: int | None = None
        self.first_wall: float | None = None
        self.last_wall: float | None = None
        self.stopping = False
        self.stopped_by: str | None = None
        self.parent = parent_pid_from_env()
        self.seq_max: dict[str, int] = {}
        self.seq_single: dict[str, bool] = {}
        self.seqs = SeqLog()
        self.owners: dict[bytes, str] = {}
        """writer GID -> its node's name, looked up in the graph at its first message."""
        self._lookup = graph_lookup(node)
        for t in self.topics:
            writer.add_topic(t.name, t.type, t.qos)
            sub = node.create_subscription(message_class(t.type), t.name, self._callback(t.name), qos(t.qos),
                                           raw=True)
            self.subs.append((t.name, sub))
        self.takes = TakeSet(node, [sub for _, sub in self.subs])

    def _callback(self, name: str) -> Any:
        def on_message(data: bytes, info: Any) -> None:
            self.record(name, data, info)
        return on_message

    def _log_time(self, topic: str, data: bytes) -> int:
        st = stamp_ns(data)
        if topic == self.clock_topic and st is not None:
            self.last_clock = st
            return st
        if st is None or (self.last_clock is not None and abs(st - self.last_clock) > WALL_SANITY_NS):
            return self.last_clock or 0
        return st

    def record(self, name: str, data: bytes, info: Any) -> None:
        """One message as taken: into the writer, its publisher's sequence number noted."""
        seq = info.get("publication_sequence_number") if isinstance(info, dict) else None
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        if seq is not None:
            self.seqs.add(name, gid, seq)
            if gid is not None and gid not in self.owners:
                self.owners[gid] = next((w.node for w in self._lookup(name) if w.gid == gid), "")
            prev = self.seq_max.get(name)
            if prev is not None and seq <= prev:
                self.seq_single[name] = False  # several publishers (e.g. /diagnostics)
            self.seq_max[name] = seq if prev is None else max(seq, prev)
        self.writer.write(name, data, self._log_time(name, data), sequence=seq)

    def poll(self, timeout_s: float) -> int:
        """Wait up to `timeout_s` and record what came; the number of messages (-1: context shut down)."""
        n = self.takes.poll(int(timeout_s * 1e9))
        if n > 0:
            now = time.monotonic()
            self.first_wall = self.first_wall or now
            self.last_wall = now
        return n

    def spin_until_stopped(self, idle_exit_s: float | None = None, max_duration_s: float | None = None) -> None:
        t0 = time.monotonic()
        while not self.stopping and rclpy.ok(context=self.node.context):
            if self.poll(0.05) < 0:
                break
            now = time.monotonic()
            if idle_exit_s is not None and self.last_wall is not None and now - self.last_wall > idle_exit_s:
                break
            if max_duration_s is not None and now - t0 > max_duration_s:
                break
            self.writer.flush_if_due()
        # what is still queued or in flight: drain until 0.1 s pass without a message (at most 2 s)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end and rclpy.ok(context=self.node.context):
            if self.poll(0.1) <= 0:
                break

    def stop(self, signum: int | None = None, *_: Any) -> None:
        """Signal handler: finish up. The kernel's SIGTERM at the launcher's death counts as that death."""
        if self.parent is not None and not parent_alive(self.parent):
            self.parent_died()
            return
        self.stopped_by = self.stopped_by or (signal.Signals(signum).name if signum else "stop()")
        self.stopping = True

    def parent_died(self) -> None:
        self.stopped_by = "the launcher died"
        self.stopping = True

    def close(self) -> None:
        self.takes.close()

    def missing(self, published_seq: dict[str, Any]) -> dict[str, list[list[int]]]:
        """topic -> the sequence ranges the plant published (`published_seq`) that are not recorded."""
        out: dict[str, list[list[int]]] = {}
        for topic, rng in published_seq.items():
            if topic not in self.topic_names or not (isinstance(rng, list) and len(rng) == 2):
                continue
            first, last = int(rng[0]), int(rng[1])
            if last < first:
                continue
            ws = self.seqs.writers(topic)
            plant = [w for w in ws if w is not None and self.owners.get(w) == PLANT]
            writer = plant[0] if len(plant) == 1 else (ws[0] if len(ws) == 1 else None)
            gap = self.seqs.missing(topic, writer, first, last)
            if gap:
                out[topic] = gap
        return out

    @property
    def topic_names(self) -> set[str]:
        return {name for name, _ in self.subs}

    def published_counts(self) -> dict[str, int | None]:
        """Messages published per topic as the publishers' sequence numbers tell (None: several publishers).

        A single publisher numbers its messages 1, 2, ...: the highest number seen is how many it sent,
        so ``published - recorded`` is what was lost (including what went out before the match).
        """
        return {name: (self.seq_max.get(name) if self.seq_single.get(name, True) else None)
                for name, _ in self.subs}


def _gaps_text(missing: dict[str, list[list[int]]], lost: dict[str, int]) -> str:
    """``/absorber/sensors/p1: 262 of the plant's messages (sequence 118-379)`` per topic."""
    parts = []
    for t, n in sorted(lost.items()):
        gaps = missing.get(t, [])
        shown = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in gaps[:5]) + (" ..." if len(gaps) > 5 else "")
        parts.append(f"{t}: {n} message(s) not recorded" + (f" (publisher sequence {shown})" if gaps else ""))
    return "; ".join(parts)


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


def _live_server(args: argparse.Namespace, topics: Sequence[TopicSpec], meta: dict[str, Any]) -> Any:
    """With ``--live``: the Foxglove server this recorder also feeds (`absorber_ros.live.Tee`), its address and
    waits checked (`LiveError`, exit 2); None without."""
    if getattr(args, "live", None) is None:
        return None
    from absorber_ros.live import LiveError, LiveServer, check_bindable, parse_address, say

    for flag, v in (("--live-wait", args.live_wait), ("--live-linger", args.live_linger)):
        if not 0.0 <= v <= 3600.0:
            raise LiveError(f"`{flag}` must be a number of seconds in [0, 3600], got {v}")
    addr = check_bindable(parse_address(args.live, "--live", args.live_allow_privileged), "--live")
    server = LiveServer(addr, [(t.name, t.type) for t in topics], flag="--live")
    if meta:
        server.set_run_info(meta)
    say(f"absorber recorder: live view of {len(topics)} topics at {server.addr.url}")
    return server


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recorder",
                                description="Record one rig's absorber topics (raw CDR) into one rosbag2-compatible "
                                "MCAP")
    add_recorder_arguments(p)
    from absorber_ros.live import add_live_flags

    add_live_flags(p, 0.0, "with --live: subscribe only once a WebSocket client subscribed, waiting at most S s "
                   "(default 0: at once)")
    p.add_argument("--live-linger", type=float, default=5.0, metavar="S",
                   help="with --live: at the end, serve at most S s more until the clients took every message "
                   "(default 5)")
    return p


def run(args: argparse.Namespace, init_args: list[str] | None = None) -> dict[str, Any]:
    """Record until a signal / the launcher's death / idle / max duration; returns the counts document.

    Every option is checked (RecorderInputError) before the output file is claimed.
    """
    check_numbers(args)
    topics = recorder_topics(args.namespace, args.topics)
    meta = _read_json(args.metadata_json)
    server = _live_server(args, topics, meta)  # a bad --live is refused before the output is claimed
    try:
        out = claim_output(args.out, args.overwrite)
    except BaseException:
        if server is not None:
            server.close()
        raise
    writer = RecordingWriter(out, chunk_size=args.chunk_size, flush_interval_s=args.flush_interval)
    writer.start(meta)
    use_profile()  # reliable writers' heartbeat every 50 ms (`dds`)
    rclpy.init(args=init_args, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("absorber_recorder", namespace=check_namespace(args.namespace))
    sink: Any = writer
    held: list[int] = []
    if server is not None:
        from absorber_ros.live import LiveSink, Tee

        early = {s: signal.signal(s, lambda signum, _f: held.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            if args.live_wait > 0 and not server.wait_for_subscriber(args.live_wait, lambda: bool(held)):
                print(f"absorber recorder: no live client subscribed within {args.live_wait:g} s; recording anyway",
                      file=sys.stderr, flush=True)
        finally:
            for sg, h in early.items():
                signal.signal(sg, h)
        sink = Tee(writer, LiveSink(server, next(iter(matching("/clock", [t.name for t in topics])), None)))
    rec = Recorder(node, sink, topics)
    old = {s: signal.signal(s, rec.stop) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    if server is not None and held:
        rec.stop(held[0])
    parent = rec.parent
    watch_parent(rec.parent_died, parent)  # also asks the kernel for SIGTERM at the launcher's death
    if args.ready_file:
        Path(args.ready_file).write_text(str(out))
    print(f"absorber recorder: ready, {len(topics)} topics -> {out}"
          + (f" (stops with the launcher, pid {parent})" if parent else ""), file=sys.stderr, flush=True)
    cpu0 = time.process_time()
    live_doc: dict[str, Any] | None = None
    try:
        rec.spin_until_stopped(args.idle_exit, args.max_duration)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if server is not None:
            sink.flush_live()
            drained = server.drain(args.live_linger)
            live_doc = {**server.report(), "drained": drained, "error": getattr(sink, "live_error", None)}
            server.close()
        live = _read_json(args.result_json)
        result: dict[str, Any] = {"summary": live} if live else {}
        cpu = time.process_time() - cpu0
        span = (rec.last_wall - rec.first_wall) if rec.first_wall and rec.last_wall else 0.0
        result.setdefault("recorder", {"cpu_s": cpu, "active_wall_s": span, "stopped_by": rec.stopped_by})
        published = rec.published_counts()
        wait_path = f"{'public' if rec.takes.public else 'private'}: {rec.takes.why}"
        result.setdefault("published_counts_seen", published)
        plant_seq = live.get("published_seq") if isinstance(live.get("published_seq"), dict) else None
        missing = rec.missing(plant_seq) if plant_seq is not None else {}
        result["recording_check"] = {"checked_against": "the plant's published_seq" if plant_seq else None,
                                     "missing": missing}
        stats = writer.finish(result)
        rec.close()
        node.destroy_node()
        rclpy.try_shutdown()
    lost = {t: sent - n for t, n in stats.counts.items() if (sent := published.get(t)) is not None and sent != n}
    for t, gaps in missing.items():
        lost[t] = max(lost.get(t, 0), sum(b - a + 1 for a, b in gaps))
    complete = not missing and not lost
    if not complete:
        print(f"absorber recorder: error: the recording is incomplete: {_gaps_text(missing, lost)}", file=sys.stderr,
              flush=True)
    doc = {"file": str(out), "complete": complete, "recorded_counts": stats.counts,
           "published_counts_seen": published, "lost": lost, "missing": missing,
           "checked_against_plant": plant_seq is not None,
           "messages": sum(stats.counts.values()), "size_bytes": stats.size_bytes,
           "sim_duration_s": (stats.end_ns - stats.start_ns) * 1e-9, "recorder_cpu_s": cpu,
           "recorder_active_wall_s": span, "stopped_by": rec.stopped_by, "wait_path": wait_path}
    if live_doc is not None:
        doc["live"] = live_doc
    if args.counts_json:
        Path(args.counts_json).write_text(json.dumps(doc, indent=2))
    print(json.dumps(doc), flush=True)
    return doc


def main(args: Sequence[str] | None = None) -> int:
    """`ros2 run absorber_ros recorder ...`: 0 after a clean stop, 2 for a bad option (the message names it)."""
    argv = ["recorder", *(sys.argv[1:] if args is None else args)]
    parsed = build_parser().parse_args(remove_ros_args(argv)[1:])
    try:
        run(parsed, argv)
    except AbsorberError as exc:
        print(f"absorber recorder: error: {exc}", file=sys.stderr, flush=True)
        return 2
    except OSError as exc:
        if exc.errno not in STORAGE_ERRNOS:
            raise
        # the disk filled (or went read-only) mid-recording: one line, exit 1; what reached the disk is readable
        print(f"absorber recorder: error: {exc.filename or parsed.out}: {exc.strerror or exc}; the recording "
              "stops here (its completed chunks are readable: `absorber analyze RUN.mcap --recover FIXED.mcap`)",
              file=sys.stderr, flush=True)
        return 1
    return 0



if __name__ == "__main__":
    sys.exit(main())
