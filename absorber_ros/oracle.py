"""The feasible optimum (control.md): the lower bound every controller is compared against.

With full knowledge of the truth: keep the valve closed (``Av_min``) until the deceleration reaches
the Kinematic Optimality Condition level ``v²/(2 (d - u))`` (Eq. 30), then hold the total force
constant to ``u = d``. The plateau deceleration is the smallest peak any controller can reach.
The closed-valve phase is the plant's own full model (disturbances, force pulses, heat exchange and leakage
included; not a second impact), integrated by the plant's own RK4 step in fine fixed steps split at the
right-hand side's jumps, with the KOC crossing located inside its step (compiled, in one call:
`physics._closed_valve`, which says why not `solve_ivp`). `STEP` makes it agree with SciPy's DOP853 at rtol 1e-11
to about 1e-11: the golden runs hold the plateau deceleration to 1e-9.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from .params import Scenario
from .physics._closed_valve import KOC
from .physics.gas import quasi_steady_ratio
from .physics.kernel import closed_valve
from .physics.model import X_T2, X_U, X_V, FullModel


@dataclass(frozen=True)
class OracleResult:
    """The feasible optimum of one scenario's truth."""

    plateau_deceleration: float
    """-a on the plateau, m/s² (positive)."""
    switch_time: float
    """Time from the impact at which the closed-valve force reaches the KOC level, s."""
    switch_displacement: float
    switch_velocity: float
    feasible: bool
    """False when the plateau needs less pneumatic force than a fully open valve can give."""
    note: str


STEP = 5e-6
"""The closed-valve phase's largest RK4 step, s (see `closed_valve_crossing`)."""
CACHE_SIZE = 1024
_cache: OrderedDict[Any, OracleResult] = OrderedDict()


def truth_key(s: Scenario) -> tuple[Any, ...]:
    """What the feasible optimum depends on: the truth's physics and the run's length, not the
    sensors, seed, strategy, controller settings or passive area."""
    return (s.gas, s.rig, s.impact, s.disturbance, s.valve, s.leakage, s.heat, s.control.duration_max)


def feasible_optimum(s: Scenario) -> OracleResult:
    """Plateau deceleration of 'closed valve until the KOC level, then constant force to u = d'.

    Cached per `truth_key` (the last `CACHE_SIZE` scenarios): a campaign runs every strategy and
    seed of a scenario, and the result is a frozen object."""
    key = truth_key(s)
    hit = _cache.get(key)
    if hit is not None:
        _cache.move_to_end(key)
        return hit
    res = _solve(s)
    _cache[key] = res
    if len(_cache) > CACHE_SIZE:
        _cache.popitem(last=False)
    return res


def breaks(s: Scenario) -> np.ndarray:
    """Where the closed-valve right-hand side jumps, in (0, duration_max), sorted: the leakage's onset and the
    force pulses' edges (`_closed_valve.koc_crossing_k` ends a step at each)."""
    lk, t_end = s.leakage, s.control.duration_max
    ts = [lk.time] if (lk.area_between > 0.0 or lk.area_atmosphere > 0.0) else []
    for p in s.impact.pulses:
        ts += [p.time, p.time + p.duration]
    return np.array(sorted({t for t in ts if 0.0 < t < t_end}), dtype=float)


def closed_valve_crossing(model: FullModel, K: ModuleType | None = None,
                          step: float = STEP) -> tuple[int, float, float, np.ndarray]:
    """The closed-valve phase of `model`'s scenario to the KOC crossing, the stop or the run's end, in RK4 steps
    of at most `step` (one call of the copy `K` of `physics._closed_valve`; default: the one
    `physics.kernel.closed_valve` picks). (how it ended, the event's time, the peak deceleration, the state
    at the event): `_closed_valve.koc_crossing_k`'s."""
    s = model.s
    lk = s.leakage
    has_leak = lk.area_between > 0.0 or lk.area_atmosphere > 0.0
    x0 = model.initial_state()
    x0[X_V] = s.impact.velocity
    xc = np.empty_like(x0)
    if K is None:
        K = closed_valve(model.custom is not None)
    how, tc, peak = K.koc_crossing_k(x0, s.control.duration_max, step, s.valve.area_min, s.impact.mass,
                                     s.rig.stroke, breaks(s), lk.time if has_leak else math.inf, model.P,
                                     model.custom, xc)
    return int(how), float(tc), float(peak), xc


def _solve(s: Scenario) -> OracleResult:
    model = FullModel(s)
    how, tc, peak, xc = closed_valve_crossing(model)
    if how != KOC:
        # the closed valve alone stops the object before the KOC level: the closed valve is optimal
        return OracleResult(peak, math.nan, math.nan, math.nan, True,
                            "closed valve stops the object before the KOC level is reached")
    d = s.rig.stroke
    uc, vc = float(xc[X_U]), float(xc[X_V])
    a_plat = vc * vc / (2.0 * (d - uc))
    feasible, note = _check_plateau(s, model, tc, uc, vc, a_plat, float(xc[X_T2]))
    return OracleResult(a_plat, tc, uc, vc, feasible, note)


def _check_plateau(s: Scenario, model: FullModel, tc: float, uc: float, vc: float, a_plat: float,
                   T2: float) -> tuple[bool, str]:
    """Quasi-steady necessary condition: the plateau's pneumatic force must not be below what the
    fully open valve leaves at that velocity (with chamber 2 at no less than its rest pressure)."""
    g = model.gas
    r = s.rig
    M, d = s.impact.mass, s.rig.stroke
    hi = s.valve.area_max
    p2 = r.p02
    worst = math.inf
    for frac in np.linspace(0.0, 0.95, 40):
        u = uc + frac * (d - uc)
        v = math.sqrt(max(vc * vc - 2.0 * a_plat * (u - uc), 0.0))
        t = tc + (vc - v) / a_plat
        F_req = M * a_plat - model.dist_force(t, u, v)
        psi_needed = r.A2 * v / (hi * math.sqrt(g.R * T2))
        q = quasi_steady_ratio(psi_needed, g, model.K)
        F_min = p2 * (r.A2 - q * r.A1)
        worst = min(worst, F_req - F_min)
        if F_req < F_min:
            return False, (
                f"not reachable: at u = {u * 1e3:.1f} mm the plateau needs a pneumatic force of {F_req:.1f} N "
                f"but a valve open to Av_max = {hi * 1e6:.1f} mm^2 leaves at least {F_min:.1f} N"
            )
    return True, f"reachable (pneumatic force margin {worst:.1f} N over the plateau)"
