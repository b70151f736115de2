"""The in-process loop (`ImpactRun.drive`, on the plant's `Stepper`) is `ImpactRun.step` + `annotate`
per sample, bit for bit: the path plant_node takes, for every scenario feature the stepper handles."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_same_trace, scenario

from absorber_ros.control import make_controller
from absorber_ros.impact_run import ImpactRun, run_closed_loop
from absorber_ros.physics.plant import Plant, Stepper, ValveCommand
from absorber_ros.topics import as_received

CASES = {
    "default": ("default", {}),
    "noisy sensors (lag, latency, noise, dropout)": ("noisy", {}),
    "realistic (actuator dead time and lag)": ("realistic", {}),
    "second impact": ("default", {"impact.second.time": 0.01, "impact.second.mass": 1.0,
                                  "impact.second.velocity": 2.0}),
    "leakage switched on mid-stroke": ("default", {"leakage.area_between": 0.2e-6, "leakage.time": 0.005}),
    "user force law (Python kernel)": ("default", {"disturbance.custom": "tests.forces:constant_150N"}),
    "bottoms": ("default", {"impact.velocity": 9.0, "passive.area": 20e-6}),
}


def stepped(s, controller):
    """The impact run one sample at a time, as plant_node drives it."""
    run = ImpactRun(s)
    res = run.start()
    while not run.done:
        out = controller.step(as_received(res.sample))
        k = run.k
        res = run.step(out.command)
        run.annotate(k, out, 0.0)
    return run


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("strategy", ["passive", "two_stage"])
def test_drive_equals_the_stepped_run(case, strategy):
    name, overrides = CASES[case]
    s = scenario(name, **overrides)
    a = run_closed_loop(s, make_controller(strategy, s).step, timed=False)
    b = stepped(s, make_controller(strategy, s))
    assert (a.k, a.stop_at, a.clamped, a.done) == (b.k, b.stop_at, b.clamped, b.done)
    assert a.res is not None and b.res is not None
    assert a.res.truth == b.res.truth and a.res.sample == b.res.sample
    sa, sb = a.res.state, b.res.state
    assert (sa.t, sa.step, sa.x, sa.mass, sa.area, sa.second_done, sa.bottomed) == \
        (sb.t, sb.step, sb.x, sb.mass, sb.area, sb.second_done, sb.bottomed)
    ta = a.trace()
    assert_same_trace(ta, b.trace())
    if case == "bottoms" and strategy == "passive":
        assert ta.bottomed


def test_stepper_refuses_a_state_before_the_impact_and_a_bad_command():
    s = scenario()
    plant = Plant(s)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="after the impact"):
        Stepper(plant, plant.initial(rng).state, rng)
    st = plant._apply_impact(plant.initial(rng).state)
    with pytest.raises(Exception, match="`command` must be a ValveCommand"):
        Stepper(plant, st, rng).advance((1e-6,))  # type: ignore[arg-type]
    assert Stepper(plant, st, rng).advance(ValveCommand.constant(5e-6))[0] == s.control.step  # t of step 1


FRESH_PLANT = """
import json, sys
from absorber_ros.control import make_controller
from absorber_ros.impact_run import ImpactRun
from absorber_ros.scenario_file import load_scenario
from absorber_ros.physics import kernel as pk
from absorber_ros.physics.plant import Plant
from absorber_ros.topics import as_received

K = pk.compiled()
if K is None:
    print(json.dumps({"skip": pk.jit_unavailable()}))
    sys.exit(0)
new = {}
for name in ("default", "noisy", "realistic", "elastic"):
    s = load_scenario(name)
    plant = Plant(s)
    plant.warm_up()
    before = {n: len(getattr(K, n).signatures) for n in pk._FUNCS}
    c = make_controller("passive", s)
    c.reset()
    run = ImpactRun(s, plant)
    res = run.start()
    while not run.done:
        res = run.step(c.step(as_received(res.sample)).command)
    after = {n: len(getattr(K, n).signatures) for n in pk._FUNCS}
    new[name] = [n for n in after if after[n] != before[n]]
