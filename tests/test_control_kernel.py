"""The controller's compiled kernel (`control/_kernel`) against the Python blocks it stands for.

Both copies (numba and plain Python) must give the numbers of `StepModel`'s own methods, of
SciPy's bounded minimiser and of `Actuator.window`'s general path, to the last bit.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import copy_of, model_with, scenario
from scipy.optimize import minimize_scalar

from absorber_ros.control import _kernel as py
from absorber_ros.control import actuator, blocks, estimation, make_controller
from absorber_ros.control import kernel as kmod
from absorber_ros.control.actuator import Actuator
from absorber_ros.control.blocks import GasState, Samples, StepModel, sdp, sodp_bounded, step_cost
from absorber_ros.physics import Plant, ValveCommand
from absorber_ros.sim import run_loop

COPIES = ["python", "numba"]


def rk4_by_methods(m: StepModel, x: GasState, area, duration: float, n: int) -> GasState:  # type: ignore[no-untyped-def]
    """`StepModel.integrate` as it was before the kernel: begin, rk4 steps, state (the Python methods)."""
    m.begin(x)
    u, v, m2 = x.u, x.v, x.m2
    h = duration / n
    for j in range(n):
        s0, s1 = j / n, (j + 1) / n
        u, v, m2 = m.rk4(u, v, m2, h, area(s0), area(0.5 * (s0 + s1)), area(s1))
    return m.state(u, v, m2)


@pytest.mark.parametrize("copy", COPIES)
def test_integrate_is_the_step_models_rk4_bit_for_bit(states, copy: str) -> None:
    cfg, xs = states
    m = model_with(cfg, copy)
    ref = StepModel(cfg)
    cmd = ValveCommand((2e-6, 9e-6, 4e-6))
    smp = Samples((3e-6, 5e-6, 8e-6, 6e-6, 7e-6))
    for x in xs:
        for area, n in ((cmd.at, 2), (smp.at, 1), (smp.at, 3), (lambda s: 1e-6 + 4e-6 * s * s, 4),
                        (ValveCommand.constant(6e-6).at, 2)):
            assert m.integrate(x, area, cfg.dt, n) == rk4_by_methods(ref, x, area, cfg.dt, n)
    # a profile of ints: the compiled copy cannot type the mixed tuple and retries with floats
    x = xs[2]
    assert m.integrate(x, ValveCommand((0, 1e-5)).at, cfg.dt, 2) == m.integrate(x, ValveCommand((0.0, 1e-5)).at,
                                                                                 cfg.dt, 2)


@pytest.mark.parametrize("copy", COPIES)
def test_sdp_and_step_cost_are_the_step_models_bit_for_bit(states, copy: str) -> None:
    cfg, xs = states
    m = model_with(cfg, copy)
    ref = StepModel(cfg)
    for x in xs:
        for target in (x.a - 30.0, x.a + 5.0, x.a - 500.0):
            r = sdp(m, x, target, cfg.dt, 4)
            area = blocks.extreme_area(cfg, x.a, target)  # the same crossing, found with the methods
            ref.begin(x)
            e_prev, u, v, m2, h = x.a - target, x.u, x.v, x.m2, cfg.dt / 4
            want = (False, 1.0)
            for j in range(4):
                u1, v1, m21 = ref.rk4(u, v, m2, h, area, area, area)
                e = ref.accel(u1, v1, m21) - target
                if (e > 0.0) != (e_prev > 0.0) or e == 0.0:
                    f = e_prev / (e_prev - e)
                    want = (True, (j + f) / 4)
                    u, v, m2 = ref.rk4(u, v, m2, f * h, area, area, area)
                    break
                u, v, m2, e_prev = u1, v1, m21, e
            assert (r.reached, r.s) == want
            assert r.state == ref.state(u, v, m2)
        ref.begin(x)
        u, v, m2 = x.u, x.v, x.m2
        e = x.a + 175.0
        acc = e * e
        for j in range(4):
            u, v, m2 = ref.rk4(u, v, m2, cfg.dt / 4, 5e-6, 5e-6, 5e-6)
            e = ref.accel(u, v, m2) + 175.0
            acc += (e * e) * (1.0 if j == 3 else (4.0 if j % 2 == 0 else 2.0))
        assert step_cost(m, x, 5e-6, -175.0, cfg.dt) == acc * (cfg.dt / 4) / 3.0


def sdp_by_methods(m: StepModel, x: GasState, target: float, dt: float, n: int, area_fn):  # type: ignore[no-untyped-def]
    """`blocks.sdp` with an opening function, as it was before the kernel (the Python methods)."""
    m.begin(x)
    e_prev = x.a - target
    u, v, m2 = x.u, x.v, x.m2
    h = dt / n
    for j in range(n):
        s0 = j / n
        u1, v1, m21 = m.rk4(u, v, m2, h, area_fn(s0), area_fn(s0 + 0.5 / n), area_fn(s0 + 1.0 / n))
        e = m.accel(u1, v1, m21) - target
        if (e > 0.0) != (e_prev > 0.0) or e == 0.0:
            f = e_prev / (e_prev - e)
            uc, vc, m2c = m.rk4(u, v, m2, f * h, area_fn(s0), area_fn(s0 + 0.5 * f / n), area_fn(s0 + f / n))
            return True, (j + f) / n, m.state(uc, vc, m2c)
        u, v, m2, e_prev = u1, v1, m21, e
    return False, 1.0, m.state(u, v, m2)


@pytest.mark.parametrize("copy", COPIES)
def test_sdp_through_the_actuator_is_the_step_models_bit_for_bit(states, copy: str) -> None:
    """`sdp` with the opening moving towards the extreme (two_stage on a lagging valve)."""
    cfg, xs = states
    m = model_with(cfg, copy)
    ref = StepModel(cfg)
    act = Actuator(scenario("realistic").valve.actuator, cfg.dt, cfg.area_min, cfg.area_max)
    for x in xs:
        for target, a0 in ((x.a - 30.0, 12e-6), (x.a + 5.0, 3e-6), (x.a - 500.0, 0.0)):
            ext = blocks.extreme_area(cfg, x.a, target)

            def toward(s: float, a0: float = a0, ext: float = ext) -> float:
                return act.toward(a0, ext, s * cfg.dt)

            r = sdp(m, x, target, cfg.dt, 4, toward)
            assert (r.reached, r.s, r.state) == sdp_by_methods(ref, x, target, cfg.dt, 4, toward)
    ints = sdp(m, xs[1], xs[1].a - 30.0, cfg.dt, 4, lambda s: 0 if s < 0.5 else 1e-5)  # ints: retried as floats
    assert ints.state == sdp(m, xs[1], xs[1].a - 30.0, cfg.dt, 4, lambda s: 0.0 if s < 0.5 else 1e-5).state


@pytest.mark.parametrize("copy", COPIES)
def test_bounded_sodp_is_scipys_bounded_brent_step_for_step(states, copy: str) -> None:
    """`fminbound_k` replays `minimize_scalar(method="bounded")`: the same minimiser and evaluation count."""
    cfg, xs = states
    m = model_with(cfg, copy)
    K = m.K
    for x in xs:
        for a_opt in (-150.0, -175.0, -220.0):
            for lo, hi, xatol in ((0.0, cfg.area_max, 1e-9), (2e-6, 6e-6, 1e-9), (0.0, cfg.area_max, 1e-12)):
                r = minimize_scalar(lambda a, x=x, a_opt=a_opt: step_cost(m, x, a, a_opt, cfg.dt), bounds=(lo, hi),
                                    method="bounded", options={"xatol": xatol})
                xf, nfev = K.fminbound_k(m.C, m.M, x.u, x.v, x.a, x.p1, x.p2, x.m1, x.m2, x.dF, a_opt, cfg.dt, 4,
                                         lo, hi, xatol, 500)
                assert (xf, nfev) == (float(r.x), r.nfev)
        g = blocks.idp(m, x, (0.0,))[0]
        assert math.isfinite(sodp_bounded(m, x, -175.0, cfg.dt, g))
    with pytest.raises(ValueError, match="valve bounds"):
        sodp_bounded(StepModel(dataclasses.replace(cfg, area_max=math.inf)), xs[0], -175.0, cfg.dt)


@pytest.mark.parametrize("copy", COPIES)
@pytest.mark.parametrize("model,dead,n_sub", [("lag", 0, 2), ("lag", 2, 2), ("lag", 1, 3), ("lag", 2, 1),
                                              ("rate", 2, 2), ("rate", 0, 3)])
def test_wholestep_window_is_the_general_window(copy: str, model: str, dead: int, n_sub: int) -> None:
    """`step_window` (kernel for a lag, cached) gives the general path's openings under random commands."""
    s = scenario("default", **{"valve.actuator.model": model, "valve.actuator.time_constant": 4e-4,
                               "valve.actuator.rate_limit": 0.02, "valve.actuator.dead_time": dead * 1e-4})
    act = Actuator(s.valve.actuator, 1e-4, 0.0, 20e-6, n_sub)
    act._K = copy_of(copy)
    rng = np.random.default_rng(7)
    assert act.whole_windows
    for k in range(40):
        act.push(k, ValveCommand(tuple(float(a) for a in rng.uniform(-2e-6, 22e-6, size=int(rng.integers(1, 4)))), k))
        for j in range(dead + 1):  # the dead-time prediction's windows, then advance's (served from the cache)
            area = float(rng.uniform(0.0, 20e-6)) if j else act.area
            assert act.window(area, k + j) == act.window(area, k + j, 0.0, 1.0, n_sub)
        w = act.advance(k)
        assert w == act.window(w[0], k, 0.0, 1.0, n_sub)


