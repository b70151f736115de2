"""The IPC blocks against hand-checked values and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import open_loop, scenario

from absorber_ros.control.base import ControllerConfig
from absorber_ros.control.blocks import (
    GasState,
    StepModel,
    exponential_kinematics,
    gidp_linear_target,
    identify,
    idp,
    inverse_dynamics,
    koc,
    linear_kinematics,
    quadratic_kinematics,
    sdp,
    sodp_bounded,
    sodp_linear,
    step_cost,
    turns,
)
from absorber_ros.oracle import feasible_optimum
from absorber_ros.physics.gas import psi


def state_from_truth(cfg: ControllerConfig, tr, dF: float = 0.0) -> GasState:
    return GasState(tr.u, tr.v, tr.a, tr.p1, tr.p2, tr.T1, tr.T2, tr.m1, tr.m2, dF)


@pytest.fixture(scope="module")
def default():
    s = scenario("default")
    cfg = ControllerConfig.from_scenario(s)
    return s, cfg


@pytest.fixture(scope="module")
def closed_run(default):
    s, _ = default
    return open_loop(s, 0.0, n_steps=120)


def test_koc_and_identification_hand_values():
    # Eq. 30 at the default switch point (model.md): v = 4.04 m/s, u = 43.3 mm -> about 175 m/s^2
    assert koc(0.0433, 4.04, 0.090) == pytest.approx(-4.04**2 / (2 * 0.0467), rel=1e-12)
    assert -koc(0.0433, 4.04, 0.090) == pytest.approx(175.0, rel=0.01)
    assert koc(0.0, 5.0, 0.090) == pytest.approx(-138.888, rel=1e-4)  # v0^2/(2 d)
    assert math.isfinite(koc(0.095, 1.0, 0.090))  # past d: bounded divisor, still finite
    # Eq. 38: M a + p2 A2 - p1 A1
    assert identify(5.0, -100.0, 2e5, 5e5, 1e-3, 1.2e-3) == pytest.approx(-500.0 + 600.0 - 200.0)


def test_b_opt_is_the_minimiser_of_the_tracking_integral():
    a_i, a_opt = -40.0, -175.0
    b = gidp_linear_target(a_i, a_opt)
    assert b == pytest.approx((3 * a_opt - a_i) / 2)
    assert b - a_opt == pytest.approx(-0.5 * (a_i - a_opt))  # end discrepancy is minus half the initial one
    s = np.linspace(0.0, 1.0, 20001)
    bs = np.linspace(b - 50, b + 50, 2001)
    cost = [np.trapezoid((a_i * (1 - s) + bb * s - a_opt) ** 2, s) for bb in bs]
    assert bs[int(np.argmin(cost))] == pytest.approx(b, abs=0.06)


def test_quadratic_family_minimises_over_span_s_s2():
    x = GasState(0.02, 4.5, -60.0, 2e5, 4e5, 280.0, 320.0, 5e-6, 1.3e-4, 0.0)
    dt, a_opt = 1e-4, -150.0
    kin = quadratic_kinematics(x, a_opt, dt)
    s = np.linspace(0.0, 1.0, 4001)
    a = np.array([kin(si * dt)[0] for si in s])
    base = np.trapezoid((a - a_opt) ** 2, s)
    e0 = x.a - a_opt
    for dc1, dc2 in ((1, 0), (0, 1), (-1, 1)):  # perturb the coefficients: the integral grows
        pert = a + 0.05 * e0 * (dc1 * s + dc2 * s * s)
        assert np.trapezoid((pert - a_opt) ** 2, s) > base
    assert a[-1] - a_opt == pytest.approx(e0 / 3.0, rel=1e-9)


@pytest.mark.parametrize("a_opt", [-150.0, 30.0])
def test_only_the_quadratic_family_turns_within_the_step(a_opt):
    """`turns`: the quadratic acceleration's extremum lies at 0.6 of the horizon (for either sign of e0); the
    linear and exponential families move monotonically towards a_opt."""
    x = GasState(0.02, 4.5, -60.0, 2e5, 4e5, 280.0, 320.0, 5e-6, 1.3e-4, 0.0)
    h = 1e-4
    kin = quadratic_kinematics(x, a_opt, h)
    assert turns(kin, h)
    s = np.linspace(0.0, 1.0, 1001)
    a = np.array([kin(si * h)[0] for si in s])
    turn = s[int(np.argmin(a) if a_opt < x.a else np.argmax(a))]
    assert turn == pytest.approx(0.6, abs=1e-3)
    assert not turns(kin, 0.5 * turn * h)  # the extremum past a shorter horizon: no turn within it
    for family in (linear_kinematics, exponential_kinematics):
        k = family(x, a_opt, h)
        assert not turns(k, h)
        b = np.array([k(si * h)[0] for si in s])
        assert np.all(np.diff(b) * np.sign(a_opt - x.a) >= 0.0)


@pytest.mark.parametrize("family", [linear_kinematics, quadratic_kinematics, exponential_kinematics])
def test_kinematics_families_integrate_consistently(family):
    x = GasState(0.02, 4.5, -60.0, 2e5, 4e5, 280.0, 320.0, 5e-6, 1.3e-4, 0.0)
    dt = 1e-4
    kin = family(x, -150.0, dt)
    assert kin(0.0)[:3] == pytest.approx((x.a, x.v, x.u))
    h = 1e-8
    for t in (0.2 * dt, 0.7 * dt):
        a, v, u, j = kin(t)
        assert (kin(t + h)[2] - kin(t - h)[2]) / (2 * h) == pytest.approx(v, rel=1e-6)
        assert (kin(t + h)[1] - kin(t - h)[1]) / (2 * h) == pytest.approx(a, rel=1e-5)
        assert (kin(t + h)[0] - kin(t - h)[0]) / (2 * h) == pytest.approx(j, rel=1e-4)


def test_step_model_predicts_the_plant_over_one_step(default, closed_run):
    """The predictive model (Eqs. 39-44) matches the plant's full model over a step (no disturbance)."""
    s, cfg = default
    m = StepModel(cfg)
    for k, area in ((40, 0.0), (80, 0.0), (80, 10e-6)):
        x = state_from_truth(cfg, closed_run[k].truth)
        from absorber_ros.physics import Plant, ValveCommand

        plant = Plant(s)
        nxt = plant.step(closed_run[k].state, ValveCommand.constant(area), np.random.default_rng(0)).truth
        pred = m.integrate(x, lambda _s, area=area: area, cfg.dt, 4)
        assert pred.u == pytest.approx(nxt.u, rel=1e-8)
        assert pred.v == pytest.approx(nxt.v, rel=1e-8)
        assert pred.p2 == pytest.approx(nxt.p2, rel=1e-6)
        assert pred.p1 == pytest.approx(nxt.p1, rel=1e-6)
        assert pred.a == pytest.approx(nxt.a, rel=1e-4)


