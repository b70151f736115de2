"""Passive baseline tuning: the constant valve area with the lowest peak that still stops within d."""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .control.base import ControllerConfig, PassiveController
from .metrics import STOP_VELOCITY_FRACTION
from .params import Scenario
from .passive_run import HIT, U, V, impact_state, kernel_run, run_constants, time_invariant, whole_run
from .physics._kernel import PASSIVE_COLUMNS
from .physics.kernel import unrefined
from .physics.plant import Plant
from .sim import run_loop, summarize


@dataclass(frozen=True)
class PassiveTuning:
    """Result of `tune_passive`."""

    area: float
    peak_deceleration: float
    optimality_ratio: float
    evaluations: int


def _peak(s: Scenario, area: float) -> tuple[float, bool, dict]:
    cfg = ControllerConfig.from_scenario(s)
    trace, _ = run_loop(s, PassiveController(cfg, area), timed=False)
    m = summarize(s, trace, "passive").to_dict()
    ok = (not m["bottomed"]) and m["stop_time"] is not None and m["stop_displacement"] <= s.rig.stroke
    return float(m["peak_deceleration"]), ok, m


def fast_path(s: Scenario) -> bool:
    """Whether `_admissible` reproduces `_peak`'s verdict bit for bit: a time-invariant truth
    (`passive_run.time_invariant`) and no dead time; an impact after the first step, or an ideal
    actuator (at t = 0 the valve would start from Av_min)."""
    p = Plant(s)
    return (time_invariant(s) and p.dead_steps <= 0.0
            and (p.impact_step >= 1 or s.valve.actuator.model == "ideal"))