def test_window_cache_follows_a_command_sent_again() -> None:
    """A push out of step order (a command re-sent for a step) drops the cached windows that read the old one."""
    s = scenario("default", **{"valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4,
                               "valve.actuator.dead_time": 2e-4})
    act = Actuator(s.valve.actuator, 1e-4, 0.0, 20e-6, 2)
    act.push(5, ValveCommand.constant(10e-6))
    old = act.window(4e-6, 7)
    act.push(5, ValveCommand.constant(2e-6))
    fresh = Actuator(s.valve.actuator, 1e-4, 0.0, 20e-6, 2)
    fresh.push(5, ValveCommand.constant(2e-6))
    assert act.window(4e-6, 7) == fresh.window(4e-6, 7) != old


def test_lag_window_with_three_substeps_matches_the_plant() -> None:
    s = scenario("default", **{"valve.actuator.model": "lag", "valve.actuator.time_constant": 3e-4,
                               "valve.actuator.dead_time": 2e-4, "control.substeps": 3})
    plant = Plant(s)
    rng = np.random.default_rng(5)
    act = Actuator(s.valve.actuator, s.control.step, s.valve.area_min, s.valve.area_max, s.control.substeps)
    res = plant.initial(rng)
    while not res.state.impacted:
        act.push(res.state.step, ValveCommand.constant(0.0))
        act.advance(res.state.step)
        res = plant.step(res.state, ValveCommand.constant(0.0), rng)
    for _ in range(40):
        k = res.state.step
        cmd = ValveCommand(tuple(float(x) for x in rng.uniform(-2e-6, 22e-6, size=int(rng.integers(1, 4)))), k)
        act.push(k, cmd)
        w = act.advance(k)
        res = plant.step(res.state, cmd, rng)
        assert abs(w[-1] - res.truth.area) < 1e-15 * 20e-6 + 1e-18