def idp_independent(cfg: ControllerConfig, x: GasState, tau: float, M: float) -> float:
    """Eq. 53 the long way: solve Eqs. 49-52 with NumPy at tau ± h and difference m2 numerically."""
    A1, A2, k, R = cfg.A1, cfg.A2, cfg.kappa, cfg.R
    Fp = x.p2 * A2 - x.p1 * A1
    E0 = x.p1 * A1 * (cfg.h01 + x.u) + x.p2 * A2 * (cfg.h02 - x.u)

    def solve(t: float) -> tuple[float, float, float, float]:
        v, u = x.v + x.a * t, x.u + x.v * t + 0.5 * x.a * t * t
        V1, V2 = A1 * (cfg.h01 + u), A2 * (cfg.h02 - u)
        rhs_e = E0 + (k - 1) * (0.5 * M * (x.v**2 - v**2) + (M * x.a + Fp) * (u - x.u))
        p1, p2 = np.linalg.solve([[-A1, A2], [V1, V2]], [Fp, rhs_e])
        m2 = x.m2 * (p2 * V2**k / (x.p2 * (A2 * (cfg.h02 - x.u)) ** k)) ** (1 / k)
        return p1, p2, m2, V2

    h = 1e-7
    dm2 = (solve(tau + h)[2] - solve(tau - h)[2]) / (2 * h)
    p1, p2, m2, V2 = solve(tau)
    T2 = p2 * V2 / (m2 * R)
    return -dm2 * math.sqrt(R * T2) / (psi(p1 / p2, cfg.gas) * p2)


