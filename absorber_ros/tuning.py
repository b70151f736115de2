"""Passive baseline tuning: the constant valve area with the lowest peak that still stops within d."""

from __future__ import annotations

from dataclasses import dataclass, replace

from .control.base import ControllerConfig, PassiveController
from .params import Scenario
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


def tune_passive(s: Scenario, tol: float = 1e-9) -> PassiveTuning:
    """Bisection over [Av_min, Av_max] for the passive area with the lowest peak deceleration.

    A larger constant area lowers the peak until the object no longer stops within the stroke `d`,
    so the optimum is the largest admissible area. Sensors play no part (ideal ones are used).
    """
    s = replace(s, sensors=type(s.sensors)())
    a, b = s.valve.area_min, s.valve.area_max
    peak, ok, m = _peak(s, b)
    n = 1
    if not ok:
        while b - a > tol:
            mid = 0.5 * (a + b)
            n += 1
            if _peak(s, mid)[1]:
                a = mid
            else:
                b = mid
        peak, ok, m = _peak(s, a)
        n += 1
        b = a
    return PassiveTuning(b, peak, float(m["optimality_ratio"]), n)