def step_outputs(name: str, scen: str) -> list[tuple]:
    s = scenario(scen)
    ctrl = make_controller(name, s)
    out: list[tuple] = []
    step = ctrl.step

    def record(sample):  # type: ignore[no-untyped-def]
        r = step(sample)
        out.append((r.command.profile, r.stage, r.a_opt, r.dF, r.a_pred, r.fault, r.A_act_pred, r.M_eq))
        return r

    ctrl.step = record  # type: ignore[method-assign]
    run_loop(s, ctrl, timed=False)
    return out


@pytest.mark.parametrize("name,scen", [("assumed_kinematics", "realistic"), ("two_stage", "realistic"),
                                       ("constant_valve_bounded", "noisy"), ("assumed_kinematics", "default")])
def test_compiled_and_python_copies_run_the_same_closed_loop(monkeypatch, name: str, scen: str) -> None:
    """Every step's command and signals, with the compiled kernel and with the plain-Python copy: equal
    to the last bit (NaN for NaN)."""
    copy_of("numba")
    jit = step_outputs(name, scen)
    for mod in (blocks, estimation, actuator):
        monkeypatch.setattr(mod, "kernel", lambda: py)
    plain = step_outputs(name, scen)
    assert len(jit) == len(plain) > 100
    assert repr(jit) == repr(plain)


