"""msgs_doc/ is the contract: generated from topics.py and the parameter schema, and up to date."""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from absorber_ros.ros.docgen import expected
from absorber_ros.scenario_file import load_scenario
from absorber_ros.topics import TOPICS, as_received, celsius_to_kelvin

ROOT = Path(__file__).resolve().parent.parent


def test_msgs_doc_is_up_to_date() -> None:
    for name, text in expected().items():
        have = (ROOT / "msgs_doc" / name).read_text()
        assert have == text, f"msgs_doc/{name} is stale: run `python -m absorber_ros.ros.docgen`"
    from absorber_ros.ros.docgen import readme_with_keys

    readme = (ROOT / "README.md").read_text()
    assert readme_with_keys(readme) == readme, "README's summary keys are stale: run python -m absorber_ros.ros.docgen"


def _rows(text: str, section: str) -> list[list[str]]:
    """Cells of the table rows after the heading `section` (up to the next heading)."""
    body = text.split(section, 1)[1].split("\n#", 1)[0]
    return [[c.strip() for c in ln.strip().strip("|").split(" | ")] for ln in body.splitlines()
            if ln.startswith("| `")]


def _scenario_leaves(obj: object, prefix: str = "") -> dict[str, tuple[object, dict]]:
    """Every scalar field of the scenario dataclasses, walked here (not through ros.schema)."""
    out: dict[str, tuple[object, dict]] = {}
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out |= _scenario_leaves(v, f"{prefix}{f.name}.")
        elif isinstance(v, (bool, int, float, str)):
            out[f"{prefix}{f.name}"] = (v, dict(f.metadata))
    return out


def test_scenario_parameter_table_documents_the_default_scenario() -> None:
    """msgs_doc/parameters.md, read as a user reads it, against the scenario dataclasses themselves."""
    rows = _rows((ROOT / "msgs_doc" / "parameters.md").read_text(), "## Scenario parameters")
    names = [r[0].strip("`") for r in rows]
    assert len(names) == len(set(names)), "a parameter is documented twice"
    doc = {n: r for n, r in zip(names, rows, strict=True)}
    leaves = _scenario_leaves(load_scenario("default"))
    for not_a_parameter in ("name", "description", "controller.strategy"):  # the strategy: controller_node's own
        del leaves[not_a_parameter]
    assert set(leaves) <= set(doc), f"scenario fields without a row: {sorted(set(leaves) - set(doc))}"
    for name, (value, meta) in leaves.items():
        _, typ, default, _, unit, _ = doc[name]
        ros = {bool: "bool", int: "integer", float: "double", str: "string"}[type(value)]
        assert typ == ros, (name, typ, ros)
        shown = default.strip("`")
        parsed = (shown == "true") if isinstance(value, bool) else shown if isinstance(value, str) else \
            ast.literal_eval(shown)
        assert parsed == value and type(parsed) is type(value), (name, default, value)
        assert unit == (meta.get("unit") or "—"), (name, unit, meta.get("unit"))
    extra = set(doc) - set(leaves)  # optional fields that are None in the default scenario
    assert all(doc[n][2] in ("NaN (not set)", "''") for n in extra), sorted(extra)


def test_topic_table_lists_each_topic_once() -> None:
    rows = _rows((ROOT / "msgs_doc" / "topics.md").read_text(), "# Topics")
    names = [r[0].strip("`") for r in rows]
    assert sorted(names) == sorted(t.name for t in TOPICS) and len(names) == len(set(names))


def test_temperature_boundary_is_the_same_function_both_ways() -> None:
    """In-process `as_received` hands the controller, bit for bit, what the ROS path does: the plant's
    Temperature message (°C, serialised CDR) read raw by the controller's wire reader, back in K."""
    pytest.importorskip("rclpy")
    from rclpy.serialization import serialize_message

    from absorber_ros.physics import Plant
    from absorber_ros.ros import wire
    from absorber_ros.ros.convert import SensorMessages

    res = Plant(load_scenario("default")).initial(np.random.default_rng(0))
    msgs = SensorMessages([0.0] * 4)
    read = wire.READERS["sensor_msgs/msg/Temperature"]
    # within [136.6, 546.3] K the subtraction is exact (Sterbenz) and the round trip too; above it is not
    temps = np.concatenate([np.random.default_rng(1).uniform(lo, hi, 200) for lo, hi in ((250, 450), (550, 1500))])
    changed = 0
    for k, (T1, T2) in enumerate(temps.reshape(-1, 2)):
        s = dataclasses.replace(res.sample, T1=float(T1), T2=float(T2), step=k)
        msgs.fill(k * 100_000, s, res.truth)
        over_ros = []
        for m in (msgs.T1, msgs.T2):
            ns, c = read(serialize_message(m))
            assert ns == k * 100_000
            over_ros.append(celsius_to_kelvin(c))
        r = as_received(s)
        assert (r.T1, r.T2) == tuple(over_ros)
        assert (r.p1, r.p2, r.a, r.u) == (s.p1, s.p2, s.a, s.u)
        changed += (r.T1 != s.T1) + (r.T2 != s.T2)
    assert changed > 0  # the K -> °C -> K round trip does move last bits: skipping it would be caught
    msgs.fill(0, dataclasses.replace(res.sample, T1=293.15), res.truth)
    assert msgs.T1.temperature == pytest.approx(20.0, abs=1e-12)  # the message carries °C
