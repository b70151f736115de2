"""Physics invariants and analytic limits of the full and simplified models (model.md)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from conftest import open_loop, scenario
from scipy.integrate import solve_ivp

from absorber_ros.physics import GasConstants, Plant, SimplifiedModel, ValveCommand, orifice_flow, psi
from absorber_ros.physics.gas import area_for_flow, critical_ratio
from absorber_ros.physics.model import (
    X_HOUT,
    X_QIN,
    X_WDIST,
    X_WEXT,
    X_WSTOP,
    FullModel,
)

AIR = GasConstants.of(287.69, 1.4)


def total_energy(model: FullModel, x: tuple[float, ...], mass: float) -> float:
    """Kinetic + internal + work done against disturbance/stop - work of F_ext - heat in + enthalpy out."""
    return model.energy(list(x), mass) + x[X_WDIST] + x[X_WSTOP] - x[X_WEXT] - x[X_QIN] + x[X_HOUT]


def test_critical_ratio_air():
    assert critical_ratio(1.4) == pytest.approx(0.5283, abs=1e-4)


def test_flow_continuous_at_choke_point():
    q = AIR.q_cr
    below, above = psi(q * (1 - 1e-9), AIR), psi(q * (1 + 1e-9), AIR)
    assert abs(below - above) / below < 1e-8
    # Ψ has its maximum at the choke point: the subsonic branch only falls from there
    assert psi(q + 0.05, AIR) < psi(q, AIR)


def test_choked_flow_independent_of_downstream_pressure():
    p_up, T = 1.0e6, 300.0
    flows = [orifice_flow(1e-5, p_up, T, p_dn, T, AIR)[0] for p_dn in (1e5, 2e5, 3e5, 0.5 * p_up)]
    assert max(flows) - min(flows) <= 1e-15 * max(flows)
    sub = orifice_flow(1e-5, p_up, T, 0.9 * p_up, T, AIR)[0]
    assert sub < flows[0] * 0.9


def test_reverse_flow_is_mirror_image():
    fwd, T_fwd = orifice_flow(1e-5, 4e5, 310.0, 3e5, 290.0, AIR)
    rev, T_rev = orifice_flow(1e-5, 3e5, 290.0, 4e5, 310.0, AIR)
    assert fwd > 0 and rev == pytest.approx(-fwd, rel=1e-15)
    assert T_fwd == T_rev == 310.0  # the upstream side's temperature is carried


def test_area_for_flow_inverts_orifice_flow():
    q, _ = orifice_flow(7e-6, 5e5, 320.0, 3.5e5, 300.0, AIR)
    assert area_for_flow(q, 5e5, 320.0, 3.5e5, AIR) == pytest.approx(7e-6, rel=1e-12)


def test_reverse_flow_in_the_plant():
    """Chamber 1 at higher pressure: gas flows 1 -> 2 and the piston is pushed towards chamber 2."""
    s = scenario("default", **{"rig.p01": 500e3, "impact.velocity": 1e-6, "impact.time": 0.0})
    res = open_loop(s, 10e-6, n_steps=20)
    m1 = [r.truth.m1 for r in res]
    assert m1[-1] < m1[0] * 0.99
    assert res[-1].truth.m2 > res[0].truth.m2


def test_mass_conserved_without_leakage():
    s = scenario("default")
    res = open_loop(s, 7.1e-6)
    m0 = res[0].truth.m1 + res[0].truth.m2
    worst = max(abs(r.truth.m1 + r.truth.m2 - m0) / m0 for r in res)
    assert worst < 1e-9
    assert res[-1].truth.m2 < 0.8 * res[0].truth.m2  # gas really moved


@pytest.mark.parametrize(("area", "substeps"), [(0.0, 2), (7.1e-6, 2), (20e-6, 8)])
def test_global_energy_balance(area, substeps):
    """The fully open valve bottoms: the stiff end-stop contact needs finer sub-steps for 1e-6."""
    s = scenario("default", **{"disturbance.stiffness": 2000.0, "disturbance.damping": 40.0,
                               "disturbance.friction": 20.0, "control.substeps": substeps})
    plant = Plant(s)
    res = open_loop(s, area)
    e0 = total_energy(plant.model, res[0].truth.x, s.impact.mass) + 0.5 * s.impact.mass * s.impact.velocity**2
    drift = max(abs(total_energy(plant.model, r.truth.x, s.impact.mass) - e0) for r in res if r.truth.impacted)
    assert drift / e0 < 1e-6
    assert res[-1].truth.x[X_WDIST] > 1.0  # the disturbance did work


def test_energy_balance_with_heat_and_leak_to_atmosphere():
    s = scenario("default", **{"heat.coefficient": 500.0, "leakage.area_atmosphere": 0.5e-6,
                               "leakage.time": 0.005})
    plant = Plant(s)
    res = open_loop(s, 5e-6)
    e0 = total_energy(plant.model, res[0].truth.x, s.impact.mass) + 0.5 * s.impact.mass * s.impact.velocity**2
    drift = max(abs(total_energy(plant.model, r.truth.x, s.impact.mass) - e0) for r in res if r.truth.impacted)
    assert drift / e0 < 1e-6
    assert res[-1].truth.x[X_QIN] < 0.0  # compressed gas loses heat to the walls
    m_tot = res[-1].truth.m1 + res[-1].truth.m2
    assert m_tot < res[0].truth.m1 + res[0].truth.m2  # the leak took gas out


def test_closed_valve_matches_adiabatic_closed_form():
    s = scenario("default")
    r = s.rig
    k = s.gas.kappa
    res = open_loop(s, 0.0)
    worst = 0.0
    for x in res:
        tr = x.truth
        if not tr.impacted or tr.u < 1e-4:
            continue
        V1, V2 = r.A1 * (r.h01 + tr.u), r.A2 * (r.h02 - tr.u)
        F = r.p02 * (r.V02 / V2) ** k * r.A2 - r.p01 * (r.V01 / V1) ** k * r.A1
        worst = max(worst, abs(tr.F_pneu - F) / abs(F))
    assert worst < 1e-3
    assert worst < 1e-8  # in fact to round-off: the closed valve is exactly isentropic


def test_full_model_matches_simplified_model():
    """Adiabatic walls and a constant force difference: the six-state model reduces to Eqs. 11-20."""
    F_const = 150.0
    s = scenario("default", **{"disturbance.custom": "tests.forces:constant_150N", "impact.time": 0.0})
    area = 6e-6
    res = open_loop(s, area, n_steps=250)
    simp = SimplifiedModel(s, dF=-F_const)
    sol = solve_ivp(lambda t, y: simp.rhs(t, list(y), area), (0.0, 0.025), [0.0, s.impact.velocity, simp.m01],
                    method="DOP853", rtol=1e-11, atol=1e-14, dense_output=True)
    worst_u = worst_p = 0.0
    for r in res[1:]:
        tr = r.truth
        u, v, m1 = sol.sol(tr.t)
        p1, p2, _, _ = simp.algebraic(u, v, m1)
        worst_u = max(worst_u, abs(tr.u - u) / 0.09)
        worst_p = max(worst_p, abs(tr.p1 - p1) / p1, abs(tr.p2 - p2) / p2)
    assert worst_u < 1e-6
    assert worst_p < 1e-5


def test_substep_convergence():
    def peak(n_sub: int) -> float:
        s = scenario("default", **{"control.substeps": n_sub})
        return max(-r.truth.a for r in open_loop(s, 7.1e-6))

    p2, p4 = peak(2), peak(4)
    assert abs(p2 - p4) / p4 < 1e-5


def test_same_seed_same_result_exactly():
    s = scenario("noisy")
    a = open_loop(s, 5e-6, n_steps=200)
    b = open_loop(s, 5e-6, n_steps=200)
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        assert x.sample == y.sample, f"sample differs at step {i}"
        assert x.truth.x == y.truth.x, f"state differs at step {i}"
    c = open_loop(replace(s, control=replace(s.control, seed=2)), 5e-6, n_steps=200)
    assert any(x.sample.p1 != z.sample.p1 for x, z in zip(a, c, strict=True))


def test_warm_up_leaves_the_plant_as_it_was():
    s = scenario("noisy")
    cold = open_loop(s, 5e-6, n_steps=60)
    plant = Plant(s)
    assert plant.warm_up() >= 0.0
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng, 5e-6)
    for i, ref in enumerate(cold):
        assert res.sample == ref.sample and res.truth.x == ref.truth.x, f"step {i} differs after warm_up"
        res = plant.step(res.state, ValveCommand.constant(5e-6), rng)


def test_end_stop_reports_bottoming():
    s = scenario("default", **{"impact.velocity": 9.0})
    res = open_loop(s, 20e-6)
    assert res[-1].state.bottomed
    assert max(r.truth.u for r in res) < s.rig.h02
    assert not open_loop(scenario("default"), 0.0)[-1].state.bottomed


def test_second_impact_adds_momentum():
    s = scenario("default", **{"impact.second": {"time": 0.005, "mass": 1.0, "velocity": 5.0}})
    base = open_loop(scenario("default"), 7.1e-6, n_steps=70)
    hit = open_loop(s, 7.1e-6, n_steps=70)
    assert hit[-1].state.mass == pytest.approx(6.0)
    assert hit[-1].truth.u > base[-1].truth.u


def test_external_pulse_pushes():
    s = scenario("default", **{"impact.pulses": [{"time": 0.002, "duration": 0.003, "force": 2000.0}]})
    base = open_loop(scenario("default"), 7.1e-6, n_steps=60)
    push = open_loop(s, 7.1e-6, n_steps=60)
    assert push[-1].truth.v > base[-1].truth.v + 0.5
    assert push[-1].truth.x[X_WEXT] > 0.0


def test_leak_between_chambers_switches_on():
    s = scenario("default", **{"leakage.area_between": 5e-6, "leakage.time": 0.004})
    res = open_loop(s, 0.0, n_steps=100)
    m2 = [r.truth.m2 for r in res]
    i_on = next(i for i, r in enumerate(res) if r.truth.t - 0.0005 > 0.0041)
    assert m2[i_on - 5] == pytest.approx(m2[0], rel=1e-12)  # closed valve, no leak yet
    assert m2[-1] < m2[0] * 0.95


def test_actuator_lag_rate_and_dead_time():
    base = {"impact.time": 0.0}
    lag = Plant(scenario("default", **base, **{"valve.actuator": {"model": "lag", "time_constant": 5e-4}}))
    rate = Plant(scenario("default", **base, **{"valve.actuator": {"model": "rate", "rate_limit": 0.02}}))
    dead = Plant(scenario("default", **base, **{"valve.actuator": {"dead_time": 3e-4}}))
    rng = np.random.default_rng(0)
    cmd = ValveCommand.constant(10e-6)
    for plant, check in (
        (lag, lambda a: a == pytest.approx(10e-6 * (1 - math.exp(-0.2)), rel=1e-9)),
        (rate, lambda a: a == pytest.approx(2e-6, rel=1e-9)),
        (dead, lambda a: a == 0.0),
    ):
        r = plant.initial(rng, 0.0)
        r = plant.step(r.state, cmd, rng)
        assert check(r.truth.area)
    r = dead.initial(rng, 0.0)
    areas = []
    for _ in range(5):
        r = dead.step(r.state, cmd, rng)
        areas.append(r.truth.area)
    assert areas[:2] == [0.0, 0.0] and areas[3] == 10e-6


def test_sensor_models():
    s = scenario("default", **{
        "sensors.pressure": {"noise": 500.0, "bias": 300.0, "bits": 16, "range_min": 0.0, "range_max": 2e6},
        "sensors.displacement": {"latency": 3, "dropout": 0.2},
        "sensors.temperature": {"enabled": False},
        "impact.time": 0.02,
    })
    res = open_loop(s, 0.0, n_steps=150)
    rest = [r for r in res if not r.truth.impacted]
    err = np.array([r.sample.p1 - r.truth.p1 for r in rest])
    assert err.mean() == pytest.approx(300.0, abs=150.0)
    assert err.std() == pytest.approx(500.0, rel=0.2)
    lsb = 2e6 / (2**16 - 1)
    assert all(abs(r.sample.p2 / lsb - round(r.sample.p2 / lsb)) < 1e-6 for r in rest)
    assert all(math.isnan(r.sample.T1) for r in res)
    us = [r.sample.u for r in res]
    drops = sum(math.isnan(x) for x in us) / len(us)
    assert 0.1 < drops < 0.3
    for i in range(3, len(res)):
        if not math.isnan(res[i].sample.u):
            assert res[i].sample.u == res[i - 3].truth.u


def test_open_loop_kernel_equals_stepping():
    """The one-call open-loop path (passive tuning, benchmarks) is the step API's arithmetic exactly."""
    s = scenario("elastic")
    area = 7.1e-6
    stepped = [r.truth for r in open_loop(s, area, n_steps=Plant(s).impact_step + 300) if r.truth.impacted][1:]
    rows, hit = Plant(s).run_open_loop(np.full(len(stepped), area))
    assert not hit
    for i, tr in enumerate(stepped):
        assert (rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 8]) == (tr.u, tr.v, tr.a, tr.F_abs), f"step {i}"


def test_samples_and_truth_are_plain_floats():
    """Controllers do scalar math on samples: numpy scalars there cost them about 2x per step."""
    for name in ("default", "noisy"):
        for r in open_loop(scenario(name), 5e-6, n_steps=10):
            for obj in (r.sample, r.truth):
                for f in ("p1", "p2", "T1", "T2", "a", "u"):
                    assert type(getattr(obj, f)) is float, (name, type(obj).__name__, f)
