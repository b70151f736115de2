"""The feasible optimum (control.md): the lower bound every controller is compared against.

With full knowledge of the truth: keep the valve closed (``Av_min``) until the deceleration reaches
the Kinematic Optimality Condition level ``v²/(2 (d - u))`` (Eq. 30), then hold the total force
constant to ``u = d``. The plateau deceleration is the smallest peak any controller can reach.
The closed-valve phase is the plant's own full model (disturbances, heat exchange and leakage
included), integrated to tight tolerance by SciPy's DOP853 method with an event at the KOC crossing
(compiled, in one call: `physics._dop853`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from .params import Scenario
from .physics import _dop853_tableau as _dop
from .physics._dop853 import KOC
from .physics.gas import quasi_steady_ratio
from .physics.kernel import dop853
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


_TABLEAU = (_dop.A, _dop.B, _dop.C, _dop.E3, _dop.E5, _dop.D)
"""The DOP853 coefficients (SciPy's, `solve_ivp(method="DOP853")`), as `_dop853.koc_crossing_k` takes them."""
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


def closed_valve_crossing(model: FullModel, K: ModuleType | None = None) -> tuple[int, float, float, np.ndarray]:
    """The closed-valve phase of `model`'s scenario to the KOC crossing: SciPy's DOP853 (rtol 1e-11, atol 1e-14,
    steps of at most 0.1 ms) with its event location, in one call of the copy `K` of `physics._dop853` (default:
    the one `physics.kernel.dop853` picks). (how it ended, the crossing's time, the peak deceleration, the state
    at the crossing): `_dop853.koc_crossing_k`'s."""
    s = model.s
    lk = s.leakage
    has_leak = lk.area_between > 0.0 or lk.area_atmosphere > 0.0
    x0 = model.initial_state()
    x0[X_V] = s.impact.velocity
    xc = np.empty_like(x0)
    if K is None:
        K = dop853(model.custom is not None)
    how, tc, peak = K.koc_crossing_k(x0, s.control.duration_max, 1e-4, 1e-11, 1e-14, s.valve.area_min,
                                     s.impact.mass, s.rig.stroke, lk.time if has_leak else math.inf, model.P,
                                     model.custom, *_TABLEAU, xc)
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
