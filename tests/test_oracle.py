"""The feasible optimum's compiled integration (`physics._closed_valve`: the plant's RK4 step in fine fixed steps)
against SciPy's `solve_ivp`.

The reference below is the oracle as it was written on SciPy: DOP853 at rtol 1e-11, atol 1e-14, steps of
at most 0.1 ms, a terminal event at the KOC crossing (upwards) and one at the stop, restarted where the
right-hand side jumps (the leakage's onset, the pulses' edges: `oracle.breaks`), as the kernel does.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from absorber_ros import oracle
from absorber_ros.params import ForcePulse, Scenario
from absorber_ros.physics import _closed_valve
from absorber_ros.physics import kernel as pk
from absorber_ros.physics.model import X_T2, X_U, X_V, FullModel
from absorber_ros.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-11
"""What the golden runs' 1e-9 on the plateau deceleration needs, with margin; measured (2026-12-25, STEP 5 µs): at
most 1.7e-12 (the leak to the atmosphere, whose flow goes as sqrt(1 - q) through p1 = p_atm), 5e-14 on the
smooth cases; the reference's own error at rtol 1e-11 is of the same order."""


def scipy_oracle(s: Scenario) -> tuple[str, tuple[float, ...]]:
    """("koc", (switch time, u, v, T2)) or ("peak", (peak deceleration,)) by `solve_ivp`, restarted at every
    break, each segment's right-hand side the one from its start (its left limit at its end)."""
    model = FullModel(s)
    d, M, lo, lk = s.rig.stroke, s.impact.mass, s.valve.area_min, s.leakage
    has_leak = lk.area_between > 0.0 or lk.area_atmosphere > 0.0
    x0 = model.initial_state()
    x0[X_V] = s.impact.velocity
    edges = [0.0, *oracle.breaks(s).tolist(), s.control.duration_max]
    peak = -math.inf
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        leak = has_leak and a >= lk.time
        t_max = b if b == edges[-1] else float(np.nextafter(b, -np.inf))

        def f(t: float, x: np.ndarray, leak: bool = leak, t_max: float = t_max) -> np.ndarray:
            return model.rhs(min(t, t_max), x, lo, M, leak)

        def koc_gap(t: float, x: np.ndarray, f: Callable[[float, np.ndarray], np.ndarray] = f) -> float:
            return -f(t, x)[X_V] - x[X_V] ** 2 / (2.0 * max(d - x[X_U], 1e-12))

        def stopped(t: float, x: np.ndarray) -> float:
            return x[X_V]

        koc_gap.terminal, koc_gap.direction = True, 1.0  # type: ignore[attr-defined]
        stopped.terminal, stopped.direction = True, -1.0  # type: ignore[attr-defined]
        sol = solve_ivp(f, (a, b), x0, method="DOP853", rtol=1e-11, atol=1e-14, events=(koc_gap, stopped),
                        max_step=1e-4)
        if sol.t_events[0].size:
            xc = sol.y_events[0][0]
            return "koc", (float(sol.t_events[0][0]), float(xc[X_U]), float(xc[X_V]), float(xc[X_T2]))
        peak = max(peak, float(np.max([-f(t, y)[X_V] for t, y in zip(sol.t, sol.y.T, strict=True)])))
        if sol.t_events[1].size:
            break
        x0 = sol.y[:, -1].copy()
    return "peak", (peak,)


def kernel_oracle(s: Scenario, K: ModuleType) -> tuple[str, tuple[float, ...]]:
    """The same from the copy `K` of `_closed_valve`, called as `oracle._solve` calls it."""
    how, tc, peak, xc = oracle.closed_valve_crossing(FullModel(s), K)
    if how != _closed_valve.KOC:
        return "peak", (peak,)
    return "koc", (tc, float(xc[X_U]), float(xc[X_V]), float(xc[X_T2]))


def _cases() -> dict[str, Scenario]:
    b = load_scenario("default")
    dist, imp = b.disturbance, b.impact
    return {
        "default": b,
        "light_slow": replace(b, impact=replace(imp, mass=2.5, velocity=3.0)),
        "heavy_fast": replace(b, impact=replace(imp, mass=7.5, velocity=6.0)),
        "elastic": load_scenario("elastic"),
        "viscous": load_scenario("viscous"),
        "friction": replace(b, disturbance=replace(dist, friction=30.0)),
        "heat": replace(b, heat=replace(b.heat, coefficient=80.0)),
        "leak_between_at_4ms": replace(b, leakage=replace(b.leakage, area_between=2e-6, time=0.004)),
        "leak_to_ambient": replace(b, leakage=replace(b.leakage, area_atmosphere=1e-6)),
        "pulses": replace(b, impact=replace(imp, pulses=(ForcePulse(0.003, 0.002, 300.0, "half_sine"),
                                                         ForcePulse(0.006, 0.001, -200.0, "rect")))),
        # the gap is positive from the impact on (c v0 / M far above v0^2 / 2d): no upward crossing, the stop ends it
        "stops_before_koc": replace(b, disturbance=replace(dist, damping=2000.0)),
        # the run's length ends it before the crossing
        "ends_before_koc": replace(b, control=replace(b.control, duration_max=0.004)),
    }