def _rows(plant: Plant, area: float, buf: np.ndarray, P: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """u, v, hit of one passive run at `area` by the closed loop's stop rule (ideal sensors, constant area).
    The real run (`P` None) is a whole run (`passive_run.kernel_run`: an admissible one is kept, and is the
    scored run of that area); another parameter array `P` (the rough pass) changes the arithmetic and runs
    the same kernel into `buf`, unkept."""
    s = plant.s
    area = min(max(area, plant.lo), plant.hi)
    x = impact_state(plant)
    if P is None:
        rows, _ = kernel_run(plant, x, area, area, decide=True)
        return rows[:, U], rows[:, V], rows[:, HIT]
    R = run_constants(plant, area, buf.shape[0], int(round(s.control.post_stop / plant.dt)),
                      STOP_VELOCITY_FRACTION * s.impact.velocity, s.rig.stroke, True)
    n, _ = whole_run(plant.K, x, area, R, P, plant.model.custom, buf)
    return buf[:n, U], buf[:n, V], buf[:n, HIT]


def _outcome(s: Scenario, u: np.ndarray, v: np.ndarray, hit: np.ndarray) -> tuple[bool, float]:
    """A run's verdict (stops within the stroke, never touches an end stop) and its margin: v at its last
    step less v_stop, NaN for a run that stopped or hit and is inadmissible. Near the tuned area the margin
    is a smooth function of the area that changes sign there (a run creeps to its end at v ≈ v_stop, or
    crosses the stroke as v reaches it)."""
    v_stop = STOP_VELOCITY_FRACTION * s.impact.velocity
    stopped = np.nonzero(v <= v_stop)[0]
    margin = float(v[-1] - v_stop)
    if bool(hit.any()):
        return False, math.nan
    if stopped.size == 0:
        return False, margin
    if u[int(stopped[0])] <= s.rig.stroke:
        return True, margin
    return False, math.nan


def _admissible(plant: Plant, area: float, buf: np.ndarray) -> bool:
    """`_peak(s, area)[1]` in one kernel call: the closed loop's run length, stop and end-stop rules on
    the same arithmetic."""
    return _outcome(plant.s, *_rows(plant, area, buf, None))[0]


def _rough(plant: Plant, area: float, buf: np.ndarray, P: np.ndarray) -> tuple[bool, float]:
    """`_outcome` of the run at `area` on the parameter array `P` (the rough pass's cheaper arithmetic)."""
    return _outcome(plant.s, *_rows(plant, area, buf, P))


CACHE_SIZE = 256
_cache: OrderedDict[Any, tuple[float, int]] = OrderedDict()


def _ideal(s: Scenario) -> Scenario:
    return replace(s, sensors=type(s.sensors)(), control=replace(s.control, seed=0))


def tuned_area(s: Scenario, tol: float = 1e-9) -> float:
    """`tune_passive(s, tol).area` without the final scored run (what a campaign's `passive_tuned` needs)."""
    return _bisect(_ideal(s), tol)[0]


def tune_passive(s: Scenario, tol: float = 1e-9) -> PassiveTuning:
    """Bisection over [Av_min, Av_max] for the passive area with the lowest peak deceleration.

    A larger constant area lowers the peak until the object no longer stops within the stroke `d`,
    so the optimum is the largest admissible area. Sensors play no part (ideal ones are used, so
    the seed does not either): the area is cached per scenario without its sensors and seed.
    """
    s = _ideal(s)
    area, n = _bisect(s, tol)
    peak, _, m = _peak(s, area)
    return PassiveTuning(area, peak, float(m["optimality_ratio"]), n)


def _search(ok: Callable[[float], bool], lo: float, hi: float, tol: float) -> tuple[float, int, float]:
    """Bisection for the largest area `ok` admits (admissibility falls with the area): (area, verdicts
    taken, the smallest area found inadmissible)."""
    a, b = lo, hi
    n = 1
    if ok(b):
        return b, n, math.inf
    while b - a > tol:
        mid = 0.5 * (a + b)
        n += 1
        if ok(mid):
            a = mid
        else:
            b = mid
    return a, n + 1, b


def _node(target: float, lo: float, hi: float, tol: float) -> float:
    """The largest area the search over [lo, hi] can end on that is <= `target` (lo when none is)."""
    return _search(lambda area: area <= target, lo, hi, tol)[0]


def _next(area: float, lo: float, hi: float, tol: float) -> float:
    """The smallest area the search over [lo, hi] can end on or take a verdict at that is > `area`."""
    return _search(lambda x: x <= area, lo, hi, tol)[2]


def _guide(rough: Callable[[float], tuple[bool, float]], lo: float, hi: float, tol: float) -> tuple[float, float]:
    """`_search(verdict)`'s area and smallest inadmissible area for the verdicts of `rough` (verdict, margin),
    in fewer verdicts where the margin is smooth: between a kept admissible and inadmissible area whose
    margins have opposite signs, the next area is the node nearest to where the margin, interpolated
    linearly, is zero (the Illinois variant of regula falsi: the margin of an end kept twice in a row is
    halved), else the bisection node. Both are nodes of the search over [lo, hi], so it ends on two
    adjacent ones, where bisection on a monotone `rough` would."""
    ok, g_b = rough(hi)
    if ok:
        return hi, math.inf
    a, b, g_a, kept = lo, hi, math.nan, 0
    while True:
        above = _next(a, lo, hi, tol)
        if above >= b:
            return a, b
        x = a + (b - a) * g_a / (g_a - g_b) if g_a <= 0.0 < g_b else 0.5 * (a + b)
        below, up = _node(x, lo, hi, tol), _next(x, lo, hi, tol)
        area = below if x - below <= up - x else up
        if area <= a:
            area = above
        elif area >= b:
            area = _node(math.nextafter(b, -math.inf), lo, hi, tol)
        ok, g = rough(area)
        if ok:
            a, g_a = area, g
            g_b *= 0.5 if kept == 1 else 1.0
            kept = 1
        else:
            b, g_b = area, g
            g_a *= 0.5 if kept == -1 else 1.0
            kept = -1


def _gallop(ok: Callable[[float], bool], known: list[float], lo: float, hi: float, tol: float) -> None:
    """While `known` (largest area found admissible, smallest found inadmissible) has one side only, take
    `ok` 1, 2, 4, ... of the search's last cells beyond it, towards the missing side."""
    cell = _search(lambda area: False, lo, hi, tol)[2] - lo
    m = 1
    while math.isinf(known[0]) != math.isinf(known[1]):
        if math.isinf(known[0]):
            area = _node(known[1] - (m - 0.5) * cell, lo, hi, tol)
            if area <= lo:
                return
        else:
            area = _node(known[0] + (m + 0.5) * cell, lo, hi, tol)
            if area <= known[0]:
                return
        ok(area)
        m *= 2


def _bisect(s: Scenario, tol: float, fast: bool | None = None) -> tuple[float, int]:
    """The largest admissible area (to `tol`) and the number of verdicts the search counts.

    On the fast path the search runs first on the unrefined kernel (`kernel.unrefined`, ~20x cheaper
    near the tuned area, where the object creeps with p1 ≈ p2); its last bracket [a, b] is then decided
    with the real arithmetic, and the real search takes every verdict that these (and its own) imply:
    an area below one found admissible is admissible, one above an inadmissible one is not
    (admissibility falls with the area). When the rough bracket is off (both real verdicts on one side),
    `_gallop` finds the other side first, so the real search only bisects what lies between. It ends on
    the area bisection alone would, with two real verdicts when the rough bracket is right, two or three
    when it is a cell off, and about 2 log2 k more when it is k cells off."""
    key = (s, tol)
    cached = fast is None
    hit = _cache.get(key) if cached else None
    if hit is not None:
        _cache.move_to_end(key)
        return hit
    if fast is None:
        fast = fast_path(s)
    lo, hi = s.valve.area_min, s.valve.area_max
    if fast:
        plant = Plant(s)
        buf = np.empty((int(math.ceil(s.control.duration_max / s.control.step)), len(PASSIVE_COLUMNS)))
        rough = unrefined(plant.P)
        a_r, b_r = _guide(lambda area: _rough(plant, area, buf, rough), lo, hi, tol)
        known = [-math.inf, math.inf]  # largest area found admissible, smallest found inadmissible

        def ok(area: float) -> bool:
            if area <= known[0]:
                return True
            if area >= known[1]:
                return False
            verdict = _admissible(plant, area, buf)
            known[0 if verdict else 1] = area
            return verdict

        for area in (a_r, b_r):
            if lo < area <= hi:
                ok(area)
        _gallop(ok, known, lo, hi, tol)
    else:
        def ok(area: float) -> bool:
            return _peak(s, area)[1]
    area, n, _ = _search(ok, lo, hi, tol)
    res = (area, n)
    if cached:
        _cache[key] = res
        if len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return res
