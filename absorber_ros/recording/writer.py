"""The MCAP writer in rosbag2 (Jazzy) layout, ROS-free: serialized CDR bytes in, one file per run out.

Lifecycle (as foxglove/mcap's `Writer`): `start(run)` -> `add_topic(...)` per topic ->
`write(topic, cdr, log_time_ns)` per message -> `finish(result)`.

Time base: ``log_time`` and ``publish_time`` are nanoseconds of the *simulated* clock (the run's
``/clock``, t = 0 at the run start), not wall time. The recorder takes them from the message's
header stamp; a file read by rosbag2 tools therefore starts at t = 0 s.

Crash safety: chunks are small (`chunk_size`), each completed chunk goes straight to the OS (no
user-space buffer), and a chunk is closed at least every `flush_interval_s` of wall time, so a
SIGKILL loses at most the chunk in progress. The run metadata is written before the first message.
"""

from __future__ import annotations

import io
import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from .. import __version__
from ..topics import DATA_QOS, QosSpec
from .definitions import TypeDefinition, definition
from .errors import McapError, WriterStateError
from .rosbag2 import bag_metadata_yaml, offered_qos_yaml

PROFILE = "ros2"
RUN_METADATA = "absorber_run"
"""Metadata record written at start: how the run was made (scenario, controller, settings, seed, version)."""
RESULT_METADATA = "absorber_result"
"""Metadata record written at finish: recorded counts per topic and the live run's summary, if given."""
ROSBAG2_METADATA = "rosbag2"


class _DirectFile(io.RawIOBase):
    """An unbuffered file the mcap `Writer` uses as is (it wraps plain RawIOBase objects in a buffer)."""

    def __init__(self, path: str | Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, b: Any) -> int:
        mv = memoryview(b).cast("B")
        n = 0
        while n < len(mv):
            n += os.write(self._fd, mv[n:])
        self._pos += n
        return n

    def tell(self) -> int:
        return self._pos

    def writable(self) -> bool:
        return True

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if not self.closed:
            os.close(self._fd)
        super().close()


class _Stream(io.IOBase):
    """Thin non-RawIOBase facade so that mcap keeps our unbuffered writes."""

    def __init__(self, raw: _DirectFile) -> None:
        self.raw = raw

    def write(self, b: Any) -> int:
        return self.raw.write(b)

    def tell(self) -> int:
        return self.raw.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.raw.close()


@dataclass
class _Topic:
    name: str
    definition: TypeDefinition
    qos: QosSpec
    channel_id: int
    count: int = 0


@dataclass
class WriteStats:
    """What `finish` returns: recorded messages per topic, time range (ns of simulated time), bytes."""

    counts: dict[str, int]
    start_ns: int
    end_ns: int
    size_bytes: int
    extra: dict[str, Any] = field(default_factory=dict)


