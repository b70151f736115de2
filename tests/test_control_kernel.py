"""The controller's compiled kernel (`control/_kernel`) against the Python blocks it stands for.

The model's arithmetic is held by analytic properties (order of convergence, conservation) and the golden
runs; both copies (numba and plain Python) agree to the bit, and the bounded minimiser follows SciPy's.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import copy_of, model_with, scenario
from scipy.optimize import minimize_scalar

from absorber_ros.control import _kernel as py
from absorber_ros.control import actuator, blocks, controller_names, estimation, make_controller
from absorber_ros.control import kernel as kmod
from absorber_ros.control.actuator import Actuator
from absorber_ros.control.blocks import StepModel, sdp, sodp_bounded, step_cost
from absorber_ros.physics import Plant, ValveCommand
from absorber_ros.sim import run_loop

COPIES = ["python", "numba"]


@pytest.mark.parametrize("copy", COPIES)
def test_the_step_models_rk4_converges_and_a_closed_valve_keeps_the_gas(states, copy: str) -> None:
    """`StepModel.integrate` (`_kernel.integrate_k`: RK4 on Eqs. 39-44) is fourth order: doubling the sub-steps
    shrinks the error against a fine integration about 16 times; a closed valve moves no gas (m2 exact),
    and both copies agree to the bit."""
    cfg, xs = states
    m = model_with(cfg, copy)
    other = model_with(cfg, "python" if copy == "numba" else "numba")
    closed = ValveCommand.constant(0.0).at
    for x in xs:
        y = m.integrate(x, closed, cfg.dt, 2)
        assert y.m2 == x.m2 and math.isclose(y.m1, x.m1, rel_tol=1e-12)  # m1 = (m1 + m2) - m2
        area = ValveCommand((2e-6, 9e-6, 4e-6)).at
        fine = m.integrate(x, area, 4 * cfg.dt, 256)
        e1, e2 = (abs(m.integrate(x, area, 4 * cfg.dt, n).v - fine.v) for n in (2, 4))
        if e1 > 1e-12 * abs(x.v):
            assert 8.0 < e1 / e2 < 32.0, (e1, e2)
        assert m.integrate(x, area, cfg.dt, 2) == other.integrate(x, area, cfg.dt, 2)
    # a profile of ints: the compiled copy cannot type the mixed tuple and retries with floats
    x = xs[2]
    assert m.integrate(x, ValveCommand((0, 1e-5)).at, cfg.dt, 2) == m.integrate(x, ValveCommand((0.0, 1e-5)).at,
                                                                                 cfg.dt, 2)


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
                xf, nfev = K.fminbound_k(m.C, m.M, x[:], a_opt, cfg.dt, 4, lo, hi, xatol, 500)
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
    """After `warm_up` (derived from the registry: one strategy per class and kernel correction), closed loops of
    every registered strategy with kernel work, on the scenarios warmed and on others (disturbances), with the
    spans and step by step, compile nothing new but the spans' own entry (a ROS controller in realtime mode, which
    takes no span, does not stall on its first moving steps)."""
    from absorber_ros.impact_run import run_closed_loop

    K = copy_of("numba")
    picked = kmod.warm_strategies()
    assert {"two_stage", "constant_valve", "assumed_kinematics", "aia"} == set(picked.values())
    assert kmod.warm_up() >= 0.0
    before = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
    names = [n for n in controller_names() if getattr(make_controller(n, scenario("default")), "kernel_work",
                                                      lambda: False)()]
    assert len(names) >= 8
    scens = ("default", "noisy", "realistic", "elastic", "viscous")
    for scen in scens:  # step by step, as a ROS controller runs: nothing new at all
        s = scenario(scen)
        for name in names:
            ctrl = make_controller(name, s)
            ctrl.reset()
            run_closed_loop(s, ctrl.step, timed=False)
    after = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
    assert after == before, {n: getattr(K, n).signatures[before[n]:] for n in after if after[n] != before[n]}
    for scen in scens:  # the in-process spans: `ipc_span_k`, and (numba's cache cold) what it calls, typed in it
        s = scenario(scen)
        for name in names:
            run_loop(s, make_controller(name, s), timed=False)
            ctrl = make_controller(name, s)
            ctrl.reset()
            run_closed_loop(s, ctrl.step, timed=False, controller=ctrl)
    after = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
    new = {n for n in after if after[n] != before[n]}
    assert new <= {"ipc_span_k", *_called_by(py.ipc_span_k)}, new


def _called_by(fn: object) -> set[str]:
    """The kernel functions `fn`'s source calls, directly or through one another."""
    import ast
    import inspect
    import textwrap

    seen: set[str] = set()
    todo = [fn]
    while todo:
        tree = ast.parse(textwrap.dedent(inspect.getsource(todo.pop())))  # type: ignore[arg-type]
        for n in ast.walk(tree):
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id not in seen:
                seen.add(n.func.id)
                f = getattr(py, n.func.id, None)
                if inspect.isfunction(f) and f.__module__ == py.__name__:
                    todo.append(f)
    return seen


NODE_WARM = """
import sys
from absorber_ros.control import kernel as kmod, make_controller
from absorber_ros.impact_run import run_closed_loop
from absorber_ros.scenario_file import load_scenario
s, name = load_scenario(sys.argv[1]), sys.argv[2]
K = kmod._load_jit()
kmod.warm_up((s, name))
before = {n: len(getattr(K, n).signatures) for n in kmod._FUNCS}
ctrl = make_controller(name, s)
ctrl.reset()
run_closed_loop(s, ctrl.step, timed=False, controller=ctrl)
print(sorted(n for n in kmod._FUNCS if len(getattr(K, n).signatures) != before[n]), sum(before.values()))
"""


@pytest.mark.parametrize(("scen", "name"), [("realistic", "two_stage"), ("noisy", "assumed_kinematics")])
def test_a_nodes_warm_up_builds_what_its_own_run_calls(scen: str, name: str) -> None:
    """`warm_up((scenario, strategy))`, a controller node's: in a fresh process, the node's own strategy on its own
    scenario, step by step as the node runs it, then compiles nothing new (and the warm-up loaded some)."""
    import subprocess
    import sys

    if kmod._load_jit() is None:
        pytest.skip("numba not available")
    r = subprocess.run([sys.executable, "-c", NODE_WARM, scen, name], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    new, loaded = r.stdout.split("] ")
    assert new == "[" and int(loaded) > 5, r.stdout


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
