"""The passive run in one kernel call (`passive_run.run_passive`) is the stepped loop's run bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import assert_same_trace

from absorber_ros import passive_run, tuning
from absorber_ros.control import make_controller
from absorber_ros.impact_run import run_closed_loop
from absorber_ros.oracle import feasible_optimum
from absorber_ros.params import Scenario
from absorber_ros.physics import Plant
from absorber_ros.scenario_file import load_scenario
from absorber_ros.sim import RunResult, simulate

GRID_CORNERS = [{"impact.mass": m, "impact.velocity": v, "disturbance.stiffness": k, "disturbance.damping": c}
                for m, v, k, c in [(2.5, 3.0, 0.0, 0.0), (7.5, 6.0, 0.0, 0.0), (2.5, 6.0, 2000.0, 0.0),
                                   (7.5, 3.0, 0.0, 40.0)]]
FAST = [
    ("default", {}), ("elastic", {}), ("viscous", {}), *(("default", c) for c in GRID_CORNERS),
    ("default", {"passive.area": 2e-5}),  # bottoms
    ("default", {"impact.time": 0.0, "valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4}),
    ("default", {"valve.actuator.model": "rate", "heat.coefficient": 100.0}),
    ("default", {"control.duration_max": 0.01}),  # ends at duration_max, before the stop
    ("default", {"control.post_stop": 0.0, "control.step": 2.5e-4}),
]
REFUSED = [
    ("noisy", {}),
    ("default", {"valve.actuator.dead_time": 2e-4}),
    ("default", {"leakage.area_between": 2e-7, "leakage.time": 0.004}),
    ("default", {"impact.pulses": [{"time": 0.004, "duration": 0.002, "force": 300.0}]}),
    ("default", {"impact.second": {"time": 0.004, "mass": 1.0, "velocity": 2.0}}),
]


def stepped(s: Scenario, controller: str = "passive") -> RunResult:
    """`simulate` as it is without the whole-run path: the closed loop, step by step."""
    ctrl = make_controller(controller, s)
    ctrl.reset()
    oracle = feasible_optimum(s)
    trace, summary = run_closed_loop(s, ctrl.step).finish(ctrl.name, oracle)
    return RunResult(summary, trace, oracle)


def assert_same_run(a: RunResult, b: RunResult) -> None:
    """Every trace column but compute_us bit for bit (NaN and the sign of zero included), and the summary
    but the controller's timing."""
    assert_same_trace(a.trace, b.trace)
    ma, mb = a.metrics, b.metrics
    assert ma.keys() == mb.keys()
    for k in ma:
        if k != "controller_step_us":
            assert repr(ma[k]) == repr(mb[k]), k


@pytest.mark.parametrize(("name", "overrides"), FAST)
def test_whole_run_equals_the_stepped_loop(name: str, overrides: dict) -> None:
    s = load_scenario(name, overrides)
    assert passive_run.run_passive(s, make_controller("passive", s)) is not None
    passive_run._runs.clear()
    fast = simulate(s, "passive")
    assert_same_run(fast, stepped(s))
    assert np.isnan(fast.trace["compute_us"]).all()
    assert fast.metrics["controller_step_us"] == {"median": None, "p99": None, "max": None}
    assert_same_run(simulate(s, "passive"), fast)  # from the kept run


def test_the_cases_cover_a_bottoming_run_and_one_cut_at_duration_max() -> None:
    runs = {str(ov): simulate(load_scenario(n, ov), "passive") for n, ov in FAST}
    assert runs[str({"passive.area": 2e-5})].metrics["bottomed"]
    assert runs[str(GRID_CORNERS[1])].metrics["bottomed"]
    assert runs[str({"control.duration_max": 0.01})].metrics["stop_time"] is None


@pytest.mark.parametrize(("name", "overrides"), REFUSED)
def test_other_runs_take_the_stepped_loop(name: str, overrides: dict) -> None:
    s = load_scenario(name, {**overrides, "control.step": 2.5e-4})
    assert passive_run.run_passive(s, make_controller("passive", s)) is None
    res = simulate(s, "passive")
    assert np.isfinite(res.trace["compute_us"][:-1]).all()
    assert_same_run(res, stepped(s))


def test_only_the_passive_controller_takes_it() -> None:
    s = load_scenario("default", {"control.step": 2.5e-4})
    assert passive_run.run_passive(s, make_controller("two_stage", s)) is None
    assert not math.isnan(simulate(s, "two_stage").trace["compute_us"][0])


def test_the_tuned_areas_admissible_verdict_is_the_scored_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """Passive tuning keeps its last admissible whole run: the scored run of the tuned area is that run,
    with no kernel call of its own."""
    s = load_scenario("default", {"impact.mass": 4.0, "control.step": 2.5e-4})
    tuning._cache.clear()
    passive_run._runs.clear()
    tuned = replace(s, passive=replace(s.passive, area=tuning.tuned_area(s)))
    K = Plant(s).K

    def no_call(*args: object) -> None:
        raise AssertionError("the scored run ran the kernel")

    monkeypatch.setattr(K, "run_passive_span_k", no_call)
    res = simulate(tuned, "passive")
    monkeypatch.undo()
    assert_same_run(res, stepped(tuned))


def test_kept_runs_are_per_bit_pattern() -> None:
    """A closed valve commanded as 0.0 and as -0.0 are two runs (the trace's Av keeps the sign)."""
    for area in (0.0, -0.0):
        s = load_scenario("default", {"passive.area": area, "control.duration_max": 0.02})
        res = simulate(s, "passive")
        assert_same_run(res, stepped(s))
        assert np.signbit(res.trace["Av"][1:]).all() == (str(area) == "-0.0")
