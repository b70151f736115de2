"""The reference numbers of model.md: feasible optimum and best passive absorber."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.metrics import koc_acceleration
from absorber_ros.oracle import feasible_optimum
from absorber_ros.physics import Plant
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


def test_ideal_constant_deceleration_is_below_the_feasible_optimum_by_the_closed_valve_phase():
    """The oracle against the plant's own closed-valve stroke (RK4 kernel, not SciPy).

    Work-energy on the optimum: v0²/2 = ∫(-a) du over the closed phase + a_plat (d - u_c), so
    a_plat d - v0²/2 = ∫(a_plat + a) du > 0: the plateau exceeds the ideal v0²/(2d) by exactly
    what the closed phase, decelerating less than a_plat, gives away.
    """
    s = scenario("default")
    d, v0, dt = s.rig.stroke, s.impact.velocity, s.control.step
    ideal = v0**2 / (2 * d)
    assert ideal == pytest.approx(138.9, rel=1e-3)  # model.md
    o = feasible_optimum(s)
    out, hit = Plant(s).run_open_loop(np.full(int(0.03 / dt), s.valve.area_min))
    assert not hit
    t = np.arange(1, out.shape[0] + 1) * dt
    u, v, a = out[:, 0], out[:, 1], out[:, 2]
    gap = -a + koc_acceleration(u, v, d)  # -a minus the KOC level v²/(2 (d - u)) (Eq. 30)
    i = int(np.nonzero(gap >= 0.0)[0][0])
    f = -gap[i - 1] / (gap[i] - gap[i - 1])

    def at_switch(x: np.ndarray) -> float:
        return float(x[i - 1] + f * (x[i] - x[i - 1]))

    assert at_switch(t) == pytest.approx(o.switch_time, rel=1e-4)
    assert at_switch(u) == pytest.approx(o.switch_displacement, rel=1e-4)
    assert at_switch(v) == pytest.approx(o.switch_velocity, rel=1e-4)
    assert at_switch(-a) == pytest.approx(o.plateau_deceleration, rel=1e-4)
    a_plat = o.plateau_deceleration
    assert np.max(-a[:i]) < a_plat  # the closed phase stays below the plateau
    uu = np.concatenate([[0.0], u[:i], [at_switch(u)]])
    aa = np.concatenate([[0.0], a[:i], [at_switch(a)]])
    given_away = float(np.trapezoid(a_plat + aa, uu))
    assert a_plat * d - v0**2 / 2 == pytest.approx(given_away, rel=1e-3)
    assert a_plat - ideal == pytest.approx(given_away / d, rel=1e-3) and given_away > 0.0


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
