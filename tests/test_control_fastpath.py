"""The controllers' hot-path shortcuts against the general path they stand for, bit for bit.

- the one-call step (`IPCController._fast_step`, `_kernel.ipc_step_k`: estimate and plan in one kernel call)
  against the general path (`StateEstimator.update`, `IPCController._plan`), which call the same kernel
  corrections (`_kernel.correct_k`): the glue around them (the stop, rearming, garbage, a state that is not
  physical, numerics that raise) is what is compared;
- AIA's schedule (`_kernel.aia_schedule_k`) against its step-by-step loop through `inverse_dynamics`, the
  one-instant IDP against the array loop, the exponential kinematics' GIDP loop against the generic one;
- the unchecked constructors of the per-step objects (`base.step_command`, `base.valve_command`)
  against the dataclasses' own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_same_trace, model_with, scenario

from absorber_ros.control import _kernel as py
from absorber_ros.control import blocks, make_controller
from absorber_ros.control import kernel as kmod
from absorber_ros.control.base import ControllerConfig, StepCommand, step_command, valve_command
from absorber_ros.control.blocks import (
    GasState,
    StepModel,
    exponential_kinematics,
    inverse_dynamics,
    inverse_dynamics_poly,
    koc,
    polynomial_kinematics,
)
from absorber_ros.control.estimation import StateEstimator
from absorber_ros.errors import CommandError
from absorber_ros.physics import ValveCommand
from absorber_ros.sim import run_loop


def recorded(scen: str, overrides: dict, name: str) -> tuple[ControllerConfig, list]:
    """The samples a closed loop of `name` saw and the actual command its estimator was told after each."""
    s = scenario(scen, **overrides)
    ctrl = make_controller(name, s)
    seq = []
    inner = ctrl.step

    def record(sample):  # type: ignore[no-untyped-def]
        out = inner(sample)
        seq.append((sample, ctrl.est.cmds[-1]))
        return out

    ctrl.step = record  # type: ignore[method-assign]
    run_loop(s, ctrl, timed=False)
    return ControllerConfig.from_scenario(s), seq


def trail(est: StateEstimator) -> tuple:
    return (est.u, est.v, est.F, est.D, tuple(est.P), est.m2_track, est.Fp_prev, est.M, est.v_onset, est.phase,
            est.notes, est.valve_closed_so_far)


def test_unchecked_constructors_build_the_same_objects() -> None:
    cmd = ValveCommand((1e-6, 2e-6, 3e-6), 7)
    fast = valve_command((1e-6, 2e-6, 3e-6), 7)
    assert type(fast) is ValveCommand and fast == cmd and repr(fast) == repr(cmd) and hash(fast) == hash(cmd)
    kw = dict(command=cmd, stage="gidp", a_opt=-170.0, dF=12.0, a_pred=-171.0, compute_s=1e-5, fault="",
              A_act_pred=2e-6, M_eq=5.0, notes=("a note",))
    sc = step_command(command=cmd, stage="gidp", a_opt=-170.0, dF=12.0, a_pred=-171.0, compute_s=1e-5, fault="",
                      A_act_pred=2e-6, M_eq=5.0, notes=("a note",))
    assert type(sc) is StepCommand and sc == StepCommand(**kw) and repr(sc) == repr(StepCommand(**kw))
    assert hash(sc) == hash(StepCommand(**kw))


@pytest.mark.parametrize("bad", [(), (1e-6, math.nan), (math.inf,), (1e-6, -math.inf, math.inf)])
def test_valve_command_still_refuses_what_the_dataclass_refuses(bad: tuple) -> None:
    with pytest.raises(CommandError):
        valve_command(bad, 3)


def aia_schedule_by_loop(m: StepModel, xc: GasState, t_sw: float, T: float, grid: tuple[float, ...],
                         lo: float, hi: float) -> list[tuple[float, ...]]:
    """`AIA._plan`'s schedule as it was before the kernel: a step at a time through `inverse_dynamics`."""
    dt = m.cfg.dt
    kin = polynomial_kinematics(xc, 0.0)
    sched = []
    for k in range(int(math.ceil((t_sw + T) / dt))):
        ts = [(k + s) * dt for s in grid]
        taus = [min(max(t - t_sw, 0.0), T) for t in ts]
        areas = inverse_dynamics(m, xc, kin, taus)
        sched.append(tuple(lo if (t < t_sw or not (a >= lo)) else min(a, hi) for t, a in zip(ts, areas, strict=True)))
    return sched


