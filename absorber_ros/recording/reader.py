"""Reading recordings back, robustly: complete files, truncated files (completed chunks), bad input.

`open_recording(path)` reads the file with the mcap library's stream reader (chunk CRCs validated);
a damaged or truncated file is read again record by record, so a file cut off by a SIGKILL still
yields every completed chunk and a damaged chunk costs only itself. It says precisely what is wrong.
`load(path)` returns every topic as NumPy arrays for users' own scripts.
"""

from __future__ import annotations

import contextlib
import io
import json
import mmap
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import Channel, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader

from .errors import (
    CorruptMcapError,
    DecodeError,
    ForeignMcapError,
    McapError,
    NotMcapError,
    TruncatedMcapError,
)
from .writer import RESULT_METADATA, RUN_METADATA

MAGIC = b"\x89MCAP0\r\n"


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
    damaged_chunks: int = 0
    """Chunks skipped for a CRC, compression or framing error (every other chunk is kept)."""
    lost_messages: int | None = None
    """Messages the file's statistics count but that could not be read (None without statistics)."""
    malformed: dict[str, int] = field(default_factory=dict)
    """Messages per topic skipped by the analysis: they do not decode or lack the contract's fields."""
    malformed_example: dict[str, str] = field(default_factory=dict)
    """The first such error per topic."""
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
        """A CDR decoder for `topic` from its recorded schema (mcap-ros2-support); `DecodeError` on a bad payload."""
        dec = self._decoders.get(topic)
        if dec is None:
            info = self.topics[topic]
            if info.message_encoding != "cdr" or info.schema_encoding != "ros2msg":
                raise ForeignMcapError(self.path, f"topic {topic!r} is {info.message_encoding!r}/"
                                       f"{info.schema_encoding!r}, not ROS 2 cdr/ros2msg")
            dec = _cdr_decoder(info)
            self._decoders[topic] = dec
        return dec

    def decoded(self, topic: str) -> Iterator[tuple[int, Any]]:
        """(log_time ns, decoded message) for every message of `topic`."""
        dec = self.decoder(topic)
        for m in self.messages.get(topic, []):
            yield m.log_time, dec(m.data)

    def log_times(self, topic: str) -> np.ndarray:
        return np.fromiter((m.log_time for m in self.messages.get(topic, [])), dtype=np.int64)


