"""How a run is judged (metrics.md): one pure function of the sampled truth, shared by every path.

In-process runs, live ROS 2 runs and runs reconstructed from MCAP all call `compute_metrics` on
the same arrays (one sample per control step), so their numbers compare exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .oracle import OracleResult
from .summary import Metrics, json_clean

STOP_VELOCITY_FRACTION = 0.005
"""The object counts as stopped once v <= 0.5 % of v0 (a passive orifice lets it creep on)."""
KOC_REACHED_TOLERANCE = 0.01
"""The controlled stage starts where the deceleration first comes within 1 % of the KOC level."""
PLATEAU_VELOCITY_FRACTION = 0.05
"""The constant-force stage ends once v <= 5 % of v0, where the KOC's (d - u) divisor degenerates."""


@dataclass(frozen=True)
class MetricsContext:
    """What the metrics need besides the samples: the truth's stroke, mass, impact and oracle."""

    stroke: float
    mass: float
    velocity: float
    area_min: float
    area_max: float
    oracle: OracleResult
    stop_high: float | None = None
    """Where the end stop is (`rig.stop_high`): a bottomed run's `stop_velocity` is the velocity there."""


def koc_acceleration(u: np.ndarray, v: np.ndarray, d: float) -> np.ndarray:
    """a_opt = -v² / (2 (d - u)) (Eq. 30), NaN where the object is not moving towards d."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = -(v * v) / (2.0 * (d - u))
    out[(v <= 0.0) | (u >= d)] = np.nan
    return out


def _trapz(y: np.ndarray, x: np.ndarray) -> float:
    if y.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(x)))


def _no_impact(ctx: MetricsContext, bottomed: bool) -> Metrics:
    """A run that ended before the impact (aborted at rest): nothing to judge, every number NaN."""
    nan = math.nan
    opt = ctx.oracle.plateau_deceleration
    return Metrics(peak_deceleration=nan, peak_deceleration_g=nan, max_displacement=nan, stroke_used=nan,
                   stop_time=None, stop_displacement=nan, stop_velocity=nan, bottomed=bool(bottomed),
                   energy_absorbed_fraction=nan, feasible_optimum_deceleration=opt, feasible=ctx.oracle.feasible,
                   feasibility_note=ctx.oracle.note, optimality_ratio=nan, tracking_rms=nan, tracking_integral=nan,
                   plateau_flatness=nan, valve_total_variation=0.0, valve_switches=0, rebound_velocity=nan)


def _contact_velocity(u: np.ndarray, v: np.ndarray, stop_high: float) -> float:
    """The velocity at which the piston reached the end stop, interpolated between the samples around it."""
    hit = np.nonzero(u >= stop_high)[0]
    if not hit.size:
        return math.nan
    i = int(hit[0])
    if i == 0:
        return float(v[0])
    f = (stop_high - u[i - 1]) / (u[i] - u[i - 1])
    return float(v[i - 1] + f * (v[i] - v[i - 1]))


def compute_metrics(
    ctx: MetricsContext,
    t: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    F_abs: np.ndarray,
    F_ext: np.ndarray,
    area: np.ndarray,
    bottomed: bool,
) -> Metrics:
    """Metrics of one run from per-step samples; `t` is the time from the impact (samples with t < 0 are rest)."""
    t, u, v, a = (np.asarray(x, dtype=float) for x in (t, u, v, a))
    F_abs, F_ext, area = (np.asarray(x, dtype=float) for x in (F_abs, F_ext, area))
    after = t >= 0.0
    t, u, v, a, F_abs, F_ext, area = (x[after] for x in (t, u, v, a, F_abs, F_ext, area))
    d, M, v0 = ctx.stroke, ctx.mass, ctx.velocity
    n = t.size
    if n == 0:
        return _no_impact(ctx, bottomed)
    stopped_idx = np.nonzero((v <= STOP_VELOCITY_FRACTION * v0) & (t > 0.0))[0]
    i_stop = int(stopped_idx[0]) if stopped_idx.size else n - 1
    stroke = slice(0, i_stop + 1)
    peak = float(np.max(-a[stroke])) if n else math.nan
    opt = ctx.oracle.plateau_deceleration
    e_imp = 0.5 * M * v0 * v0 + _trapz(F_ext[stroke] * v[stroke], t[stroke])
    absorbed = _trapz(F_abs[stroke] * v[stroke], t[stroke]) / e_imp if e_imp > 0 else math.nan
    koc = koc_acceleration(u, v, d)
    reached = np.nonzero(-a[stroke] >= -(1.0 - KOC_REACHED_TOLERANCE) * koc[stroke])[0]
    i_sw = int(reached[0]) if reached.size else i_stop
    plateau_end = np.nonzero((v <= PLATEAU_VELOCITY_FRACTION * v0) & (np.arange(n) >= i_sw))[0]
    i_pe = int(plateau_end[0]) if plateau_end.size else i_stop
    ctrl = slice(i_sw, max(i_pe, i_sw + 1))
    err = (a - koc)[ctrl]
    err = err[np.isfinite(err)]
    tracking_rms = float(np.sqrt(np.mean(err * err))) if err.size else math.nan
    tracking_int = float(np.sum(err * err) * (t[1] - t[0])) if err.size and n > 1 else math.nan
    fp = F_abs[ctrl]
    flat = float((fp.max() - fp.min()) / fp.mean()) if fp.size > 1 and fp.mean() != 0 else math.nan
    ar = area[stroke]
    tv = float(np.sum(np.abs(np.diff(ar)))) if ar.size > 1 else 0.0
    span = ctx.area_max - ctx.area_min
    sat = np.where(ar >= ctx.area_max - 0.01 * span, 1, np.where(ar <= ctx.area_min + 0.01 * span, -1, 0))
    sat = sat[sat != 0]
    switches = int(np.count_nonzero(np.diff(sat))) if sat.size > 1 else 0
    post = v[i_stop:] if stopped_idx.size else np.zeros(0)
    rebound = float(max(0.0, -post.min())) if post.size else 0.0
    max_u = float(np.max(u)) if n else math.nan
    return Metrics(
        peak_deceleration=peak,
        peak_deceleration_g=peak / 9.80665,
        max_displacement=max_u,
        stroke_used=max_u / d,
        stop_time=float(t[i_stop]) if stopped_idx.size else None,
        stop_displacement=float(u[i_stop]),
        stop_velocity=_contact_velocity(u, v, ctx.stop_high) if bottomed and ctx.stop_high is not None
        else float(v[i_stop]),
        bottomed=bool(bottomed),
        energy_absorbed_fraction=absorbed,
        feasible_optimum_deceleration=opt,
        feasible=ctx.oracle.feasible,
        feasibility_note=ctx.oracle.note,
        optimality_ratio=peak / opt if opt > 0 else math.nan,
        tracking_rms=tracking_rms,
        tracking_integral=tracking_int,
        plateau_flatness=flat,
        valve_total_variation=tv,
        valve_switches=switches,
        rebound_velocity=rebound,
    )


__all__ = ["KOC_REACHED_TOLERANCE", "STOP_VELOCITY_FRACTION", "MetricsContext", "compute_metrics", "json_clean",
           "koc_acceleration"]