@pytest.mark.parametrize("copy", ["python", "numba"])
def test_aia_schedule_in_the_kernel_is_the_step_by_step_loop(states, copy: str) -> None:
    cfg, xs = states
    m = model_with(cfg, copy)
    grid = (0.0, 0.25, 0.5, 0.75, 1.0)
    lo, hi = cfg.area_min, cfg.area_max
    for x in xs:
        a_c = koc(x.u, x.v, cfg.stroke)
        xc = x._replace(a=a_c)
        T = x.v / -a_c
        for t_sw in (0.0, 3.3e-4, 2e-3):
            out = np.empty((int(math.ceil((t_sw + T) / cfg.dt)), len(grid)))
            m.K.aia_schedule_k(m.C, m.M, xc[:], polynomial_kinematics(xc, 0.0).poly, t_sw, T, cfg.dt, grid, lo, hi,
                               out)
            got = [tuple(r) for r in out.tolist()]
            assert len(got) > 5 and repr(got) == repr(aia_schedule_by_loop(m, xc, t_sw, T, grid, lo, hi))


@pytest.mark.parametrize("copy", ["python", "numba"])
def test_one_instant_idp_is_the_array_loop(states, copy: str) -> None:
    cfg, xs = states
    m = model_with(cfg, copy)
    for x in xs:
        for tau in (0.0, 3e-5, 1e-4):
            poly = (x.a, -2e5, 0.0, x.v, x.u)
            one = inverse_dynamics_poly(m, x, poly, (tau,))
            two = inverse_dynamics_poly(m, x, poly, (tau, tau))
            assert repr(one) == repr(two[:1])


@pytest.mark.parametrize("copy", ["python", "numba"])
def test_exponential_inverse_dynamics_in_the_kernel_is_the_generic_loop(states, copy: str) -> None:
    """GIDP on the exponential kinematics in one kernel loop equals `inverse_dynamics`' own loop over the
    same kinematics given as a plain function (the compiled exp and Python's alike)."""
    cfg, xs = states
    m = model_with(cfg, copy)
    for x in xs:
        kin = exponential_kinematics(x, -175.0, cfg.dt)

        def plain(t: float, kin=kin):  # type: ignore[no-untyped-def]
            return kin(t)

        for taus in ((0.0, 2.5e-5, 5e-5, 7.5e-5, 1e-4), (0.0,), [3e-5, 1e-4]):
            assert repr(inverse_dynamics(m, x, kin, taus)) == repr(inverse_dynamics(m, x, plain, taus))


@pytest.mark.parametrize("copy", ["python", "numba"])
def test_five_instant_idp_is_the_generic_loop(states, copy: str) -> None:
    """The curved families' five instants as a tuple (`inverse_dynamics5_k`) equal `inverse_dynamics`' own loop."""
    cfg, xs = states
    m = model_with(cfg, copy)
    taus = (0.0, 2.5e-5, 5e-5, 7.5e-5, 1e-4)
    for x in xs:
        for kin in (blocks.quadratic_kinematics(x, -175.0, 1e-4), polynomial_kinematics(x, 0.0)):
            def plain(t: float, kin=kin):  # type: ignore[no-untyped-def]
                return kin(t)

            assert repr(inverse_dynamics(m, x, kin, taus)) == repr(inverse_dynamics(m, x, plain, taus))