def test_idp_area_on_the_ideal_plateau(default):
    """On the feasible optimum's plateau IDP gives the area that holds the force; checked three ways."""
    s, cfg = default
    o = feasible_optimum(s)
    run = open_loop(s, 0.0, n_steps=int(round((s.impact.time + o.switch_time) / cfg.dt)))
    tr = run[-1].truth
    a_c = koc(tr.u, tr.v, cfg.stroke)
    # the switch instant is between samples: take ΔF consistent with a = a_c there (Eq. 38)
    x = state_from_truth(cfg, tr, dF=identify(cfg.mass, a_c, tr.p1, tr.p2, cfg.A1, cfg.A2))._replace(a=a_c)
    assert abs(tr.a - a_c) < 2.0
    model = StepModel(cfg)
    areas = idp(model, x, [0.0, 0.5 * cfg.dt, cfg.dt])
    for tau, a in zip((0.0, 0.5 * cfg.dt, cfg.dt), areas, strict=True):
        assert a == pytest.approx(idp_independent(cfg, x, tau, cfg.mass), rel=1e-5)
    # model.md: the ideal plateau needs up to ~14 mm^2; right after the switch it is ~11-12 mm^2
    assert 9e-6 < areas[0] < 14e-6
    # and with that opening the predictive model holds the acceleration: a stays at a_c over the step
    pred = model.integrate(x, lambda u: areas[0] + (areas[2] - areas[0]) * u, cfg.dt, 4)
    assert pred.a == pytest.approx(a_c, rel=2e-3)


def test_gidp_follows_the_assumed_linear_kinematics(default, closed_run):
    s, cfg = default
    x = state_from_truth(cfg, closed_run[95].truth)
    model = StepModel(cfg)
    a_opt = -150.0  # ask for a bit less deceleration: the valve has to open
    kin = linear_kinematics(x, a_opt, cfg.dt)
    taus = [j * cfg.dt / 8 for j in range(9)]
    areas = inverse_dynamics(model, x, kin, taus)
    assert all(a > 0 for a in areas)
    pred = model.integrate(x, lambda u: float(np.interp(u, np.linspace(0, 1, 9), areas)), cfg.dt, 8)
    assert pred.a == pytest.approx(kin(cfg.dt)[0], rel=5e-3)
    assert pred.a == pytest.approx(gidp_linear_target(x.a, a_opt), rel=5e-3)


def test_sdp_finds_the_crossing(default, closed_run):
    s, cfg = default
    model = StepModel(cfg)
    x = state_from_truth(cfg, closed_run[60].truth)
    a_end = closed_run[61].truth.a  # the plant's closed-valve acceleration one step later
    target = 0.5 * (x.a + a_end)  # nearly linear over a step: crossed near the middle
    r = sdp(model, x, target, cfg.dt, 4)
    assert r.reached and r.area == cfg.area_min
    assert r.s == pytest.approx(0.5, abs=0.02)
    assert r.state.a == pytest.approx(target, abs=0.01)
    far = sdp(model, x, x.a - 500.0, cfg.dt, 4)
    assert not far.reached and far.s == 1.0
    opened = sdp(model, x, x.a + 1.0, cfg.dt, 4)  # too much deceleration: the valve opens fully
    assert opened.area == cfg.area_max and opened.reached


def test_sodp_minimum_where_the_derivative_vanishes(default, closed_run):
    s, cfg = default
    model = StepModel(cfg)
    x = state_from_truth(cfg, closed_run[95].truth)
    a_opt = x.a + 0.5  # slightly less deceleration: an interior opening (~15 mm^2)
    guess = idp(model, x, (0.0,))[0]
    av = sodp_bounded(model, x, a_opt, cfg.dt, guess, xatol=1e-12)
    assert cfg.area_min < av < cfg.area_max
    h = 1e-9
    c0 = step_cost(model, x, av, a_opt, cfg.dt)
    cp, cm = step_cost(model, x, av + h, a_opt, cfg.dt), step_cost(model, x, av - h, a_opt, cfg.dt)
    slope_scale = abs(step_cost(model, x, av + 1e-6, a_opt, cfg.dt) - c0) / 1e-6
    assert abs(cp - cm) / (2 * h) < 1e-3 * slope_scale
    assert cp > c0 and cm > c0
    # the closed-form linearised variant (Eqs. 57-58) lands close to it
    assert sodp_linear(model, x, a_opt, cfg.dt) == pytest.approx(av, rel=0.05)


def test_receding_horizon_of_the_linear_law():
    """Reaching b_opt after H steps: the end-of-step discrepancy is e0 (1 - 1.5/H); H = 1.5 is dead-beat."""
    x = GasState(0.02, 4.5, -60.0, 2e5, 4e5, 280.0, 320.0, 5e-6, 1.3e-4, 0.0)
    dt, a_opt = 1e-4, -150.0
    e0 = x.a - a_opt
    for H in (1.0, 1.5, 2.0, 3.0):
        kin = linear_kinematics(x, a_opt, H * dt)
        assert kin(dt)[0] - a_opt == pytest.approx(e0 * (1.0 - 1.5 / H), abs=1e-9)