def _cdr_decoder(info: TopicInfo) -> Callable[[bytes], Any]:
    """mcap-ros2-support's CDR decoder for one recorded ``ros2msg`` schema; `DecodeError` on a bad payload."""
    from mcap_ros2.decoder import DecoderFactory

    schema = Schema(id=0, name=info.type, encoding=info.schema_encoding, data=info.schema_text.encode())
    said = io.StringIO()
    try:
        with contextlib.redirect_stderr(said):  # the vendored msg parser prints its complaints
            deserialize = DecoderFactory().decoder_for(info.message_encoding, schema)
    except Exception as exc:  # noqa: BLE001 - the library's schema parse errors
        first = said.getvalue().strip().splitlines()
        cause = ValueError(f"{first[-1]}; {exc}") if first else exc
        raise DecodeError(info.name, info.type, len(schema.data), cause, what="schema") from None
    if deserialize is None:
        raise DecodeError(info.name, info.type, len(schema.data), ValueError("no cdr decoder"), what="schema")
    msgtype, topic = info.type, info.name

    def decode(data: bytes) -> Any:
        try:
            return deserialize(data)
        except Exception as exc:  # noqa: BLE001 - struct/index/value errors of a payload that is not the schema
            raise DecodeError(topic, msgtype, len(data), exc) from None

    return decode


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
    long as its header is intact: every chunk before the damage is kept. Only a regular file is read (a device, a
    FIFO or a socket is refused at once: `paths.check_input_file`), through a read-only map of it: the pages a
    reader touches, never a copy of the whole file.
    """
    from ..paths import InputPathError, check_input_file

    p = str(path)
    try:
        check_input_file(path, "recording")
    except InputPathError as exc:
        hint = "; pass the .mcap file inside it" if Path(path).is_dir() else \
            "; pass the .mcap written by `absorber run --out DIR`"
        raise McapError(f"{exc}{hint}") from None
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size < len(MAGIC):
                return parse_recording(fh.read(len(MAGIC)), p)
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
                return parse_recording(buf, p)
    except OSError as exc:
        raise McapError(f"{p}: cannot read ({exc.strerror or exc})") from None


def parse_recording(buf: bytes | mmap.mmap, name: str = "<memory>") -> Recording:
    """`open_recording` for bytes already in memory (BytesIO round trips in tests), or a map of the file.

    An intact file is read by the mcap library's `StreamReader` (CRCs validated). If that fails, the
    file is read again record by record (`_salvage`): a damaged chunk costs only that chunk, a
    damaged record header is skipped up to the next chunk whose CRC checks out, and a file cut short
    keeps every chunk before the cut.
    """
    if len(buf) < 8 or buf[:8] != MAGIC:
        raise NotMcapError(name, bytes(buf[:8]))
    col = _Collector()
    if isinstance(buf, mmap.mmap):
        buf.seek(0)
        stream: Any = buf  # a map reads like a file: no copy of the whole (BytesIO would make one)
    else:
        stream = BytesIO(buf)
    try:
        for rec in StreamReader(stream, validate_crcs=True, record_size_limit=len(buf)).records:
            col.take(rec)
    except Exception:  # noqa: BLE001 - any failure of the fast path: read again, record by record
        col = _salvage(buf, name)
    else:
        col.complete = True
    return col.recording(name, len(buf))


@dataclass
class _Collector:
    """The records of one file, in file order, and what was wrong with it."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    by_channel: dict[int, list[Message]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    header: Header | None = None
    statistics: Statistics | None = None
    complete: bool = False
    problems: list[str] = field(default_factory=list)
    damaged_chunks: int = 0
    chunks: int = 0

    def take(self, rec: Any) -> None:
        if isinstance(rec, Message):
            self.by_channel.setdefault(rec.channel_id, []).append(rec)
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Header):
            self.header = rec
        elif isinstance(rec, Statistics):
            self.statistics = rec

    def recording(self, name: str, size: int) -> Recording:
        problem = "; ".join(self.problems) if self.problems else None
        if self.header is None:
            if problem is not None:
                raise McapError(f"{self.problems[0].split(';')[0]}; no intact MCAP header before that: nothing to read")
            raise CorruptMcapError(name, 8, "no header record after the magic")
        topics: dict[str, TopicInfo] = {}
        messages: dict[str, list[Message]] = {}
        for cid, ch in self.channels.items():
            sc = self.schemas.get(ch.schema_id)
            topics[ch.topic] = TopicInfo(ch.topic, sc.name if sc else "", sc.encoding if sc else "",
                                         sc.data.decode(errors="replace") if sc else "", ch.message_encoding,
                                         dict(ch.metadata), cid)
            messages[ch.topic] = self.by_channel.get(cid, [])
        read = sum(len(v) for v in self.by_channel.values())
        lost = None if self.statistics is None else max(int(self.statistics.message_count) - read, 0)
        return Recording(name, self.header.profile, self.header.library, topics, messages, self.metadata,
                         self.complete and not self.problems, problem, self.statistics, size,
                         damaged_chunks=self.damaged_chunks, lost_messages=lost)


_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


_END = bytes([Opcode.FOOTER]) + struct.pack("<Q", 20) + bytes(20) + MAGIC
"""Appended to one record so that the library's reader ends on it: a record that overruns its length eats it."""


def _records_of(body: bytes) -> list[Any]:
    """The records in one outer record (`body` = opcode, length, content), read by the library's StreamReader."""
    data = body + _END
    stream = BytesIO(data)
    out = list(StreamReader(stream, skip_magic=True, validate_crcs=True, record_size_limit=len(data)).records)
    if not out or not isinstance(out[-1], Footer) or stream.tell() != len(data):
        raise ValueError("the record's content does not match its length")
    return out[:-1]