def test_an_estimator_pickled_under_one_copy_runs_under_the_other(monkeypatch) -> None:
    """`E` and `S` follow the kernel copy found where the estimator is unpickled (the records' plain objects for the
    Python copy, float arrays for the compiled one), and the state carries over."""
    import pickle

    if kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    cfg, seq = recorded("default", {}, "assumed_kinematics")
    est = StateEstimator(cfg)
    for sample, cmd in seq[:40]:
        est.update(sample)
        est.commanded(cmd)
    blob = pickle.dumps(est)
    monkeypatch.setattr(kmod, "kernel", lambda: py)  # what `KernelUser.__setstate__` looks up
    plain = pickle.loads(blob)
    assert plain._K is py and type(plain.E) is py.ESTIMATOR.plain and type(plain.S) is py.FILTER.plain
    assert repr(trail(plain)) == repr(trail(est))
    monkeypatch.undo()
    again = pickle.loads(pickle.dumps(plain))
    assert isinstance(again.S, np.ndarray) and repr(trail(again)) == repr(trail(est))
    for sample, cmd in seq[40:]:
        assert repr(again.update(sample)) == repr(est.update(sample))
        again.commanded(cmd)
        est.commanded(cmd)


FAST = ["two_stage", "constant_valve", "constant_valve_alt", "constant_valve_bounded", "assumed_kinematics",
        "assumed_kinematics_quadratic", "assumed_kinematics_exponential"]
"""The strategies with a one-call step (`IPCController._fast_step`)."""
FAST_CASES = {
    "default": ("default", {}),
    "light and fast": ("default", {"impact.mass": 2.5, "impact.velocity": 6.0}),
    "heavy and slow": ("default", {"impact.mass": 7.5, "impact.velocity": 3.0}),
    "elastic": ("elastic", {}),
    "viscous": ("viscous", {}),
    "second impact after the stop (rearm)": ("default", {"impact.second.time": 0.034, "impact.second.mass": 0.0,
                                                          "impact.second.velocity": 3.0}),
    "no displacement sensor": ("default", {"sensors.displacement.enabled": False}),
    "leakage": ("default", {"leakage.area_between": 0.2e-6, "leakage.area_atmosphere": 0.05e-6}),
}
GARBAGE = {3: {"u": 0.5}, 5: {"p1": math.nan}, 9: {"p2": 1.0}, 13: {"u": math.nan}, 17: {"a": math.inf}, 21: None,
           25: {"p2": 2.0e8}, 29: {"u": 0.5}, 33: {"u": 1.0}}
"""Samples after the onset, by step from it, changed before the controller sees them (None: the sample is lost,
the controller does not see it and the last command holds), within the refinement of v0 (`REFINE_STEPS`) and
after it. u = 0.5 m is believed and gives a state that is not physical; 1 m is refused as garbage."""
RAISES_AT = 40
"""Step from the onset at which `fast_run(raises=True)` makes the one-call step report that the strategy's
numerics raised (after estimating), as `_kernel.NEGATIVE_DENSITY` would."""


def fast_run(s, name: str, fast: bool, garbage: bool, raises: bool = False) -> tuple:
    """One closed loop of `name` with its one-call step on or off: every StepCommand (wall time aside), the trace,
    the summary's numbers, the controller's and its estimator's state after it, how many steps took the one-call
    step, and how often a stop was followed by control again."""
    from dataclasses import replace

    from absorber_ros.impact_run import run_closed_loop

    ctrl = make_controller(name, s)
    if not fast:
        ctrl._fast = False
    taken = [0]
    rearmed = [0, False]
    inner_fast = ctrl._fast_step

    def counted(sample):  # type: ignore[no-untyped-def]
        if raises and ctrl._fast and onset[0] is not None and sample.step - onset[0] == RAISES_AT:
            name = "ipc_step_k"
            fn = getattr(ctrl.model.K, name)

            def raised(*args):  # type: ignore[no-untyped-def]
                r = fn(*args)
                return r[0], math.nan, 0, -1

            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(ctrl.model.K, name, raised)
                plan = inner_fast(sample)
        else:
            plan = inner_fast(sample)
        taken[0] += plan is not None
        return plan

    ctrl._fast_step = counted  # type: ignore[method-assign]
    out: list = []
    onset = [None]
    last = [None]

    def step(sample):  # type: ignore[no-untyped-def]
        est = ctrl.est
        if onset[0] is None and est.phase == "moving":
            onset[0] = sample.step
        j = sample.step - onset[0] if onset[0] is not None else -1
        if garbage and j in GARBAGE:
            change = GARBAGE[j]
            if change is None and last[0] is not None:
                return last[0]
            if change is not None:
                sample = replace(sample, **change)
        r = ctrl.step(sample)
        out.append(repr(replace(r, compute_s=0.0)))
        last[0] = r
        rearmed[0] += rearmed[1] and not ctrl.stopped
        rearmed[1] = ctrl.stopped
        return r

    ctrl.reset()
    run = run_closed_loop(s, step, timed=False)
    trace, summary = run.finish(name)
    numbers = {k: v for k, v in summary.to_dict().items() if k != "controller_step_us"}
    state = (ctrl.stopped, ctrl.a_freeze, ctrl.x_last, ctrl._area0, ctrl._last_area, ctrl._area_prev)
    return out, trace, repr(numbers), repr(state), repr(trail(ctrl.est)), ctrl.est.last, taken[0], rearmed[0]


