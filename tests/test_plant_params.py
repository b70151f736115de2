"""The plant node's parameters, declared once: `PLANT_PARAMS` is generated from `SessionConfig` and `PlantConfig`,
and the values a node reads build the same two objects (no third list to keep in step)."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import scenario

from absorber_ros.ros.schema import COMMON_PARAMS, PLANT_PARAMS, PlantConfig
from absorber_ros.session import Pacing, PlantSession, SessionConfig

DEFAULTS = {sp.name: sp.default for sp in PLANT_PARAMS}


def test_every_parameter_is_declared_once_from_a_field() -> None:
    names = [sp.name for sp in PLANT_PARAMS]
    assert len(names) == len(set(names)), names
    fields = [f.metadata["param"] for cls in (SessionConfig, PlantConfig) for f in dataclasses.fields(cls)
              if f.metadata.get("param")]
    assert names == [sp.name for sp in COMMON_PARAMS] + fields


def test_the_declared_defaults_build_the_dataclasses_defaults() -> None:
    """The descriptors' defaults, read back as a node reads them, give what the dataclasses hold by default (hold_steps
    0 resolved to 1 ms: 10 steps at the default 0.1 ms)."""
    s = scenario("default")
    got = PlantConfig.from_values(DEFAULTS, s, 7e-6, "domain 3")
    assert got == PlantConfig(SessionConfig(hold_steps=10, safe_area=7e-6, where="domain 3"))
    timing = next(sp for sp in PLANT_PARAMS if sp.name == "timing")
    assert (timing.kind, timing.default, timing.choices) == (str, "lockstep", ("lockstep", "realtime"))


@pytest.mark.parametrize(("param", "value", "field", "expected"), [
    ("timing", "realtime", "session.pacing", Pacing.REALTIME),
    ("real_time_factor", 0.25, "session.real_time_factor", 0.25),
    ("command_timeout", 5.0, "session.command_timeout_s", 5.0),
    ("hold_steps", 3, "session.hold_steps", 3),
    ("abort_after", 20.0, "session.abort_after_s", 20.0),
    ("start_timeout", 30.0, "session.start_timeout_s", 30.0),
    ("record_signals", False, "session.wait_for_signals", False),
    ("record_signals", False, "record_signals", False),
    ("wait_for_subscribers", 2, "wait_for_subscribers", 2),
    ("wait_for_controller", False, "wait_for_controller", False),
    ("auto_start", True, "auto_start", True),
    ("exit_when_done", True, "exit_when_done", True),
    ("out_dir", "/tmp/x", "out_dir", "/tmp/x"),
    ("controller_label", "aia", "controller_label", "aia"),
    ("executor", "single", "executor", "single"),
    ("diagnostics_period", 7, "diagnostics_period", 7),
])
def test_each_parameter_lands_in_its_field(param: str, value: object, field: str, expected: object) -> None:
    cfg = PlantConfig.from_values({**DEFAULTS, param: value}, scenario("default"), 7e-6)
    obj: object = cfg
    for part in field.split("."):
        obj = getattr(obj, part)
    assert obj == expected and type(obj) is type(expected)


def test_a_session_given_no_hold_steps_holds_for_1_ms() -> None:
    class Port:
        def publish(self, res: object, run_tag: str) -> None: ...

        def report(self, level: str, message: str) -> None: ...

    s = scenario("default", **{"control.step": 5e-4})
    assert PlantSession(s, SessionConfig(), Port()).cfg.hold_steps == 2