def test_warm_up_builds_what_the_strategies_call() -> None:
    """After `warm_up`, closed loops of every IPC strategy on default, noisy and realistic compile nothing
    new (a ROS controller in realtime mode does not stall on its first moving steps)."""
    K = copy_of("numba")
    assert kmod.warm_up() >= 0.0 and kmod.warm_up(py) >= 0.0
    before = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
    for scen in ("default", "noisy", "realistic"):
        s = scenario(scen)
        for name in ("assumed_kinematics", "two_stage", "constant_valve", "constant_valve_bounded",
                     "assumed_kinematics_exponential", "aia"):
            run_loop(s, make_controller(name, s), timed=False)
    after = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
    assert after == before, {n: getattr(K, n).signatures[before[n]:] for n in after if after[n] != before[n]}


@pytest.mark.parametrize("copy", COPIES)
def test_a_non_physical_state_raises_in_both_copies(states, copy: str) -> None:
    """A negative chamber-2 density (m2 < 0): the same ValueError from both copies, not a complex power (Python)
    or a NaN (compiled); the controller frame turns it into the safe opening."""
    cfg, xs = states
    m = model_with(cfg, copy)
    bad = xs[3]._replace(m2=-1e-6)
    with pytest.raises(ValueError, match="negative gas density"):
        m.integrate(bad, ValveCommand.constant(5e-6).at, cfg.dt, 2)
    with pytest.raises(ValueError, match="negative gas density"):
        sdp(m, bad, bad.a - 30.0, cfg.dt, 4)


def test_a_controller_deep_copies_and_pickles_with_its_kernel() -> None:
    """The kernel module is not carried by a copy but looked up again: a copied controller runs on."""
    import copy
    import pickle

    s = scenario("realistic")
    ctrl = make_controller("assumed_kinematics", s)
    run_loop(s, ctrl, timed=False)
    twin = copy.deepcopy(ctrl)
    again = pickle.loads(pickle.dumps(ctrl))
    assert twin.model.K is ctrl.model.K and again.est._K is ctrl.est._K and again.act._K is ctrl.act._K
    a, _ = run_loop(s, twin, timed=False)
    b, _ = run_loop(s, ctrl, timed=False)
    assert np.array_equal(a.columns["cmd_end"], b.columns["cmd_end"], equal_nan=True)


@pytest.mark.parametrize("copy", COPIES)
def test_polynomial_inverse_dynamics_is_the_generic_loop_bit_for_bit(states, copy: str) -> None:
    """IDP/GIDP for polynomial kinematics in the kernel (3 instants as a tuple, others over an array) equals
    `inverse_dynamics`' own loop over the same kinematics given as a plain function."""
    cfg, xs = states
    m = model_with(cfg, copy)
    for x in xs:
        for kin in (blocks.linear_kinematics(x, -175.0, 5e-4), blocks.quadratic_kinematics(x, -175.0, 1e-4),
                    blocks.polynomial_kinematics(x, 0.0)):
            def plain(t: float, kin=kin):  # type: ignore[no-untyped-def]
                return kin(t)

            for taus in ((0.0, 5e-5, 1e-4), (0.0,), tuple(np.linspace(0.0, 1e-4, 11)), [0.0, 3e-5, 1e-4]):
                got = blocks.inverse_dynamics(m, x, kin, taus)
                want = blocks.inverse_dynamics(m, x, plain, taus)
                np.testing.assert_array_equal(np.array(got, dtype=float), np.array(want, dtype=float))