CASES = _cases()


@pytest.mark.parametrize("name", list(CASES))
def test_the_compiled_integration_gives_scipys_result(name: str) -> None:
    s = CASES[name]
    kind, ref = scipy_oracle(s)
    got_kind, got = kernel_oracle(s, pk.closed_valve())
    assert got_kind == kind
    for r, g in zip(ref, got, strict=True):
        assert math.isclose(g, r, rel_tol=RTOL, abs_tol=0.0), (name, ref, got)


def test_the_step_is_converged() -> None:
    """Halving `oracle.STEP` moves the crossing by far less than `RTOL` (RK4: 16 times less error)."""
    model = FullModel(CASES["light_slow"])
    K = pk.closed_valve()
    _, tc, _, xc = oracle.closed_valve_crossing(model, K)
    _, tc2, _, xc2 = oracle.closed_valve_crossing(model, K, oracle.STEP / 2)
    assert math.isclose(tc, tc2, rel_tol=RTOL / 10, abs_tol=0.0)
    assert np.allclose(xc, xc2, rtol=RTOL / 10, atol=0.0)


def test_the_breaks_are_the_jumps_of_the_right_hand_side() -> None:
    s = CASES["pulses"]
    assert oracle.breaks(s).tolist() == [0.003, 0.003 + 0.002, 0.006, 0.006 + 0.001]
    s = CASES["leak_between_at_4ms"]
    assert oracle.breaks(s).tolist() == [0.004]
    assert oracle.breaks(CASES["default"]).size == 0


def test_the_branches_are_the_ones_named() -> None:
    assert scipy_oracle(CASES["stops_before_koc"])[0] == "peak"
    assert scipy_oracle(CASES["ends_before_koc"])[0] == "peak"
    assert oracle._solve(CASES["stops_before_koc"]).note.startswith("closed valve stops the object")


def test_a_user_force_law_runs_the_python_copy_with_scipys_result() -> None:
    b = load_scenario("default")
    s = replace(b, disturbance=replace(b.disturbance, custom="tests.forces:constant_150N"))
    assert pk.closed_valve(custom=True) is _closed_valve
    kind, ref = scipy_oracle(s)
    got_kind, got = kernel_oracle(s, _closed_valve)
    assert got_kind == kind == "koc"
    for r, g in zip(ref, got, strict=True):
        assert math.isclose(g, r, rel_tol=RTOL, abs_tol=0.0)
    res = oracle._solve(s)
    assert res.switch_time == got[0] and res.switch_displacement == got[1]


@pytest.mark.skipif(pk.compiled() is None, reason="numba not available")
@pytest.mark.parametrize("name", ["default", "leak_between_at_4ms", "stops_before_koc"])
def test_the_python_and_compiled_copies_agree_bit_for_bit(name: str) -> None:
    s = CASES[name]
    assert kernel_oracle(s, _closed_valve) == kernel_oracle(s, pk.closed_valve())


def test_a_run_does_not_load_scipy_integrate() -> None:
    """The oracle's integrator was the package's one use of `scipy.integrate` (0.30 s of a process's start);
    numba itself loads the top of SciPy and `scipy.linalg`."""
    code = ("import sys; from absorber_ros.scenario_file import load_scenario; from absorber_ros.sim import simulate; "
            "import absorber_ros.campaign.worker; simulate(load_scenario('default'), 'two_stage'); "
            "print(sorted(m for m in sys.modules if m.startswith(('scipy.integrate', 'scipy.optimize'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_the_oracle_result_is_the_crossing_of_the_integration() -> None:
    s = CASES["default"]
    _, (tc, uc, vc, _) = kernel_oracle(s, pk.closed_valve())
    res = oracle._solve(s)
    assert (res.switch_time, res.switch_displacement, res.switch_velocity) == (tc, uc, vc)
    assert res.plateau_deceleration == vc * vc / (2.0 * (s.rig.stroke - uc))
    assert res.feasible
