"""The controllers' hot-path shortcuts against the general path they stand for, bit for bit.

- the estimator's fused per-sample kernel call (`StateEstimator._filter`, `_kernel.est_fuse_k`) against
  the separate steps it fuses (`_track_mass`, `_pseudo_u`, `_kf`, `_identify_mass`, `_gas`), in both
  kernel copies, on sensors that take every branch (ideal, noisy, latency, unknown mass, no displacement
  sensor with exact and with estimated temperatures);
- SODP's closed form (`_kernel.sodp_linear_k`) against `StepModel`'s methods, AIA's schedule
  (`_kernel.aia_schedule_k`) against its step-by-step loop, the one-instant IDP against the array loop,
  the exponential kinematics' GIDP loop against the generic one, two_stage's SDP + IDP (`_kernel.two_stage_k`,
  `idp_tail_k`) against `sdp` and `idp`;
- the unchecked constructors of the per-step objects (`base.step_command`, `base.valve_command`)
  against the dataclasses' own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import assert_same_trace, model_with, scenario

from absorber_ros.control import _kernel as py
from absorber_ros.control import blocks, estimation, make_controller
from absorber_ros.control import kernel as kmod
from absorber_ros.control.base import ControllerConfig, StepCommand, step_command, valve_command
from absorber_ros.control.blocks import (
    GasState,
    StepModel,
    exponential_kinematics,
    extreme_area,
    idp,
    inverse_dynamics,
    inverse_dynamics_poly,
    koc,
    polynomial_kinematics,
    sdp,
)
from absorber_ros.control.estimation import StateEstimator
from absorber_ros.errors import CommandError
from absorber_ros.physics import ValveCommand
from absorber_ros.sim import run_loop


class ByParts(StateEstimator):
    """`StateEstimator` with `_filter` as the separate steps it fuses, one after the other."""

    def _filter(self, p1: float, p2: float, um: float, am: float, T1m: float, T2m: float, p_ok: bool) -> GasState:
        cfg, M = self.cfg, self.M
        Fp = p2 * cfg.A2 - p1 * cfg.A1
        self._track_mass(p1, p2)
        if math.isfinite(um):
            has_u, z_u, R_u = True, um, self.R_u
        else:
            ug, Rg = self._pseudo_u(p1, p2, T1m, T2m)
            has_u, z_u, R_u = math.isfinite(ug), ug, Rg + self.R_u
        has_F = self.a_enabled and math.isfinite(am)
        self._kf(Fp, has_u, z_u, R_u, has_F, M * am + Fp if has_F else 0.0)
        if p_ok:
            self._identify_mass(am, Fp)
        return self._gas(self.u, self.v, (self.F - Fp) / self.M, p1, p2, T1m, T2m, self.F)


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


CASES = [
    ("default", {}, "assumed_kinematics"),
    ("noisy", {}, "two_stage"),
    ("realistic", {}, "assumed_kinematics"),
    ("realistic_unknown_mass", {}, "constant_valve"),
    ("noisy", {"sensors.displacement.enabled": False}, "assumed_kinematics"),
    ("default", {"sensors.displacement.enabled": False}, "constant_valve"),
]


@pytest.mark.parametrize("copy", ["python", "numba"])
@pytest.mark.parametrize("scen,overrides,name", CASES)
def test_fused_estimator_step_is_the_separate_steps_bit_for_bit(monkeypatch, copy: str, scen: str,
                                                                 overrides: dict, name: str) -> None:
    if copy == "python":
        monkeypatch.setattr(estimation, "kernel", lambda: py)
    elif kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    cfg, seq = recorded(scen, overrides, name)
    fused, parts = StateEstimator(cfg), ByParts(cfg)
    assert (fused._K is py) == (copy == "python")
    moving = 0
    for sample, cmd in seq:
        a, b = fused.update(sample), parts.update(sample)
        assert repr(a) == repr(b)
        assert repr(trail(fused)) == repr(trail(parts))
        moving += a.state is not None
        fused.commanded(cmd)
        parts.commanded(cmd)
    assert moving > 100


def test_unchecked_constructors_build_the_same_objects() -> None:
    cmd = ValveCommand((1e-6, 2e-6, 3e-6), 7)
    fast = valve_command((1e-6, 2e-6, 3e-6), 7)
    assert type(fast) is ValveCommand and fast == cmd and repr(fast) == repr(cmd) and hash(fast) == hash(cmd)
    args = (cmd, "gidp", -170.0, 12.0, -171.0, 1e-5, "", 2e-6, 5.0, ("a note",))
    sc = step_command(*args)
    assert type(sc) is StepCommand and sc == StepCommand(*args) and repr(sc) == repr(StepCommand(*args))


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
            m.K.aia_schedule_k(m.C, m.M, xc.u, xc.v, xc.a, xc.p1, xc.p2, xc.m2, *polynomial_kinematics(xc, 0.0).poly,
                               t_sw, T, cfg.dt, grid, lo, hi, out)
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


def two_stage_by_blocks(ctrl, x: GasState, a_opt: float):  # type: ignore[no-untyped-def]
    """`TwoStage.correct` as it was before the kernel: `sdp`, then `idp` from the crossing, in Python."""
    cfg, dt = ctrl.cfg, ctrl.cfg.dt
    grid = ctrl.grid
    if ctrl.act.ideal:
        r = sdp(ctrl.model, x, a_opt, dt, ctrl.sdp_n)
        if not r.reached:
            return (r.area,), "closed" if r.area <= cfg.area_min else "open", r.state.a
        prof = [r.area] * len(grid)
    else:
        act, a0, ext = ctrl.act, ctrl._area0, extreme_area(cfg, x.a, a_opt)

        def toward(s: float) -> float:
            return act.toward(a0, ext, s * dt)

        r = sdp(ctrl.model, x, a_opt, dt, ctrl.sdp_n, toward)
        prof = [toward(s) for s in grid]
        if not r.reached:
            return tuple(prof), "closed" if ext <= cfg.area_min else "open", r.state.a
    sc, xc = r.s, r.state
    after = [j for j, s in enumerate(grid) if s > sc]
    taus = [(grid[j] - sc) * dt for j in after]
    idp_areas = idp(ctrl.model, xc, [0.0, *taus])
    for j, a in zip(after, idp_areas[1:], strict=True):
        prof[j] = a
    if after:
        j1 = after[0]
        if j1 > 0:
            s0, s1 = grid[j1 - 1], grid[j1]
            w = (sc - s0) / (s1 - s0)
            a_b = prof[j1 - 1]
            a_c = idp_areas[0] if math.isfinite(idp_areas[0]) else a_b
            mean = w * a_b + (1.0 - w) * 0.5 * (a_c + prof[j1])
            prof[j1 - 1] = 2.0 * mean - prof[j1]
        else:
            prof[0] = idp_areas[0]
    return tuple(prof), "idp" if sc < 1e-9 else "sdp", xc.a


@pytest.mark.parametrize("copy", ["python", "numba"])
@pytest.mark.parametrize("scen", ["default", "realistic"])
def test_two_stage_in_the_kernel_is_sdp_then_idp(monkeypatch, states, copy: str, scen: str) -> None:
    """`TwoStage.correct` (SDP and IDP in one kernel call with an ideal valve, the IDP tail in the kernel
    through an actuator) equals `sdp` then `idp` in Python, reached or not, from the start or inside."""
    if copy == "python":
        monkeypatch.setattr(blocks, "kernel", lambda: py)
    elif kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    _, xs = states
    ctrl = make_controller("two_stage", scenario(scen))
    assert (ctrl.model.K is py) == (copy == "python") and ctrl.act.ideal == (scen == "default")
    seen = set()
    for x in xs:
        ctrl._area0 = 0.3 * ctrl.cfg.area_max
        ends = [sdp(ctrl.model, x, x.a + d, ctrl.cfg.dt, ctrl.sdp_n).state.a for d in (-1e5, 1e5)]  # not reached
        inside = [x.a + f * (e - x.a) for e in ends for f in (0.3, 0.7)]
        for a_opt in (x.a - 400.0, x.a, x.a + 60.0, *inside):
            got = ctrl.correct(x, a_opt)
            assert repr(got) == repr(two_stage_by_blocks(ctrl, x, a_opt))
            seen.add(got[1])
    assert {"sdp", "idp"} <= seen and seen & {"open", "closed"}


@pytest.mark.parametrize("copy", ["python", "numba"])
@pytest.mark.parametrize("name", ["constant_valve", "constant_valve_alt", "constant_valve_bounded"])
def test_constant_valve_in_one_kernel_call_is_the_blocks_one_by_one(monkeypatch, states, copy: str,
                                                                     name: str) -> None:
    """`ConstantValve.correct` in one kernel call (`_kernel.constant_valve_k`) equals its general path (`sdp`,
    `idp`, `sodp_bounded` or `sodp_linear` one after the other), a_opt reached or not."""
    if copy == "python":
        monkeypatch.setattr(blocks, "kernel", lambda: py)
    elif kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    _, xs = states
    ctrl = make_controller(name, scenario("default"))
    assert ctrl.fused and (ctrl.model.K is py) == (copy == "python")
    seen = set()
    for x in xs:
        ends = [sdp(ctrl.model, x, x.a + d, ctrl.cfg.dt, 2).state.a for d in (-1e5, 1e5)]
        for a_opt in (x.a - 400.0, x.a, x.a + 60.0, *[x.a + f * (e - x.a) for e in ends for f in (0.3, 0.7)]):
            ctrl.fused = True
            got = ctrl.correct(x, a_opt)
            ctrl.fused = False
            assert repr(got) == repr(ctrl.correct(x, a_opt))
            seen.add(got[1])
    assert "sodp" in seen and (name == "constant_valve_alt" or seen & {"open", "closed"})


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
    """`E` and `S` follow the kernel copy found where the estimator is unpickled (tuple and list for the Python
    copy, arrays for the compiled one), and the state carries over."""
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
    assert plain._K is py and type(plain.E) is tuple and type(plain.S) is list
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
            name = ctrl._fast[0]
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
