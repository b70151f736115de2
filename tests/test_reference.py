"""The reference numbers of model.md: feasible optimum and best passive absorber."""

from __future__ import annotations

import pytest
from conftest import scenario

from absorber_ros.oracle import feasible_optimum
from absorber_ros.sim import simulate
from absorber_ros.tuning import tune_passive


@pytest.mark.parametrize(("name", "ref"), [("default", 175.2), ("elastic", 168.4), ("viscous", 150.3)])
def test_feasible_optimum_reference(name, ref):
    o = feasible_optimum(scenario(name))
    assert o.plateau_deceleration == pytest.approx(ref, rel=5e-3)
    assert o.feasible


def test_koc_switch_point_reference():
    o = feasible_optimum(scenario("default"))
    assert o.switch_displacement == pytest.approx(43.3e-3, rel=5e-3)
    assert o.switch_time == pytest.approx(9.36e-3, rel=5e-3)
    assert o.switch_velocity == pytest.approx(4.04, rel=5e-3)


def test_ideal_constant_deceleration_is_below_the_feasible_optimum():
    s = scenario("default")
    ideal = s.impact.velocity**2 / (2 * s.rig.stroke)
    assert ideal == pytest.approx(138.9, rel=1e-3)
    assert feasible_optimum(s).plateau_deceleration > ideal


def test_best_passive_reference():
    r = tune_passive(scenario("default"))
    assert r.area == pytest.approx(7.1e-6, rel=0.02)
    assert r.peak_deceleration == pytest.approx(351.0, rel=5e-3)
    assert r.optimality_ratio == pytest.approx(2.0, rel=0.01)


def test_passive_summary_on_default():
    m = simulate(scenario("default"), "passive").metrics
    assert m["optimality_ratio"] == pytest.approx(2.0, rel=0.01)
    assert not m["bottomed"]
    assert m["stop_time"] is not None and m["stop_displacement"] <= 0.090
    assert m["energy_absorbed_fraction"] > 0.995
    assert m["valve_total_variation"] == 0.0


def test_infeasible_plateau_is_flagged():
    """2.5 kg at 3 m/s against c = 40 N s/m: the plateau needs less force than an open valve leaves."""
    o = feasible_optimum(scenario("viscous", **{"impact.mass": 2.5, "impact.velocity": 3.0}))
    assert not o.feasible
    assert "not reachable" in o.note
