"""The feasible optimum's compiled integration (`physics._dop853`) against SciPy's `solve_ivp`, which it replaces.

The reference below is the oracle as it was written on SciPy: DOP853 at rtol 1e-11, atol 1e-14, steps of
at most 0.1 ms, a terminal event at the KOC crossing (upwards) and one at the stop. The kernel runs the
same method; its sums run in index order where NumPy calls BLAS, so the two agree to rounding.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from absorber_ros import oracle
from absorber_ros.params import ForcePulse, Scenario
from absorber_ros.physics import _dop853
from absorber_ros.physics import kernel as pk
from absorber_ros.physics.model import X_T2, X_U, X_V, FullModel
from absorber_ros.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent
RTOL = 1e-10
"""Ten times the integration's own rtol: what two implementations of the same method may differ by
(measured: at most 1e-14 on the robustness grid and on the smooth cases below)."""
RTOL_JUMP = 1e-9
"""Where the right-hand side jumps (a leak opening, a rectangular pulse) the step sequence across the jump
depends on the last bits of SciPy's sums, which OpenBLAS computes with the CPU's own kernel: on an AMD EPYC
(2026-12-22) the leak case differs by 1.08e-10 with its Haswell/Zen (FMA) kernels and by 0.0 with
``OPENBLAS_CORETYPE=Prescott`` or ``Sandybridge``; the pulses by 1.6e-11. (7e-12 on an earlier machine.)"""
JUMPS = ("leak_between_at_4ms", "pulses")


def scipy_oracle(s: Scenario) -> tuple[str, tuple[float, ...]]:
    """("koc", (switch time, u, v, T2)) or ("peak", (peak deceleration,)) by `solve_ivp`."""
    model = FullModel(s)
    d, M, lo, lk = s.rig.stroke, s.impact.mass, s.valve.area_min, s.leakage
    has_leak = lk.area_between > 0.0 or lk.area_atmosphere > 0.0

    def f(t: float, x: np.ndarray) -> np.ndarray:
        return model.rhs(t, x, lo, M, has_leak and t >= lk.time)

    def koc_gap(t: float, x: np.ndarray) -> float:
        return -f(t, x)[X_V] - x[X_V] ** 2 / (2.0 * max(d - x[X_U], 1e-12))

    def stopped(t: float, x: np.ndarray) -> float:
        return x[X_V]

    koc_gap.terminal, koc_gap.direction = True, 1.0  # type: ignore[attr-defined]
    stopped.terminal, stopped.direction = True, -1.0  # type: ignore[attr-defined]
    x0 = model.initial_state()
    x0[X_V] = s.impact.velocity
    sol = solve_ivp(f, (0.0, s.control.duration_max), x0, method="DOP853", rtol=1e-11, atol=1e-14,
                    events=(koc_gap, stopped), max_step=1e-4)
    if sol.t_events[0].size == 0:
        return "peak", (float(np.max([-f(t, y)[X_V] for t, y in zip(sol.t, sol.y.T, strict=True)])),)
    xc = sol.y_events[0][0]
    return "koc", (float(sol.t_events[0][0]), float(xc[X_U]), float(xc[X_V]), float(xc[X_T2]))


def kernel_oracle(s: Scenario, K: ModuleType) -> tuple[str, tuple[float, ...]]:
    """The same from the copy `K` of `_dop853`, called as `oracle._solve` calls it."""
    how, tc, peak, xc = oracle.closed_valve_crossing(FullModel(s), K)
    if how != _dop853.KOC:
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
    got_kind, got = kernel_oracle(s, pk.dop853())
    assert got_kind == kind
    rtol = RTOL_JUMP if name in JUMPS else RTOL
    for r, g in zip(ref, got, strict=True):
        assert math.isclose(g, r, rel_tol=rtol, abs_tol=0.0), (name, ref, got)


def test_the_branches_are_the_ones_named() -> None:
    assert scipy_oracle(CASES["stops_before_koc"])[0] == "peak"
    assert scipy_oracle(CASES["ends_before_koc"])[0] == "peak"
    assert oracle._solve(CASES["stops_before_koc"]).note.startswith("closed valve stops the object")


def test_a_user_force_law_runs_the_python_copy_with_scipys_result() -> None:
    b = load_scenario("default")
    s = replace(b, disturbance=replace(b.disturbance, custom="tests.forces:constant_150N"))
    assert pk.dop853(custom=True) is _dop853
    kind, ref = scipy_oracle(s)
    got_kind, got = kernel_oracle(s, _dop853)
    assert got_kind == kind == "koc"
    for r, g in zip(ref, got, strict=True):
        assert math.isclose(g, r, rel_tol=RTOL, abs_tol=0.0)
    res = oracle._solve(s)
    assert res.switch_time == got[0] and res.switch_displacement == got[1]


@pytest.mark.skipif(pk.compiled() is None, reason="numba not available")
@pytest.mark.parametrize("name", ["default", "leak_between_at_4ms", "stops_before_koc"])
def test_the_python_and_compiled_copies_agree_bit_for_bit(name: str) -> None:
    s = CASES[name]
    assert kernel_oracle(s, _dop853) == kernel_oracle(s, pk.dop853())


def test_the_tableau_is_scipys_float_for_float() -> None:
    from scipy.integrate._ivp import dop853_coefficients as ref

    from absorber_ros.physics import _dop853_tableau as ours

    for name in ("A", "B", "C", "E3", "E5", "D"):
        a, b = getattr(ref, name), getattr(ours, name)
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name
    assert (ours.N_STAGES, ours.N_STAGES_EXTENDED, ours.INTERPOLATOR_POWER) == (
        ref.N_STAGES, ref.N_STAGES_EXTENDED, ref.INTERPOLATOR_POWER)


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
    _, (tc, uc, vc, _) = kernel_oracle(s, pk.dop853())
    res = oracle._solve(s)
    assert (res.switch_time, res.switch_displacement, res.switch_velocity) == (tc, uc, vc)
    assert res.plateau_deceleration == vc * vc / (2.0 * (s.rig.stroke - uc))
    assert res.feasible