def metadata_strings(d: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata maps are string -> string: non-strings are stored as JSON."""
    return {str(k): v if isinstance(v, str) else json.dumps(v, sort_keys=False, default=str) for k, v in d.items()}


class RecordingWriter:
    """Writes one rosbag2-compatible MCAP: profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages."""

    def __init__(self, output: str | Path | IO[bytes], *, chunk_size: int = 64 * 1024,
                 compression: str = "zstd", flush_interval_s: float = 0.5) -> None:
        if chunk_size < 1024:
            raise ValueError(f"`chunk_size` must be >= 1024 bytes, got {chunk_size}")
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
        if compression not in comp:
            raise ValueError(f"`compression` must be one of {sorted(comp)}, got {compression!r}")
        self._path = str(output) if isinstance(output, (str, Path)) else None
        self._file: _Stream | None = _Stream(_DirectFile(output)) if isinstance(output, (str, Path)) else None
        stream: Any = self._file if self._file is not None else output
        self._mcap = Writer(stream, chunk_size=chunk_size, compression=comp[compression])
        self._stream = stream
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._state = "new"
        self._start_ns: int | None = None
        self._end_ns = 0
        self.flush_interval_s = flush_interval_s
        self._last_flush = time.monotonic()

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self, run: Mapping[str, Any] | None = None) -> None:
        """Header (profile ``ros2``) and the run's own metadata record."""
        if self._state != "new":
            raise WriterStateError("start() called twice")
        self._mcap.start(profile=PROFILE, library=f"absorber_ros {__version__} (mcap python)")
        self._state = "started"
        meta = {"version": __version__, "time_base": "log_time = publish_time = simulated clock, ns since run start"}
        meta.update(run or {})
        self._mcap.add_metadata(RUN_METADATA, metadata_strings(meta))

    def add_topic(self, name: str, msgtype: str, qos: QosSpec = DATA_QOS) -> int:
        """One channel: schema ``pkg/msg/Type`` (``ros2msg``), encoding ``cdr``, QoS and RIHS01 in its metadata."""
        if self._state != "started":
            raise WriterStateError(f"add_topic({name!r}) needs start() first and no finish()")
        if name in self._topics:
            raise WriterStateError(f"topic {name!r} added twice")
        d = definition(msgtype)
        sid = self._schemas.get(msgtype)
        if sid is None:
            sid = self._mcap.register_schema(msgtype, d.encoding, d.text.encode())
            self._schemas[msgtype] = sid
        cid = self._mcap.register_channel(
            name, "cdr", sid, {"offered_qos_profiles": offered_qos_yaml(qos), "topic_type_hash": d.rihs01})
        self._topics[name] = _Topic(name, d, qos, cid)
        return cid

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int | None = None) -> None:
        """One serialized message (CDR bytes with their 4-byte encapsulation header).

        `sequence`: the publisher's sequence number if known (else the per-topic message counter).
        """
        t = self._topics.get(topic)
        if t is None or self._state != "started":
            why = "unknown topic" if t is None else f"writer {self._state}"
            raise WriterStateError(f"write to {topic!r}: {why}")
        self._mcap.add_message(t.channel_id, log_time_ns, data,
                               log_time_ns if publish_time_ns is None else publish_time_ns,
                               t.count if sequence is None else sequence & 0xFFFFFFFF)
        t.count += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        self._end_ns = max(self._end_ns, log_time_ns)
        if self.flush_interval_s >= 0 and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (what survives a SIGKILL)."""
        if self._state == "started":
            self._mcap.flush()
        self._last_flush = time.monotonic()

    def flush_if_due(self) -> bool:
        """`flush` if `flush_interval_s` of wall time passed since the last one (a writer between messages)."""
        if self.flush_interval_s >= 0 and time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()
            return True
        return False

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        if self._state != "started":
            raise WriterStateError(f"add_metadata({name!r}) needs a started writer")
        self._mcap.add_metadata(name, metadata_strings(data))

    def finish(self, result: Mapping[str, Any] | None = None) -> WriteStats:
        """Result metadata, the ``rosbag2`` metadata record, the summary (statistics, indexes); closes."""
        if self._state != "started":
            raise WriterStateError(f"finish() on a writer that is {self._state}")
        counts = self.counts
        res = {"recorded_counts": counts}
        res.update(result or {})
        self._mcap.add_metadata(RESULT_METADATA, metadata_strings(res))
        start = self._start_ns or 0
        topics = [{"name": t.name, "type": t.definition.name, "qos": t.qos, "rihs01": t.definition.rihs01,
                   "count": t.count} for t in self._topics.values()]
        name = Path(self._path).name if self._path else "recording.mcap"
        self._mcap.add_metadata(ROSBAG2_METADATA, {
            "serialized_metadata": bag_metadata_yaml(topics, start, self._end_ns, name), "ROS_DISTRO": "jazzy"})
        self._mcap.finish()
        self._state = "finished"
        size = self._stream.tell() if hasattr(self._stream, "tell") else 0
        if self._file is not None:
            self._file.close()
        return WriteStats(counts, start, self._end_ns, size)

    def abort(self) -> None:
        """Close the file without a summary (as after a crash); completed chunks stay readable."""
        if self._state == "started":
            self._mcap.flush()
        self._state = "aborted"
        if self._file is not None:
            self._file.close()

    @property
    def counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    @property
    def topics(self) -> list[str]:
        return list(self._topics)

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type: Any, *_: Any) -> None:
        if self._state == "started":
            if exc_type is None:
                self.finish()
            else:
                self.abort()


def stamp_ns(data: bytes | memoryview) -> int | None:
    """The header stamp of a CDR message whose first field is a builtin_interfaces/Time (Header or Clock).

    Layout: 4-byte encapsulation header, then int32 sec, uint32 nanosec (little endian when
    data[1] is 1 — CDR_LE — else big endian). Every contract type starts with such a stamp.
    """
    if len(data) < 12:
        return None
    little = bool(data[1] & 1)
    sec = int.from_bytes(data[4:8], "little" if little else "big", signed=True)
    nsec = int.from_bytes(data[8:12], "little" if little else "big", signed=False)
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


__all__ = ["McapError", "RecordingWriter", "WriteStats", "RUN_METADATA", "RESULT_METADATA", "stamp_ns"]
