"""The shipped Foxglove layouts: every topic and message path they name exists (msgs_doc and the message
definitions the nodes publish), the named-vector indices are the names the labels say, and the files are what
`absorber_ros.layouts` generates."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from absorber_ros import layouts
from absorber_ros.live import RUN_INFO_SCHEMA
from absorber_ros.recording.definitions import definition, sections
from absorber_ros.topics import SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS

ROOT = Path(__file__).resolve().parent.parent
DOC_TOPICS = set(re.findall(r"^\| `(/[^`]+)` \| `([^`]+)` \|", (ROOT / "msgs_doc" / "topics.md").read_text(), re.M))
LIVE_DOC = (ROOT / "msgs_doc" / "live.md").read_text()
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}
NUMERIC = PRIMITIVES - {"string", "wstring", "bool"}
STEP = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+)\]")


def _fields(msgtype: str) -> dict[str, dict[str, str]]:
    """{type name ('' = the root): {field: its type}} of a ros2msg definition (constants left out)."""
    out = {}
    for name, body in sections(definition(msgtype).text).items():
        fields = {}
        for line in body.splitlines():
            line = line.split("#")[0].strip()
            if not line or "=" in line:
                continue
            typ, field = line.split()[:2]
            fields[field] = typ
        out[name] = fields
    return out


def resolve(msgtype: str, steps: str) -> str:
    """The type a message path's `steps` (``.accel.linear.x``, ``.position[2]``) reach in `msgtype`; AssertionError
    if a field does not exist or an index is applied to a non-array."""
    defs = _fields(msgtype)
    pkg = msgtype.split("/")[0]
    current = ""
    typ = msgtype
    pos = 0
    for m in STEP.finditer(steps):
        assert m.start() == pos, f"{steps!r}: cannot parse at {steps[pos:]!r}"
        pos = m.end()
        if m.group(1):
            fields = defs[current]
            assert m.group(1) in fields, f"{msgtype}: no field {m.group(1)!r} in {current or 'the root'}"
            typ = fields[m.group(1)]
        else:
            assert typ.endswith("]"), f"{msgtype}{steps}: index on the non-array {typ}"
            typ = typ[:typ.index("[")]
        base = typ.split("[")[0]
        if base not in PRIMITIVES:
            current = base if "/" in base else f"{pkg if current == '' else current.split('/')[0]}/{base}"
            current = current if current in defs else next(k for k in defs if k.endswith("/" + base))
    assert pos == len(steps), f"{steps!r}: trailing {steps[pos:]!r}"
    return typ


@pytest.mark.parametrize("kind", layouts.KINDS)
def test_layout_files_are_the_generated_ones_and_import_as_json(kind):
    f = layouts.file_for(kind, ROOT)
    assert f.read_text() == layouts.text(kind), f"regenerate: python -m absorber_ros.layouts ({f.name})"
    doc = json.loads(f.read_text())
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(doc)
    placed = set(re.findall(r'"([A-Za-z]+![a-z]+)"', json.dumps(doc["layout"])))
    assert placed == set(doc["configById"]), "every panel configured is placed, and only those"


@pytest.mark.parametrize("kind", layouts.KINDS)
def test_every_path_a_layout_names_exists(kind):
    doc = json.loads(layouts.file_for(kind, ROOT).read_text())
    types = {t.name: t.type for t in TOPICS}
    assert {(n, t) for n, t in types.items()} <= DOC_TOPICS  # the contract is what msgs_doc/topics.md lists
    seen = set()
    for path in layouts.paths(doc):
        topic, _, rest = path.partition(".")
        seen.add(topic)
        if topic == layouts.RUN_INFO:  # the live server's own channel (msgs_doc/live.md)
            assert f"`{topic}`" in LIVE_DOC
            assert not rest or rest in RUN_INFO_SCHEMA["properties"], path
            continue
        assert (topic, types.get(topic)) in DOC_TOPICS, f"{topic} is not in msgs_doc/topics.md"
        if rest:
            leaf = resolve(types[topic], "." + rest)
            assert leaf in NUMERIC, f"{path} is {leaf}, not a number a Plot can draw"
    for needed in ("/absorber/sensors/p1", "/absorber/sensors/p2", "/absorber/valve/command", "/absorber/valve/actual",
                   "/absorber/sensors/T1", "/absorber/sensors/T2", "/absorber/controller/signals", "/diagnostics",
                   "/absorber/sensors/displacement", layouts.RUN_INFO):
        assert needed in seen, needed


def test_named_vector_indices_match_the_labels():
    for _, title, series in layouts.PLOTS:
        assert re.search(r"\([^)]*(m/s²|Pa|m²|m|m/s|°C)\)$", title), f"no unit in {title!r}"
        for path, label in series:
            m = re.match(r"/absorber/(truth|controller/signals)\.position\[(\d+)\]$", path)
            if m:
                names = TRUTH_FIELDS if m.group(1) == "truth" else SIGNAL_FIELDS
                assert names[int(m.group(2))] in label.split(), (path, label)


def test_resolve_rejects_what_does_not_exist():
    assert resolve("geometry_msgs/msg/AccelStamped", ".accel.linear.x") == "float64"
    assert resolve("trajectory_msgs/msg/JointTrajectory", ".points[0].positions[0]") == "float64"
    with pytest.raises(AssertionError):
        resolve("sensor_msgs/msg/FluidPressure", ".pressure")
    with pytest.raises(AssertionError):
        resolve("sensor_msgs/msg/FluidPressure", ".fluid_pressure[0]")


def test_render_draws_every_panel_from_a_recording(tmp_path):
    """The README's picture: the layout's panels from a recording's own messages (and nothing from thin air)."""
    from conftest import scenario
    from test_recording_support import write_sim_recording

    from absorber_ros.recording import open_recording

    mcap = tmp_path / "run.mcap"
    write_sim_recording(mcap, scenario(), "assumed_kinematics")
    rec = open_recording(mcap)
    _, msg = next(iter(rec.decoded("/absorber/sensors/p1")))
    assert layouts.value_at(msg, ".fluid_pressure") == msg.fluid_pressure
    _, msg = next(iter(rec.decoded("/absorber/truth")))
    assert layouts.value_at(msg, ".position[2]") == msg.position[TRUTH_FIELDS.index("a")]
    png = layouts.render(mcap, tmp_path / "layout.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 50_000