print(json.dumps(new))
"""


def test_plant_warm_up_leaves_nothing_to_build_for_a_run():
    """After `Plant.warm_up`, the run plant_node steps (impact step included) calls no kernel function it has
    not built: in realtime mode a first call costs milliseconds (numba's cache) or seconds (cold). A fresh
    process, since this one has built everything already."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", FRESH_PLANT], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PYTHONPATH=str(root)), cwd=root)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    if "skip" in out:
        pytest.skip(out["skip"])
    assert out == {name: [] for name in ("default", "noisy", "realistic", "elastic")}, out


class RaisesAt:
    """two_stage that raises on the sample of step `k`."""

    def __init__(self, s, k: int) -> None:
        self.c, self.k = make_controller("two_stage", s), k

    def step(self, sample):
        if sample.step == self.k:
            raise RuntimeError(f"controller failed at step {self.k}")
        return self.c.step(sample)


def test_a_controller_that_raises_leaves_the_run_as_the_stepped_run_does():
    s = scenario()
    a = ImpactRun(s)
    a.start()
    with pytest.raises(RuntimeError, match="at step 40"):
        a.drive(RaisesAt(s, 40).step, timed=False)
    b = ImpactRun(s)
    res = b.start()
    c = RaisesAt(s, 40)
    with pytest.raises(RuntimeError, match="at step 40"):
        while True:
            out = c.step(as_received(res.sample))
            k = b.k
            res = b.step(out.command)
            b.annotate(k, out, 0.0)
    assert (a.k, a.store.n, a.done, a.res.truth, a.res.sample) == (b.k, b.store.n, b.done, b.res.truth, b.res.sample)
    assert_same_trace(a.trace(), b.trace())


SPAN_CASES = {
    "default": ("default", {}),
    "light and fast": ("default", {"impact.mass": 2.5, "impact.velocity": 6.0}),
    "heavy and slow": ("default", {"impact.mass": 7.5, "impact.velocity": 3.0}),
    "elastic": ("elastic", {}),
    "viscous": ("viscous", {}),
    "second impact in the stroke": CASES["second impact"],
    "second impact after the stop (rearm)": ("default", {"impact.second.time": 0.034, "impact.second.mass": 0.0,
                                                          "impact.second.velocity": 3.0}),
    "leakage switched on mid-stroke": CASES["leakage switched on mid-stroke"],
    "bottoms": ("default", {"impact.mass": 10.0, "impact.velocity": 10.0}),
}
SPAN_STRATEGIES = ["two_stage", "constant_valve", "constant_valve_alt", "constant_valve_bounded", "assumed_kinematics",
                   "assumed_kinematics_quadratic", "assumed_kinematics_exponential", "aia"]


def controller_state(ctrl) -> str:  # type: ignore[no-untyped-def]
    est = ctrl.est
    own = tuple(getattr(ctrl, name, None) for name in ("a_freeze", "x_last", "_area0", "k_plan"))
    return repr((ctrl.stopped, own, ctrl._last_area, ctrl._area_prev,
                 est.u, est.v, est.F, est.D, est.P, est.m2_track, est.Fp_prev, est.M, est.v_onset, est.phase,
                 est.notes, est.valve_closed_so_far, est.last, est.last_step, est.p_prev, est.a_meas, list(est.cmds)))