@pytest.mark.parametrize("garbage", [False, True])
@pytest.mark.parametrize("case", sorted(FAST_CASES))
@pytest.mark.parametrize("name", FAST)
def test_one_call_step_is_the_python_path_bit_for_bit(name: str, case: str, garbage: bool) -> None:
    """`IPCController._fast_step` (estimate and plan in one kernel call) against the Python path it stands for,
    on impacts that stop, rearm after a stop and lose the displacement sensor, and with garbage samples (NaN, a
    pressure out of range, a non-physical state, a lost sample) and numerics that raise: the same commands,
    trace, summary and state after the run."""
    if kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    scen, overrides = FAST_CASES[case]
    s = scenario(scen, **overrides)
    a, b = fast_run(s, name, True, garbage, raises=garbage), fast_run(s, name, False, garbage)
    assert a[0] == b[0]
    assert_same_trace(a[1], b[1])
    assert a[2:6] == b[2:6]
    assert b[6] == 0 and a[6] > 100, "the one-call step takes the moving steps (and only when on)"
    assert a[7] == b[7]
    if not garbage:
        assert (a[7] > 0) == ("rearm" in case)
    else:
        faults = [c for c in a[0] if "fault=''" not in c]
        assert sum("pressure sample unusable" in c for c in faults) == 2, "the garbage is met"
        assert any("not physical" in c for c in faults) == ("no displacement" not in case)


def test_one_call_step_applies_only_where_it_is_the_python_path() -> None:
    """The configurations `_fast_setup` leaves to the Python path (latency, noise observer, unknown mass, an
    actuator) and AIA take no one-call step; the IPC strategies on ideal sensors do."""
    if kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    for scen, name, on in [("default", "two_stage", True), ("default", "assumed_kinematics_quadratic", True),
                           ("noisy", "assumed_kinematics", False), ("realistic", "two_stage", False),
                           ("realistic_unknown_mass", "constant_valve", False), ("default", "aia", False)]:
        s = scenario(scen)
        ctrl = make_controller(name, s)
        run_loop(s, ctrl, timed=False)
        fast = getattr(ctrl, "_fast", False)
        assert (fast is not False and fast is not None) == on, (scen, name)


def test_the_mean_opening_is_one_sum_in_every_copy() -> None:
    """`_kernel.mean_opening_k` (the estimator's tracked opening, `StateEstimator._track_area`, and the spans') is
    the same in both kernel copies, and is the trapezoidal mean of the profile over its step (to rounding, against
    an exactly rounded sum); zero and negative means give 0.0."""
    rng = np.random.default_rng(3)
    copies = [py] + ([kmod._load_jit()] if kmod._load_jit() is not None else [])
    for n in (1, 2, 3, 5, 11):
        for _ in range(200):
            prof = tuple((rng.random(n) * 10.0 ** rng.integers(-9, -3, n)).tolist())
            want = prof[0] if n == 1 else (math.fsum(prof) - 0.5 * (prof[0] + prof[-1])) / (n - 1)
            got = [K.mean_opening_k(np.array(prof) if K is not py else prof, n) for K in copies]
            assert len(set(got)) == 1
            assert math.isclose(got[0], want, rel_tol=1e-12)
    assert py.mean_opening_k((0.0, -1e-6, 0.0), 3) == 0.0 and py.mean_opening_k((-2e-6,), 1) == 0.0
