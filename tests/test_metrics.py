"""`compute_metrics` (metrics.md) on synthetic samples whose answers are worked out by hand.

The arrays need not be physically consistent: each case sets only what one metric reads, and puts
values that would change the answer just outside the slice the metric must use (rest samples with
t < 0, samples after the stop, samples before the controlled stage).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pytest

from absorber_ros.metrics import (
    KOC_REACHED_TOLERANCE,
    PLATEAU_VELOCITY_FRACTION,
    STOP_VELOCITY_FRACTION,
    MetricsContext,
    compute_metrics,
    koc_acceleration,
)
from absorber_ros.oracle import OracleResult

LO, HI = 1.0e-6, 1.0e-4
"""Valve limits (m²) of the synthetic rig."""


def metric(m: Any, key: str) -> Any:
    """One metric from what `compute_metrics` returns (a mapping today, maybe a dataclass tomorrow)."""
    return m[key] if isinstance(m, Mapping) else getattr(m, key)


def ctx(v0: float, stroke: float = 0.1, mass: float = 2.0, plateau: float = 100.0) -> MetricsContext:
    oracle = OracleResult(plateau, 0.01, 0.04, 3.0, True, "synthetic")
    return MetricsContext(stroke, mass, v0, LO, HI, oracle)


def run(c: MetricsContext, t, u, v, a, F_abs=None, F_ext=None, area=None, bottomed=False) -> Any:
    n = len(t)
    zeros = np.zeros(n)
    return compute_metrics(c, np.asarray(t, float), np.asarray(u, float), np.asarray(v, float),
                           np.asarray(a, float), zeros if F_abs is None else np.asarray(F_abs, float),
                           zeros if F_ext is None else np.asarray(F_ext, float),
                           np.full(n, LO) if area is None else np.asarray(area, float), bottomed)


# ---------------------------------------------------------------- a constant deceleration, exact in binary
# dt = 2^-10 s, v0 = 4 m/s, a = -128 m/s²: v_k = 4 - k/8 reaches 0 at k = 32 (t = 1/32 s), u = 1/16 m there.
DT = 2.0**-10
K_STOP = 32


def constant_deceleration(n_rest: int = 3, n_post: int = 6) -> dict[str, np.ndarray]:
    k = np.arange(-n_rest, K_STOP + 1 + n_post, dtype=float)
    t = k * DT
    moving = np.clip(k, 0, K_STOP)
    v = 4.0 - moving / 8.0
    u = 4.0 * moving * DT - 64.0 * (moving * DT) ** 2
    a = np.where((k >= 0) & (k <= K_STOP), -128.0, 0.0)
    return {"t": t, "u": u, "v": v, "a": a, "k": k}


def test_stop_index_time_and_position() -> None:
    s = constant_deceleration()
    # the rest samples (t < 0, v = 4 here so they are not 'stopped') and t = 0 must not count
    s["v"][s["k"] < 0] = 0.0
    m = run(ctx(4.0), s["t"], s["u"], s["v"], s["a"])
    assert metric(m, "stop_time") == K_STOP * DT == 1.0 / 32.0
    assert metric(m, "stop_displacement") == pytest.approx(1.0 / 16.0, abs=1e-15)
    assert metric(m, "stop_velocity") == 0.0
    assert metric(m, "max_displacement") == pytest.approx(1.0 / 16.0, abs=1e-15)
    assert metric(m, "stroke_used") == pytest.approx(0.625, rel=1e-14)
    assert metric(m, "peak_deceleration") == 128.0
    assert metric(m, "peak_deceleration_g") == pytest.approx(128.0 / 9.80665, rel=1e-15)
    assert metric(m, "optimality_ratio") == pytest.approx(1.28, rel=1e-15)


def test_stop_is_the_first_sample_at_or_below_half_a_percent_of_v0() -> None:
    v0 = 4.0
    thr = STOP_VELOCITY_FRACTION * v0
    t = np.arange(6) * 1e-3
    v = np.array([v0, 1.0, thr * 1.001, thr, 0.0, 0.0])
    u = np.array([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    m = run(ctx(v0), t, u, v, np.zeros(6))
    assert metric(m, "stop_time") == pytest.approx(3e-3, rel=1e-12)
    assert metric(m, "stop_displacement") == 0.03
    assert metric(m, "stop_velocity") == thr


def test_the_impact_sample_itself_is_never_the_stop() -> None:
    """At t = 0 the sample may still read v = 0 (taken at the impact instant); the stop comes later."""
    t = np.arange(-1, 5) * 1e-3
    v = np.array([0.0, 0.0, 4.0, 2.0, 0.01, 0.0])
    u = np.array([0.0, 0.0, 0.004, 0.007, 0.008, 0.0081])
    m = run(ctx(4.0), t, u, v, np.zeros(6))
    assert metric(m, "stop_time") == pytest.approx(3e-3, rel=1e-12)
    assert metric(m, "stop_displacement") == 0.008


def test_no_stop_reports_none_and_the_last_sample() -> None:
    t = np.arange(5) * 1e-3
    v = np.array([4.0, 3.0, 2.0, 1.5, 1.0])
    u = np.array([0.0, 0.003, 0.006, 0.008, 0.0095])
    a = np.array([-50.0, -60.0, -70.0, -400.0, -80.0])
    m = run(ctx(4.0), t, u, v, a, bottomed=True)
    assert metric(m, "stop_time") is None
    assert metric(m, "stop_displacement") == 0.0095 and metric(m, "stop_velocity") == 1.0
    assert metric(m, "peak_deceleration") == 400.0  # the whole run is the stroke
    assert metric(m, "bottomed") is True
    assert metric(m, "rebound_velocity") == 0.0


def test_peak_ignores_rest_samples_and_samples_after_the_stop() -> None:
    s = constant_deceleration()
    a = s["a"].copy()
    a[s["k"] == 10] = -200.0
    a[s["k"] == -2] = -1000.0  # rest (t < 0): dropped
    a[s["k"] == K_STOP + 3] = -500.0  # after the stop: not the stroke
    m = run(ctx(4.0), s["t"], s["u"], s["v"], a)
    assert metric(m, "peak_deceleration") == 200.0
    assert metric(m, "optimality_ratio") == 2.0


def test_energy_absorbed_fraction_with_external_force() -> None:
    """∫v dt over the stroke is 1/16 m (trapezoids are exact on a linear v); M = 2 kg, v0 = 4 m/s:
    impact energy 16 J + F_ext work 16 N · 1/16 m = 17 J; F_abs 136 N absorbs 8.5 J: a half."""
    s = constant_deceleration()
    n = s["t"].size
    F_abs = np.full(n, 136.0)
    F_abs[s["k"] > K_STOP] = 1e6  # after the stop (v = 0 there anyway, and outside the stroke)
    F_abs[s["k"] < 0] = 1e6
    F_ext = np.full(n, 16.0)
    m = run(ctx(4.0, mass=2.0), s["t"], s["u"], s["v"], s["a"], F_abs=F_abs, F_ext=F_ext)
    assert metric(m, "energy_absorbed_fraction") == pytest.approx(0.5, rel=1e-13)
    m = run(ctx(4.0, mass=2.0), s["t"], s["u"], s["v"], s["a"], F_abs=np.full(n, 256.0))
    assert metric(m, "energy_absorbed_fraction") == pytest.approx(1.0, rel=1e-13)


def test_rebound_is_the_largest_negative_velocity_after_the_stop() -> None:
    s = constant_deceleration(n_post=5)
    v = s["v"].copy()
    post = np.nonzero(s["k"] > K_STOP)[0]
    v[post] = [-0.3, -0.1, -0.2, 0.05, 0.0]
    m = run(ctx(4.0), s["t"], s["u"], v, s["a"])
    assert metric(m, "rebound_velocity") == 0.3
    v[post] = [0.0, 0.01, 0.0, 0.0, 0.0]
    assert metric(run(ctx(4.0), s["t"], s["u"], v, s["a"]), "rebound_velocity") == 0.0


def test_valve_switches_and_total_variation() -> None:
    """Only full-open <-> full-closed changes count (within 1 % of the span); mid openings are skipped."""
    s = constant_deceleration(n_rest=2, n_post=3)
    k = s["k"]
    span = HI - LO
    mid = 0.5 * (LO + HI)
    near_lo, not_lo = LO + 0.009 * span, LO + 0.011 * span
    near_hi, not_hi = HI - 0.009 * span, HI - 0.011 * span
    stroke_areas = [mid, LO, mid, near_hi, HI, mid, near_lo, HI, not_lo, HI, HI, LO, not_hi, LO]
    area = np.full(k.size, HI)
    first = np.nonzero(k == 0)[0][0]
    area[first:first + len(stroke_areas)] = stroke_areas
    area[k < 0] = [LO, HI]  # rest: dropped
    area[k > K_STOP] = [LO, HI, LO]  # after the stop: not counted
    m = run(ctx(4.0), s["t"], s["u"], s["v"], s["a"], area=area)
    # saturation states along the stroke: (mid) -1 (mid) +1 +1 (mid) -1 +1 (not_lo: mid) +1 +1 -1 (not_hi: mid)
    # -1, then HI to the stop: 5 changes
    assert metric(m, "valve_switches") == 5
    inside = area[(k >= 0) & (k <= K_STOP)]
    tv = sum(abs(inside[i + 1] - inside[i]) for i in range(inside.size - 1))
    assert metric(m, "valve_total_variation") == pytest.approx(tv, rel=1e-12)
    # hand count (in spans): mid->LO 0.5, LO->mid->near_hi->HI 1, HI->mid->near_lo 0.991, near_lo->HI 0.991,
    # HI->not_lo->HI 2 x 0.989, HI->LO 1, LO->not_hi->LO 2 x 0.989, LO->HI 1
    assert tv == pytest.approx(span * (0.5 + 1 + 0.991 + 0.991 + 2 * 0.989 + 1 + 2 * 0.989 + 1), rel=1e-12)


def test_constant_valve_has_no_switches() -> None:
    s = constant_deceleration()
    m = run(ctx(4.0), s["t"], s["u"], s["v"], s["a"], area=np.full(s["t"].size, HI))
    assert metric(m, "valve_switches") == 0 and metric(m, "valve_total_variation") == 0.0


# ---------------------------------------------------------------- the controlled stage (KOC reached)
# d = 0.1 m, v0 = 2 m/s. KOC level -a_opt = v²/(2 (d - u)):
#   k:      0      1      2        3      4      5      6      7
#   u:      0      0.02   0.04     0.06   0.08   0.09   0.095  0.096
#   v:      2      2      2        1      1      0.05   0.01   0
#   -a_opt: 20     25     100/3    12.5   25     0.125  0.01   NaN
# -a reaches 99 % of the KOC level first at k = 2; v <= 5 % v0 = 0.1 first at k = 5; stop (<= 0.01) at k = 6.
KOC_U = [0.0, 0.02, 0.04, 0.06, 0.08, 0.09, 0.095, 0.096]
KOC_V = [2.0, 2.0, 2.0, 1.0, 1.0, 0.05, 0.01, 0.0]
KOC_A = [-5.0, -10.0, -34.0, -12.5, -27.0, -1.0, -1.0, 0.0]
KOC_F = [0.0, 7.0, 100.0, 110.0, 90.0, 500.0, 500.0, 500.0]
KOC_DT = 1e-3


def koc_case(**kw: Any) -> Any:
    t = np.arange(8) * KOC_DT
    args = {"u": KOC_U, "v": KOC_V, "a": KOC_A, "F_abs": KOC_F} | kw
    return run(ctx(2.0, stroke=0.1), t, args["u"], args["v"], args["a"], F_abs=args["F_abs"])


def test_koc_acceleration_eq30() -> None:
    koc = koc_acceleration(np.array(KOC_U), np.array(KOC_V), 0.1)
    assert koc[:7] == pytest.approx([-20.0, -25.0, -100.0 / 3.0, -12.5, -25.0, -0.125, -0.01], rel=1e-12)
    assert math.isnan(koc[7])  # v = 0: not moving towards the end
    assert np.isnan(koc_acceleration(np.array([0.1, 0.2]), np.array([1.0, 1.0]), 0.1)).all()  # u >= d


def test_plateau_flatness_over_the_controlled_stage() -> None:
    """F_abs over k = 2..4 (KOC reached .. v <= 5 % v0, exclusive): (110 - 90) / 100."""
    m = koc_case()
    assert metric(m, "plateau_flatness") == pytest.approx(0.2, rel=1e-12)
    assert metric(m, "stop_time") == pytest.approx(6 * KOC_DT, rel=1e-12)


def test_tracking_error_over_the_controlled_stage() -> None:
    """a - a_opt on k = 2..4: -34 + 100/3 = -2/3, 0, -27 + 25 = -2."""
    m = koc_case()
    sq = (2.0 / 3.0) ** 2 + 0.0 + 4.0
    assert metric(m, "tracking_rms") == pytest.approx(math.sqrt(sq / 3.0), rel=1e-12)
    assert metric(m, "tracking_integral") == pytest.approx(sq * KOC_DT, rel=1e-12)


def test_controlled_stage_starts_where_koc_is_first_reached_within_tolerance() -> None:
    """-a just below 99 % of the level at k = 2 moves the start to k = 3 (the next reaching sample)."""
    a = list(KOC_A)
    a[2] = -(1.0 - KOC_REACHED_TOLERANCE) * (100.0 / 3.0) * (1.0 - 1e-9)
    a[3] = -12.5
    m = koc_case(a=a)
    # stage k = 3..4: F_abs 110, 90
    assert metric(m, "plateau_flatness") == pytest.approx(20.0 / 100.0, rel=1e-12)
    assert metric(m, "tracking_rms") == pytest.approx(math.sqrt((0.0 + 4.0) / 2.0), rel=1e-12)
    a[2] = -(1.0 - KOC_REACHED_TOLERANCE) * (100.0 / 3.0) * (1.0 + 1e-9)  # just above: back to k = 2
    f = [0.0, 7.0, 70.0, 110.0, 90.0, 500.0, 500.0, 500.0]
    m = koc_case(a=a, F_abs=f)
    assert metric(m, "plateau_flatness") == pytest.approx(40.0 / 90.0, rel=1e-12)


def test_controlled_stage_ends_at_five_percent_of_v0() -> None:
    v = list(KOC_V)
    v[4] = PLATEAU_VELOCITY_FRACTION * 2.0  # k = 4 now ends the stage: F_abs 100, 110
    m = koc_case(v=v, a=[-5.0, -10.0, -34.0, -12.5, -1.0, -1.0, -1.0, 0.0])
    assert metric(m, "plateau_flatness") == pytest.approx(10.0 / 105.0, rel=1e-12)


def test_koc_never_reached_leaves_no_plateau() -> None:
    m = koc_case(a=[-1e-3] * 7 + [0.0])  # below 99 % of every level, down to 0.01 m/s² at k = 6
    assert math.isnan(metric(m, "plateau_flatness"))


# ---------------------------------------------------------------- metrics.md on a real bottoming run
def test_bottoming_reports_the_residual_velocity_at_the_end_stop() -> None:
    from absorber_ros.scenario_file import load_scenario
    from absorber_ros.sim import simulate

    s = load_scenario("default", {"passive.area": 2e-5})
    r = simulate(s, "passive")
    assert metric(r.metrics, "bottomed") is True
    t, u, v = r.trace.t_rel, r.trace["u"], r.trace["v"]
    i = int(np.nonzero((t >= 0.0) & (u >= s.rig.stop_high))[0][0])
    f = (s.rig.stop_high - u[i - 1]) / (u[i] - u[i - 1])
    v_contact = v[i - 1] + f * (v[i] - v[i - 1])
    assert v_contact > 0.5 * s.impact.velocity
    assert metric(r.metrics, "stop_velocity") == pytest.approx(v_contact, rel=0.05)