def _salvage(buf: bytes | mmap.mmap, name: str) -> _Collector:
    """Read `buf` record by record, keeping every intact record (see `parse_recording`)."""
    col = _Collector()
    pos, n = 8, len(buf)
    while pos < n:
        if pos + 9 > n:
            col.problems.append(TruncatedMcapError(name, pos, "file ends inside a record header").args[0])
            break
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        end = pos + 9 + length
        if op not in _KNOWN_OPCODES or end > n:
            nxt = _bad_frame(col, buf, name, pos, op, length)
            if nxt is None:
                break
            pos = nxt
            continue
        if op == Opcode.FOOTER:
            col.complete = buf[end:end + 8] == MAGIC
            if not col.complete:
                col.problems.append(TruncatedMcapError(name, end, "closing magic missing").args[0])
            break
        col.chunks += op == Opcode.CHUNK
        try:
            recs = _records_of(buf[pos:end])
        except Exception as exc:  # noqa: BLE001 - a damaged record: count it, keep going
            if not _damaged(col, name, pos, op, exc):
                break
            recs = []
        for rec in recs:
            col.take(rec)
        pos = end
    else:
        col.problems.append(TruncatedMcapError(name, n, "no footer").args[0])
    return col


def _bad_frame(col: _Collector, buf: bytes | mmap.mmap, name: str, pos: int, op: int, length: int) -> int | None:
    """A record header that is not one (unknown opcode, or a length past the end): where to go on, or None."""
    nxt = _next_good_chunk(buf, pos + 1) if col.header is not None else None
    if nxt is not None:
        col.problems.append(CorruptMcapError(name, pos, f"unreadable record header (opcode 0x{op:02x}); "
                                             f"{nxt - pos} bytes skipped to the next intact chunk").args[0])
    elif op in _KNOWN_OPCODES:
        kinds: dict[int, str] = {Opcode.CHUNK: "a chunk", Opcode.MESSAGE_INDEX: "a message index"}
        what = kinds.get(op, f"record 0x{op:02x}")
        col.problems.append(TruncatedMcapError(name, pos, f"file ends inside {what} of {length} bytes").args[0])
    else:
        col.problems.append(CorruptMcapError(name, pos, f"unreadable record header (opcode 0x{op:02x}, "
                                             f"length {length})").args[0])
    return nxt


def _damaged(col: _Collector, name: str, pos: int, op: int, exc: Exception) -> bool:
    """Count a record whose content does not parse; False if reading cannot go on (no header yet)."""
    detail = str(exc) or type(exc).__name__
    if op == Opcode.CHUNK:
        col.damaged_chunks += 1
        col.problems.append(CorruptMcapError(name, pos, f"chunk {col.chunks}: {detail}; its messages are skipped, "
                                             "every other chunk is kept").args[0])
        return True
    if col.header is None:
        col.problems.append(CorruptMcapError(name, pos, f"record 0x{op:02x}: {detail}").args[0])
        return False
    col.problems.append(CorruptMcapError(name, pos, f"record 0x{op:02x} skipped: {detail}").args[0])
    return True


def _next_good_chunk(buf: bytes | mmap.mmap, start: int) -> int | None:
    """Offset of the next chunk record at or after `start` that parses with a valid CRC, or None."""
    n = len(buf)
    pos = buf.find(bytes([Opcode.CHUNK]), start)
    while pos != -1 and pos + 9 <= n:
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if pos + 9 + length <= n:
            try:
                if any(isinstance(r, (Message, Channel, Schema)) for r in _records_of(buf[pos:pos + 9 + length])):
                    return pos
            except Exception:  # noqa: BLE001, S112 - not a chunk after all
                pass
        pos = buf.find(bytes([Opcode.CHUNK]), pos + 1)
    return None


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