@pytest.mark.parametrize("case", sorted(SPAN_CASES))
@pytest.mark.parametrize("strategy", SPAN_STRATEGIES)
def test_spans_are_the_per_step_loop_bit_for_bit(case, strategy):
    """`ImpactRun.drive` with the controller's spans (`control._kernel.ipc_span_k`: the loop's steps in one kernel
    call) against the same loop step by step: the same run, trace (compute_us aside), summary, and controller and
    estimator state after each span and after the run, on impacts that stop, bottom, take a second impact in the
    stroke or after the stop (the IPC strategies control again: a second span)."""
    from absorber_ros.control import kernel as kmod

    if kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    name, overrides = SPAN_CASES[case]
    s = scenario(name, **overrides)
    ca, cb = make_controller(strategy, s), make_controller(strategy, s)
    spanned = {}
    done = ca.span_done

    def counted(L, step):  # type: ignore[no-untyped-def]
        done(L, step)
        spanned[step] = controller_state(ca)

    ca.span_done = counted
    stepped = {}

    def step_b(sample):  # type: ignore[no-untyped-def]
        out = cb.step(sample)
        stepped[sample.step] = controller_state(cb)
        return out

    a = run_closed_loop(s, ca.step, timed=False, controller=ca)
    b = run_closed_loop(s, step_b, timed=False)
    assert {k: stepped[k] for k in spanned} == spanned, "the state a span leaves is the steps' own"
    assert (a.k, a.stop_at, a.clamped, a.done) == (b.k, b.stop_at, b.clamped, b.done)
    assert a.res.truth == b.res.truth and a.res.sample == b.res.sample
    sa, sb = a.res.state, b.res.state
    assert (sa.t, sa.step, sa.x, sa.mass, sa.area, sa.second_done, sa.bottomed) == \
        (sb.t, sb.step, sb.x, sb.mass, sb.area, sb.second_done, sb.bottomed)
    assert controller_state(ca) == controller_state(cb)
    ta, ma = a.finish(strategy)
    tb, mb = b.finish(strategy)
    assert_same_trace(ta, tb)
    drop = ("controller_step_us",)
    assert {k: v for k, v in ma.to_dict().items() if k not in drop} == \
        {k: v for k, v in mb.to_dict().items() if k not in drop}
    us = ta.columns["compute_us"]
    assert np.isfinite(us[ta.columns["t"] > a.plant.impact_time][:-1]).all()
    rearms = case == "second impact after the stop (rearm)" and strategy != "aia"  # AIA stays stopped
    assert spanned and (not rearms or len(spanned) >= 2), spanned
    if case == "bottoms":
        assert ta.bottomed


def _stop_rule_copies():
    from absorber_ros.physics import _kernel as py
    from absorber_ros.physics import kernel

    jit = kernel.compiled()
    return [py.stop_rule_k] + ([jit.stop_rule_k] if jit is not None else [])


@pytest.mark.parametrize("stop_rule", _stop_rule_copies(), ids=lambda f: type(f).__name__)
def test_the_stop_rule(stop_rule):
    """metrics.md's rule, the one copy (`physics._kernel.stop_rule_k`) every loop applies, plain and compiled: the
    stop is the first step that ends after the impact with v <= v_stop (not one before the impact, not reset when v
    grows again); the run ends `n_post` steps after it, or with step n_max - 1 whether stopped or not."""
    from absorber_ros.impact_run import StopRule

    rule = StopRule(impact_time=1.0, v_stop=0.1, n_post=3, n_max=20)
    assert stop_rule(4, 0.9, 0.0, -1, rule) == (-1, False)  # at rest before the impact: no stop
    assert stop_rule(5, 1.0, 0.0, -1, rule) == (-1, False)  # at the impact instant: not after it
    assert stop_rule(6, 1.1, 0.2, -1, rule) == (-1, False)  # moving
    assert stop_rule(7, 1.2, 0.1, -1, rule) == (7, False)  # v <= v_stop: the stop's step
    assert stop_rule(8, 1.3, 0.5, 7, rule) == (7, False)  # a rebound does not move it
    assert stop_rule(9, 1.4, -0.5, 7, rule) == (7, False)
    assert stop_rule(10, 1.5, 0.0, 7, rule) == (7, True)  # n_post steps after it
    assert stop_rule(18, 2.3, 5.0, -1, rule) == (-1, False)
    assert stop_rule(19, 2.4, 5.0, -1, rule) == (-1, True)  # n_max steps: duration_max
    assert rule.after(7, 1.2, 0.1, -1) == (7, False)  # `StopRule.after` is the same call


def test_a_run_stops_n_post_steps_after_the_stop_or_at_duration_max():
    """The loop's stop by that rule: an ordinary run ends `post_stop` after the object stops; one that does not stop
    in time ends at `duration_max` (its last row at the impact + duration_max)."""
    s = scenario("default")
    run = run_closed_loop(s, make_controller("two_stage", s).step)
    assert run.done and run.stop_at >= 0 and run.k - 1 - run.stop_at == run.rule.n_post
    short = scenario("default", **{"control.duration_max": 0.005})
    run = run_closed_loop(short, make_controller("two_stage", short).step)
    assert run.done and run.stop_at == -1 and run.k == run.rule.n_max
