"""The pure MCAP writer/reader: Jazzy schemas, rosbag2 layout, two independent readers, damage."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import scenario
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from test_recording_support import TS, cdr, step_messages, write_sim_recording

from absorber_ros.recording import (
    McapError,
    NotMcapError,
    RecordingWriter,
    definition,
    load,
    open_recording,
    parse_recording,
    recover,
    stamp_ns,
)
from absorber_ros.recording.definitions import SEPARATOR, sections
from absorber_ros.sim import simulate
from absorber_ros.topics import DATA_QOS, TOPICS, TRUTH_FIELDS

TYPES = sorted({t.type for t in TOPICS})
SHARE = Path(sys.prefix) / "share"
"""Where the ROS wheels install their type descriptions (share/<pkg>/msg/<Type>.json) in this environment."""


@pytest.fixture(scope="module")
def rec_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    live, counts = write_sim_recording(path, scenario())
    return path, live, counts


# -- schema store -------------------------------------------------------------------------------------
@pytest.mark.parametrize("msgtype", TYPES)
def test_definitions_equal_rosbags_jazzy(msgtype):
    d = definition(msgtype)
    text, _ = TS.generate_msgdef(msgtype, ros_version=2)
    assert d.text == text
    assert d.rihs01 == TS.hash_rihs01(msgtype)
    assert d.rihs01.startswith("RIHS01_") and len(d.rihs01) == 7 + 64
    # dependencies as `MSG: pkg/Type` sections after a line of 80 '='
    for line in d.text.splitlines():
        if line.startswith("MSG: "):
            assert line.count("/") == 1, line
    assert SEPARATOR == "=" * 80 and (SEPARATOR in d.text) == ("/" in sections(d.text)[""])


_PRIM = {"float64": "double", "float32": "float", "bool": "boolean", "byte": "octet", "char": "uint8"}


def _rclpy_type(msg_type: str) -> str:
    base, arr = (msg_type.split("[", 1) + [""])[:2]
    base = _PRIM.get(base, base)
    if arr == "]":
        return f"sequence<{base}>"
    if arr:
        return f"{base}[{arr}"
    return base


def _fields(section: str) -> dict[str, str]:
    out = {}
    for line in section.splitlines():
        parts = line.split("#", 1)[0].split()
        if len(parts) < 2 or "=" in " ".join(parts):  # blank, comment or constant
            continue
        typ, name = parts[:2]
        out[name] = _rclpy_type(typ)
    return out


@pytest.mark.parametrize("msgtype", TYPES)
def test_definitions_match_rclpy_message_classes(msgtype):
    """Every section of the stored definition has exactly the fields (names, order, types) of the rclpy class."""
    import importlib

    for name, text in sections(definition(msgtype).text).items():
        full = msgtype if name == "" else name.replace("/", "/msg/")
        pkg, _, cls = full.split("/")
        klass = getattr(importlib.import_module(f"{pkg}.msg"), cls)
        expected = klass.get_fields_and_field_types()
        assert list(_fields(text).items()) == list(expected.items()), full


@pytest.mark.parametrize("msgtype", TYPES)
def test_hashes_match_type_descriptions_shipped_with_ros(msgtype):
    pkg, _, cls = msgtype.split("/")
    f = SHARE / pkg / "msg" / f"{cls}.json"
    assert f.exists(), f"{f} missing: the ROS message wheels install their type descriptions there"
    hashes = json.loads(f.read_text())["type_hashes"]
    own = next(h["hash_string"] for h in hashes if h["type_name"] == msgtype)
    assert definition(msgtype).rihs01 == own


def test_unknown_type_is_a_clear_error():
    with pytest.raises(McapError, match="no ROS 2 Jazzy definition for message type `nope/msg/Nope`"):
        definition("nope/msg/Nope")


# -- writer round trips -------------------------------------------------------------------------------
def _sample_stream():
    res = simulate(scenario())
    for k in range(0, 30):
        yield from step_messages(res.trace, k, 1e-4)


def test_bytesio_round_trip_rosbag2_layout():
    buf = io.BytesIO()
    w = RecordingWriter(buf, chunk_size=4096)
    w.start({"scenario_name": "default", "seed": 7})
    for t in TOPICS:
        w.add_topic(t.name, t.type, t.qos)
    sent: dict[str, list[bytes]] = {}
    types = {t.name: t.type for t in TOPICS}
    for topic, t_ns, msg in _sample_stream():
        data = cdr(msg, types[topic])
        assert stamp_ns(data) == t_ns
        w.write(topic, data, t_ns)
        sent.setdefault(topic, []).append(data)
    stats = w.finish()
    assert stats.counts == {t.name: len(sent.get(t.name, [])) for t in TOPICS}

    raw = buf.getvalue()
    rec = parse_recording(raw)
    assert rec.complete and rec.problem is None and rec.profile == "ros2"
    for topic, datas in sent.items():
        assert [m.data for m in rec.messages[topic]] == datas
    assert rec.run_metadata()["seed"] == 7

    reader = make_reader(io.BytesIO(raw), decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in sent.values())
    assert len(summary.chunk_indexes) > 1 and all(ci.message_index_offsets for ci in summary.chunk_indexes)
    for ch in summary.channels.values():
        sc = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "cdr" and sc.encoding == "ros2msg"
        assert sc.name == types[ch.topic] and sc.data.decode() == definition(sc.name).text
        assert ch.metadata["topic_type_hash"] == definition(sc.name).rihs01
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos[0]["reliability"] == "reliable" and qos[0]["depth"] == DATA_QOS.depth
    metas = {m.name: m.metadata for m in reader.iter_metadata()}
    bag = yaml.safe_load(metas["rosbag2"]["serialized_metadata"])
    assert bag["version"] == 9 and bag["storage_identifier"] == "mcap"
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in bag["topics_with_message_count"]} == stats.counts
    n = 0
    for _schema, ch, msg, ros in reader.iter_decoded_messages():
        assert msg.log_time == msg.publish_time
        n += 1
        if ch.topic.endswith("/truth"):
            assert list(ros.name) == list(TRUTH_FIELDS)
    assert n == summary.statistics.message_count


def test_two_independent_readers_agree_with_published_counts(rec_file):
    path, live, counts = rec_file
    # reader 1: rosbags AnyReader deserializes every message on every channel
    got: dict[str, int] = {}
    with AnyReader([path], default_typestore=TS) as r:
        for conn, _t, data in r.messages():
            msg = r.deserialize(data, conn.msgtype)
            got[conn.topic] = got.get(conn.topic, 0) + 1
            if conn.topic == "/absorber/truth":
                assert list(msg.name) == list(TRUTH_FIELDS)
        for conn in r.connections:
            assert conn.msgdef.data == definition(conn.msgtype).text
            assert conn.ext.offered_qos_profiles[0].depth == DATA_QOS.depth
    assert got == counts
    # reader 2: mcap make_reader with the mcap-ros2-support decoder
    got2: dict[str, int] = {}
    u = []
    with open(path, "rb") as fh:
        for _s, ch, _m, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got2[ch.topic] = got2.get(ch.topic, 0) + 1
            if ch.topic == "/absorber/truth":
                u.append(ros.position[0])
    assert got2 == counts
    # and our loader gives the same numbers as arrays
    d = load(path)
    assert np.array_equal(d["/absorber/truth"]["u"], np.array(u))
    assert d["/absorber/truth"]["t"][0] == 0.0 and np.all(np.diff(d["/absorber/truth"]["log_time"]) == 100_000)


# -- damage -------------------------------------------------------------------------------------------
def test_truncated_file_keeps_completed_chunks_and_recovers(rec_file, tmp_path):
    path, _live, counts = rec_file
    raw = path.read_bytes()
    full = open_recording(path)
    for frac in (0.3, 0.6, 0.95):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(raw[: int(len(raw) * frac)])
        rec = open_recording(cut)
        assert not rec.complete and "truncated" in rec.problem and str(cut) in rec.problem
        got = rec.counts()
        assert 0 < sum(got.values()) <= sum(counts.values())
        if frac < 0.9:  # cut inside the data section: the chunk in progress is lost
            assert sum(got.values()) < sum(counts.values())
        for topic, msgs in rec.messages.items():  # a prefix of what was written
            assert [m.data for m in msgs] == [m.data for m in full.messages[topic][: len(msgs)]]
        fixed = tmp_path / f"fixed{frac}.mcap"
        assert recover(cut, fixed) == got
        with AnyReader([fixed], default_typestore=TS) as r:
            n = sum(1 for c, _t, d in r.messages() if r.deserialize(d, c.msgtype) is not None)
        assert n == sum(got.values())
        assert open_recording(fixed).complete


@pytest.mark.parametrize("content, error, text", [
    (b"", NotMcapError, "not an MCAP file"),
    (b"time,u,v\n0,0,0\n", NotMcapError, "not an MCAP file"),
    (b"\x89MCAP0\r\n" + b"\x00" * 3, McapError, "truncated or damaged at byte 8.*no intact MCAP header"),
    (b"\x89MCAP0\r\n" + b"\x0c" + bytes(8) + b"\x89MCAP0\r\n", McapError, "corrupt record at byte 8"),
])
def test_bad_files_get_clear_errors(tmp_path, content, error, text):
    f = tmp_path / "bad.mcap"
    f.write_bytes(content)
    with pytest.raises(error, match=text):
        open_recording(f)


def test_corrupt_chunk_is_reported_with_offset(rec_file, tmp_path):
    path, _live, _counts = rec_file
    raw = bytearray(path.read_bytes())
    full = open_recording(path)
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    c = chunks[len(chunks) // 2]
    mid = c.chunk_start_offset + c.chunk_length // 2
    raw[mid:mid + 64] = bytes(64)  # zero a stretch in the middle of a chunk (its records or compressed data)
    f = tmp_path / "corrupt.mcap"
    f.write_bytes(bytes(raw))
    rec = open_recording(f)
    assert not rec.complete and ("corrupt" in rec.problem or "truncated" in rec.problem)
    assert "byte" in rec.problem and sum(rec.counts().values()) < sum(full.counts().values())


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(McapError, match="no such file"):
        open_recording(tmp_path / "nope.mcap")
    with pytest.raises(McapError, match="is a directory"):
        open_recording(tmp_path)


def test_writer_lifecycle_errors():
    w = RecordingWriter(io.BytesIO())
    with pytest.raises(McapError, match="start"):
        w.add_topic("/x", "rosgraph_msgs/msg/Clock")
    w.start()
    w.add_topic("/x", "rosgraph_msgs/msg/Clock")
    with pytest.raises(McapError, match="unknown topic"):
        w.write("/y", b"\x00\x01\x00\x00" + bytes(8), 0)
    with pytest.raises(ValueError, match="`chunk_size`"):
        RecordingWriter(io.BytesIO(), chunk_size=10)
    assert math.isfinite(w.finish().size_bytes)


def _same(a, b, where: str) -> None:
    """Recursive equality of message `a` (decoded from the file's schemas) and `b` (rosbags' Jazzy store)."""
    if dataclasses.is_dataclass(b):
        for f in dataclasses.fields(b):
            if not f.name.startswith("__") and not f.name.isupper():  # skip constants
                _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(b, (list, np.ndarray)) and not isinstance(b, (str, bytes)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(b, float) and math.isnan(b):
        assert math.isnan(a), where
    else:
        assert a == b, where


def test_decoder_from_recorded_schemas_equals_the_jazzy_store_on_every_message(rec_file):
    path, _live, _counts = rec_file
    rec = open_recording(path)
    for topic, info in rec.topics.items():
        for m, (_lt, mine) in zip(rec.messages[topic], rec.decoded(topic), strict=True):
            _same(mine, TS.deserialize_cdr(m.data, info.type), topic)


def test_cdr_decoder_rejects_short_payload(rec_file):
    path, _live, _counts = rec_file
    rec = open_recording(path)
    dec = rec.decoder("/absorber/truth")
    with pytest.raises(McapError, match="a 40-byte message on /absorber/truth does not match the schema "
                                        "sensor_msgs/msg/JointState"):
        dec(rec.messages["/absorber/truth"][0].data[:40])


def test_rosbag2_metadata_makes_a_valid_bag_directory(rec_file, tmp_path):
    """metadata.yaml = the `rosbag2` record: rosbags opens the directory as a rosbag2 v9 bag."""
    import shutil

    path, _live, counts = rec_file
    rec = open_recording(path)
    bag = tmp_path / "bag"
    bag.mkdir()
    shutil.copy(path, bag / path.name)
    info = yaml.safe_load(rec.metadata["rosbag2"]["serialized_metadata"])
    (bag / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    with AnyReader([bag], default_typestore=TS) as r:
        assert {c.topic: c.msgcount for c in r.connections} == counts
        for c in r.connections:
            assert c.digest == definition(c.msgtype).rihs01
            assert c.ext.offered_qos_profiles[0].depth == DATA_QOS.depth
        assert sum(1 for _ in r.messages()) == sum(counts.values())
