"""Reading recordings back, robustly: complete files, truncated files (completed chunks), bad input.

`open_recording(path)` scans the file record by record (so a file cut off by a SIGKILL still
yields every completed chunk), validates chunk CRCs, and says precisely what is wrong otherwise.
`load(path)` returns every topic as NumPy arrays for users' own scripts.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from .cdr import make_decoder
from .errors import CorruptMcapError, ForeignMcapError, McapError, NotMcapError, TruncatedMcapError
from .writer import RESULT_METADATA, RUN_METADATA

MAGIC = b"\x89MCAP0\r\n"
_READERS: dict[int, Callable[..., Any]] = {
    Opcode.HEADER: Header.read, Opcode.FOOTER: Footer.read, Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read, Opcode.CHUNK: Chunk.read, Opcode.METADATA: Metadata.read,
    Opcode.DATA_END: DataEnd.read, Opcode.STATISTICS: Statistics.read,
}


@dataclass
class TopicInfo:
    """One channel of the recording."""

    name: str
    type: str
    schema_encoding: str
    schema_text: str
    message_encoding: str
    metadata: dict[str, str]
    channel_id: int


@dataclass
class Recording:
    """Everything read from one MCAP file. `complete` is False for a file without its summary."""

    path: str
    profile: str
    library: str
    topics: dict[str, TopicInfo]
    messages: dict[str, list[Message]]
    metadata: dict[str, dict[str, str]]
    complete: bool
    problem: str | None = None
    statistics: Statistics | None = None
    size_bytes: int = 0
    _decoders: dict[str, Callable[[bytes], Any]] = field(default_factory=dict, repr=False)

    # -- convenience ------------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        return {t: len(m) for t, m in self.messages.items()}

    def run_metadata(self) -> dict[str, Any]:
        """The ``absorber_run`` record with JSON values decoded ({} if the file has none)."""
        return _json_values(self.metadata.get(RUN_METADATA, {}))

    def result_metadata(self) -> dict[str, Any]:
        """The ``absorber_result`` record (written at finish; {} for a truncated file)."""
        return _json_values(self.metadata.get(RESULT_METADATA, {}))

    def decoder(self, topic: str) -> Callable[[bytes], Any]:
        """A CDR decoder for `topic` built from its recorded schema (`cdr.make_decoder`)."""
        dec = self._decoders.get(topic)
        if dec is None:
            info = self.topics[topic]
            if info.message_encoding != "cdr" or info.schema_encoding != "ros2msg":
                raise ForeignMcapError(self.path, f"topic {topic!r} is {info.message_encoding!r}/"
                                       f"{info.schema_encoding!r}, not ROS 2 cdr/ros2msg")
            dec = make_decoder(info.type, info.schema_text)
            self._decoders[topic] = dec
        return dec

    def decoded(self, topic: str) -> Iterator[tuple[int, Any]]:
        """(log_time ns, decoded message) for every message of `topic`."""
        dec = self.decoder(topic)
        for m in self.messages.get(topic, []):
            yield m.log_time, dec(m.data)

    def log_times(self, topic: str) -> np.ndarray:
        return np.fromiter((m.log_time for m in self.messages.get(topic, [])), dtype=np.int64)


def _json_values(d: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def open_recording(path: str | Path) -> Recording:
    """Read a recording; raises an `McapError` subclass for non-MCAP or unreadable files.

    A truncated or partly corrupt file is returned with ``complete=False`` and ``problem`` set, as
    long as its header is intact: every chunk before the damage is kept.
    """
    p = str(path)
    try:
        buf = Path(path).read_bytes()
    except FileNotFoundError:
        raise McapError(f"{p}: no such file; pass the .mcap written by `absorber run --out DIR`") from None
    except IsADirectoryError:
        raise McapError(f"{p}: is a directory; pass the .mcap file inside it") from None
    except OSError as exc:
        raise McapError(f"{p}: cannot read ({exc.strerror})") from None
    return parse_recording(buf, p)


def parse_recording(buf: bytes, name: str = "<memory>") -> Recording:
    """`open_recording` for bytes already in memory (BytesIO round trips in tests)."""
    if len(buf) < 8 or buf[:8] != MAGIC:
        if len(buf) == 0:
            raise NotMcapError(name, b"") from None
        raise NotMcapError(name, buf[:8])
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    by_channel: dict[int, list[Message]] = {}
    metadata: dict[str, dict[str, str]] = {}
    header: Header | None = None
    statistics: Statistics | None = None
    complete = False
    problem: str | None = None
    pos = 8
    n = len(buf)

    def take(rec: Any) -> None:
        if isinstance(rec, Schema):
            schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Message):
            by_channel.setdefault(rec.channel_id, []).append(rec)

    while pos < n:
        if pos + 9 > n:
            problem = TruncatedMcapError(name, pos, "file ends inside a record header").args[0]
            break
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + 9 + length
        if end > n:
            kinds: dict[int, str] = {Opcode.CHUNK: "a chunk", Opcode.MESSAGE_INDEX: "a message index"}
            what = kinds.get(op, f"record 0x{op:02x}")
            problem = TruncatedMcapError(name, pos, f"file ends inside {what} of {length} bytes").args[0]
            break
        body = ReadDataStream(BytesIO(buf[pos + 9:end]))
        try:
            if op == Opcode.MESSAGE:
                take(Message.read(body, length))
            elif op in _READERS:
                rec = _READERS[op](body)
                if isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, Chunk):
                    for r in breakup_chunk(rec, validate_crc=True):
                        take(r)
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Statistics):
                    statistics = rec
                elif isinstance(rec, Footer):
                    complete = buf[end:end + 8] == MAGIC
                    if not complete:
                        problem = TruncatedMcapError(name, end, "closing magic missing").args[0]
                    pos = n
                    break
                else:
                    take(rec)
        except Exception as exc:  # damaged record: keep what came before
            detail = str(exc) or type(exc).__name__
            problem = CorruptMcapError(name, pos, f"record 0x{op:02x}: {detail}").args[0]
            break
        pos = end
    else:
        if not complete and problem is None:
            problem = TruncatedMcapError(name, n, "no footer").args[0]
    if header is None:
        if problem is not None:
            raise McapError(f"{problem.split(';')[0]}; no intact MCAP header before that: nothing to read")
        raise CorruptMcapError(name, 8, "no header record after the magic")
    schema_by_id = schemas
    topics: dict[str, TopicInfo] = {}
    messages: dict[str, list[Message]] = {}
    for cid, ch in channels.items():
        sc = schema_by_id.get(ch.schema_id)
        topics[ch.topic] = TopicInfo(ch.topic, sc.name if sc else "", sc.encoding if sc else "",
                                     sc.data.decode(errors="replace") if sc else "", ch.message_encoding,
                                     dict(ch.metadata), cid)
        messages[ch.topic] = by_channel.get(cid, [])
    return Recording(name, header.profile, header.library, topics, messages, metadata, complete, problem,
                     statistics, n)


# -- NumPy loader -----------------------------------------------------------------------------------
def _flatten(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, (bool, int, float, np.floating, np.integer)):
        out[prefix] = float(obj)
        return
    if isinstance(obj, (str, bytes)):
        return
    if isinstance(obj, (list, tuple, np.ndarray)):
        for i, v in enumerate(obj):
            _flatten(v, f"{prefix}[{i}]", out)
        return
    slots = getattr(obj, "__slots__", None)
    if slots is None:
        return
    if prefix.endswith("stamp") or prefix.endswith("clock") or prefix.endswith("time_from_start"):
        if hasattr(obj, "sec") and hasattr(obj, "nanosec"):
            out[prefix] = obj.sec + obj.nanosec * 1e-9
            return
    names = getattr(obj, "name", None)
    if isinstance(names, list) and all(isinstance(x, str) for x in names):
        # a named vector (JointState): one column per name
        for vec in ("position", "velocity", "effort"):
            vals = getattr(obj, vec, None)
            if isinstance(vals, (list, np.ndarray)) and len(vals) == len(names):
                for nm, v in zip(names, vals, strict=True):
                    out[nm if vec == "position" else f"{vec}.{nm}"] = float(v)
        if "header" in slots:
            _flatten(obj.header, _join(prefix, "header"), out)
        return
    for s in slots:
        _flatten(getattr(obj, s), _join(prefix, s), out)


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def topic_arrays(rec: Recording, topic: str) -> dict[str, np.ndarray]:
    """One topic as columns: ``log_time`` (int64 ns), ``t`` (s) and every numeric field.

    Named vectors (JointState) become one column per name (``/absorber/truth`` -> ``u``, ``v``, ...);
    nested fields are dotted (``accel.linear.x``); sequences are indexed (``points[0].positions[0]``).
    A field missing in some messages is NaN there.
    """
    rows: list[dict[str, Any]] = []
    for _, msg in rec.decoded(topic):
        row: dict[str, Any] = {}
        _flatten(msg, "", row)
        rows.append(row)
    lt = rec.log_times(topic)
    cols: dict[str, np.ndarray] = {"log_time": lt, "t": lt.astype(float) * 1e-9}
    keys: dict[str, None] = {}
    for r in rows:
        keys.update(dict.fromkeys(r))
    for k in keys:
        cols[k] = np.array([r.get(k, np.nan) for r in rows], dtype=float)
    return cols


def load(path: str | Path, topics: list[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Every topic of a recording (or `topics`) as a dict of NumPy arrays (see `topic_arrays`).

    >>> data = load("run/run.mcap")
    >>> data["/absorber/truth"]["u"]          # piston displacement, m
    """
    rec = open_recording(path)
    names = list(rec.topics) if topics is None else topics
    missing = [t for t in names if t not in rec.topics]
    if missing:
        raise ForeignMcapError(rec.path, f"no topic(s) {', '.join(missing)} (recorded: {', '.join(rec.topics)})")
    return {t: topic_arrays(rec, t) for t in names}
