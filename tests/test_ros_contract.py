"""msgs_doc/ is the contract: generated from topics.py and the parameter schema, and up to date."""

from __future__ import annotations

import re
from pathlib import Path

from absorber_ros.params import load_scenario
from absorber_ros.ros.docgen import SERVICES, expected
from absorber_ros.ros.schema import CONTROLLER_PARAMS, PLANT_PARAMS, param_specs
from absorber_ros.topics import TOPICS, as_received, celsius_to_kelvin, kelvin_to_celsius

ROOT = Path(__file__).resolve().parent.parent


def test_msgs_doc_is_up_to_date() -> None:
    for name, text in expected().items():
        have = (ROOT / "msgs_doc" / name).read_text()
        assert have == text, f"msgs_doc/{name} is stale: run `python -m absorber_ros.ros.docgen`"


def test_every_topic_parameter_and_service_is_in_a_table() -> None:
    topics = (ROOT / "msgs_doc" / "topics.md").read_text()
    for t in TOPICS:
        row = re.search(rf"^\| `{re.escape(t.name)}` \| `{re.escape(t.type)}` \| (.*)$", topics, re.M)
        assert row, t.name
        cells = [c.strip() for c in row.group(1).split(" | ")]
        assert cells[0] == t.unit and t.publisher in row.group(0) and "reliable" in cells[3]
    params = (ROOT / "msgs_doc" / "parameters.md").read_text()
    for sp in (*PLANT_PARAMS, *CONTROLLER_PARAMS, *param_specs(load_scenario("default"))):
        assert f"| `{sp.name}` |" in params, sp.name
    services = (ROOT / "msgs_doc" / "services.md").read_text()
    for name, typ, _, _ in SERVICES:
        assert f"| `{name}` | `{typ}` |" in services


def test_temperature_boundary_is_the_same_function_both_ways() -> None:
    from absorber_ros.physics.plant import SensorSample

    s = SensorSample(0.1, 1000, 3e5, 3e5, 293.15 + 1e-13, 411.123456789, -120.0, 0.05)
    r = as_received(s)
    assert r.T1 == celsius_to_kelvin(kelvin_to_celsius(s.T1)) and r.p1 == s.p1 and r.u == s.u
    assert abs(r.T2 - s.T2) <= 1e-12 * s.T2
