"""The one source of the rig's equations (Eqs. 1-10 and the extensions), on floats and arrays.

This file is imported twice (see `kernel.py`): as plain Python, and as a numba-compiled copy in
which every function is jitted. Both run the same code; user force laws only run in the Python copy
(through `custom_force`, given the law as the argument `law`, None for none). Parameters come in
one float array `P` (built by `kernel.pack`: the record `PLANT`, read by name through `params_k`, then the
pulses). The state `x` has 13 entries (see `model.py`).
"""

import math

import numpy as np

from ..trace import ROW_COLUMNS, SAMPLE_COLUMNS, TRUTH_COLUMNS
from .records import Record, view_k

PLANT = Record("PlantParameters", "R cv cp qcr cpsi e1 e2 psimax A1 A2 h01 h02 k c fc veps shi slo ks cs lb la"
                                   " patm tatm heat tw per1 per2 act tau rate leakt hasleak sect secm secv fine split"
                                   " npulse", constant=True)
"""The head of `P` (`kernel.pack`), read by name (`params_k`): the gas (R, cv, cp and the valve law's constants),
the geometry, the disturbance (stiffness, damping, friction and its velocity scale) and the end stops (positions,
stiffness, damping), the leakage (areas between the chambers and to the atmosphere, its pressure and temperature)
and the heat exchange (coefficient, wall temperature, perimeters), the actuator (0 ideal, 1 lag, 2 rate; τ, rate
limit), when the leakage starts and whether there is any, the second impact (time or -1, mass, velocity), the
near-q = 1 refinement (ratio, split), the number of pulses."""
PLANT_DTYPE = PLANT.dtype
P_PULSE0 = PLANT.size
"""Pulses follow the head as (start, duration, force, half_sine) quadruples."""

def params_k(P):
    """The head of `P` by name (`PLANT`: a view, no copy; the pulses follow it in `P`). Given the head already
    (what a kernel hands the helpers that read only it), the head itself."""
    return view_k(P, PLANT_DTYPE)


def custom_force(t, u, v, law):
    """User-supplied disturbance force `law(t, u, v)` (N), or 0 for None; the compiled copy replaces
    this by zero (it is only given None: scenarios with a law run the Python copy)."""
    return 0.0 if law is None else float(law(t, u, v))


def psi_k(q, qcr, cpsi, e1, e2, psimax):
    """Flow function Ψ(q) of Eq. 2, constant below the critical ratio (choked)."""
    if q <= qcr:
        return psimax
    if q >= 1.0:
        return 0.0
    val = cpsi * (q**e1 - q**e2)
    return math.sqrt(val) if val > 0.0 else 0.0


def flow_k(area, pa, Ta, pb, Tb, R, qcr, cpsi, e1, e2, psimax):
    """Signed mass flow from side a to side b (Eq. 2) and the upstream temperature."""
    if area <= 0.0 or pa == pb:
        return 0.0, (Ta if pa >= pb else Tb)
    if pa > pb:
        return area * psi_k(pb / pa, qcr, cpsi, e1, e2, psimax) * pa / math.sqrt(R * Ta), Ta
    return -area * psi_k(pa / pb, qcr, cpsi, e1, e2, psimax) * pb / math.sqrt(R * Tb), Tb


def area_k(mdot, p_up, T_up, p_dn, R, qcr, cpsi, e1, e2, psimax):
    """Valve area that passes `mdot` from the upstream to the downstream side (Eq. 53, Eq. 2 inverted)."""
    ps = psi_k(p_dn / p_up, qcr, cpsi, e1, e2, psimax) if p_up > 0.0 else 0.0
    if ps <= 0.0:
        return math.inf if mdot > 0.0 else 0.0
    return mdot * math.sqrt(R * T_up) / (ps * p_up)


def quasi_steady_k(psi_needed, qcr, cpsi, e1, e2, psimax):
    """Largest q = p_dn/p_up on the subsonic branch with Ψ(q) = `psi_needed` (q_cr when it chokes, 1 for no
    flow), by 60 bisections of Eq. 2's flow function (`gas.quasi_steady_ratio`)."""
    if psi_needed >= psimax:
        return qcr
    if psi_needed <= 0.0:
        return 1.0
    lo, hi = qcr, 1.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if psi_k(mid, qcr, cpsi, e1, e2, psimax) > psi_needed:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def command_at(p, s):
    """A valve command's opening at fraction `s` of its step (`ValveCommand.at`): the samples `p`
    equally spaced and joined linearly, `s` clamped to [0, 1]."""
    n = len(p)
    if n == 1:
        return p[0]
    x = min(max(s, 0.0), 1.0) * (n - 1)
    i = min(int(x), n - 2)
    return p[i] + (p[i + 1] - p[i]) * (x - i)


def flow_p(area, pa, Ta, pb, Tb, P):
    p = params_k(P)
    return flow_k(area, pa, Ta, pb, Tb, p.R, p.qcr, p.cpsi, p.e1, p.e2, p.psimax)


def dist_k(t, u, v, P, law):
    """F_dist = k u + c v + Fc tanh(v / v_eps) + user law (N)."""
    p = params_k(P)
    f = p.k * u + p.c * v
    if p.fc != 0.0:
        f += p.fc * math.tanh(v / p.veps)
    return f + custom_force(t, u, v, law)


def ext_k(t, P):
    """F_ext(t) from the pulses (N), t from the impact."""
    p = params_k(P)
    total = 0.0
    for i in range(int(p.npulse)):
        j = P_PULSE0 + 4 * i
        t0, dur, force = P[j], P[j + 1], P[j + 2]
        if t0 <= t < t0 + dur:
            total += force * math.sin(math.pi * (t - t0) / dur) if P[j + 3] > 0.0 else force
    return total


def stop_k(u, v, P):
    """Contact force of the end stops (only pushes back)."""
    p = params_k(P)
    if u > p.shi:
        return max(0.0, p.ks * (u - p.shi) + p.cs * v)
    if u < p.slo:
        return min(0.0, p.ks * (u - p.slo) + p.cs * v)
    return 0.0


def pressures_k(x, P):
    p = params_k(P)
    R = p.R
    u = x[0]
    return (x[2] * R * x[4] / (p.A1 * (p.h01 + u)), x[3] * R * x[5] / (p.A2 * (p.h02 - u)))


def rhs_k(t, x, area, mass, leak, P, law):
    """dx/dt of the full model (Eqs. 1-10, open-system energy balance Eqs. 4-5)."""
    out = np.empty(13)
    rhs_into(t, x, area, mass, leak, P, law, out)
    return out


def rhs_into(t, x, area, mass, leak, P, law, out):
    """`rhs_k` written into `out` (what the integrator calls: no array per evaluation)."""
    p = params_k(P)
    R, cv, cp = p.R, p.cv, p.cp
    u, v, m1, m2, T1, T2 = x[0], x[1], x[2], x[3], x[4], x[5]
    A1, A2 = p.A1, p.A2
    L1 = p.h01 + u
    L2 = p.h02 - u
    p1 = m1 * R * T1 / (A1 * L1)
    p2 = m2 * R * T2 / (A2 * L2)
    a_between = area + (p.lb if leak else 0.0)
    q21, T_up = flow_p(a_between, p2, T2, p1, T1, p)
    dm1 = q21
    dm2 = -q21
    h1 = cp * T_up * q21
    h2 = -h1
    H_out = 0.0
    m_out = 0.0
    if leak and p.la > 0.0:
        q1a, T1u = flow_p(p.la, p1, T1, p.patm, p.tatm, p)
        q2a, T2u = flow_p(p.la, p2, T2, p.patm, p.tatm, p)
        dm1 -= q1a
        dm2 -= q2a
        h1 -= cp * T1u * q1a
        h2 -= cp * T2u * q2a
        H_out = cp * (T1u * q1a + T2u * q2a)
        m_out = q1a + q2a
    Q1 = 0.0
    Q2 = 0.0
    if p.heat > 0.0:
        Q1 = p.heat * (2.0 * A1 + p.per1 * L1) * (p.tw - T1)
        Q2 = p.heat * (2.0 * A2 + p.per2 * L2) * (p.tw - T2)
    F_pneu = p2 * A2 - p1 * A1
    F_dist = dist_k(t, u, v, p, law)
    F_ext = ext_k(t, P)
    F_stop = stop_k(u, v, p)
    out[0] = v
    out[1] = (F_ext - F_pneu - F_dist - F_stop) / mass
    out[2] = dm1
    out[3] = dm2
    out[4] = (h1 + Q1 - p1 * A1 * v - cv * T1 * dm1) / (m1 * cv)
    out[5] = (h2 + Q2 + p2 * A2 * v - cv * T2 * dm2) / (m2 * cv)
    out[6] = F_dist * v
    out[7] = F_ext * v
    out[8] = F_pneu * v
    out[9] = Q1 + Q2
    out[10] = F_stop * v
    out[11] = H_out
    out[12] = m_out


def forces_k(t, x, area, mass, leak, P, law):
    """(F_pneu, F_dist, F_ext, F_stop, p1, p2, a) at one instant."""
    p = params_k(P)
    p1, p2 = pressures_k(x, p)
    u, v = x[0], x[1]
    F_pneu = p2 * p.A2 - p1 * p.A1
    F_dist = dist_k(t, u, v, p, law)
    F_ext = ext_k(t, P)
    F_stop = stop_k(u, v, p)
    return F_pneu, F_dist, F_ext, F_stop, p1, p2, (F_ext - F_pneu - F_dist - F_stop) / mass


def rk4_k(t, x, h, a0, am, a1, mass, leak, P, law, w):
    """One classical RK4 step, valve area at the start, middle and end of the step, written into `x` (and
    returned); `w` (5 x 13) holds the slopes and the stage state. Element by element, the same operations as
    the array form x + (h / 6) (k1 + 2 (k2 + k3) + k4), without an array per operation or per step."""
    n = x.shape[0]
    k1, k2, k3, k4, y = w[0], w[1], w[2], w[3], w[4]
    hh = 0.5 * h
    rhs_into(t, x, a0, mass, leak, P, law, k1)
    for i in range(n):
        y[i] = x[i] + hh * k1[i]
    rhs_into(t + 0.5 * h, y, am, mass, leak, P, law, k2)
    for i in range(n):
        y[i] = x[i] + hh * k2[i]
    rhs_into(t + 0.5 * h, y, am, mass, leak, P, law, k3)
    for i in range(n):
        y[i] = x[i] + h * k3[i]
    rhs_into(t + h, y, a1, mass, leak, P, law, k4)
    c = h / 6.0
    for i in range(n):
        x[i] = x[i] + c * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
    return x


def step_k(t0, x, area, targets, n_sub, h, mass, second_pending, P, law):
    """Integrate one control step of `n_sub` RK4 sub-steps from time t0 (from the impact).

    `targets` holds the commanded area at every half sub-step (2 n_sub + 1 values, dead time and
    limits applied); the actuator (ideal, lag, rate limit) acts inside. Sub-steps where p1 ≈ p2
    (Ψ ~ sqrt(1 - q), RK4 loses its order) are split `P_SPLIT` times. `x` is advanced in place. Returns it, the
    area at the end, the mass, whether the second impact is still pending, and whether an end stop
    was touched.
    """
    p = params_k(P)
    act = int(p.act)
    bottomed = False
    split = int(p.split)
    w = np.empty((5, x.shape[0]))
    for j in range(n_sub):
        ts = t0 + j * h
        if second_pending and ts >= p.sect - 1e-12:
            if p.secm > 0.0:
                x[1] = (mass * x[1] + p.secm * p.secv) / (mass + p.secm)
                mass += p.secm
            else:
                x[1] += p.secv
            second_pending = False
        tg0, tgm, tg1 = targets[2 * j], targets[2 * j + 1], targets[2 * j + 2]
        if act == 0:
            a0, am, a1 = tg0, tgm, tg1
        elif act == 1:
            e = math.exp(-0.5 * h / p.tau)
            a0, am, a1 = area, tgm + (area - tgm) * e, tgm + (area - tgm) * e * e
        else:
            dmax = p.rate * h
            diff = tgm - area
            a0 = area
            am = area + max(-0.5 * dmax, min(0.5 * dmax, diff))
            a1 = area + max(-dmax, min(dmax, diff))
        leak = p.hasleak > 0.0 and ts >= p.leakt
        p1, p2 = pressures_k(x, p)
        if abs(p1 - p2) < p.fine * max(p1, p2) and (a0 > 0.0 or a1 > 0.0 or leak):
            hf = h / split
            for i in range(split):
                s0 = i / split
                s1 = (i + 1) / split
                x = rk4_k(ts + i * hf, x, hf, a0 + (a1 - a0) * s0, a0 + (a1 - a0) * 0.5 * (s0 + s1),
                          a0 + (a1 - a0) * s1, mass, leak, P, law, w)
        else:
            x = rk4_k(ts, x, h, a0, am, a1, mass, leak, P, law, w)
        area = a1
        if x[0] >= p.shi or x[0] <= p.slo:
            bottomed = True
    return x, area, mass, second_pending, bottomed


def targets_k(k, dt, h, n_sub, lo, hi, prof, targets):
    """The commanded area at every half sub-step of step `k` (2 n_sub + 1 values, clamped to [lo, hi]) into
    `targets`, for the command samples `prof` and no dead time (`Plant.step`'s targets)."""
    n = 2 * n_sub + 1
    if prof.shape[0] == 1:
        a = min(max(prof[0], lo), hi)
        for j in range(n):
            targets[j] = a
        return
    t0, half = k * dt, 0.5 * h
    for j in range(n):
        targets[j] = min(max(command_at(prof, (t0 + j * half - k * dt) / dt), lo), hi)


N_ADVANCE = 19
"""Length of `advance_k`'s output: the trace's 15 truth columns (`trace.TRUTH_COLUMNS`: t, u, v, a, p1, p2, T1,
T2, m1, m2, Av, F_pneu, F_dist, F_ext, F_abs), then F_stop, the mass, second impact pending, end stop hit."""
ADVANCE = Record("AdvanceConstants", "dt impact h lo hi nsub")
"""`advance_k`'s constants `C` (`Plant.advance_constants`): control step, impact time, sub-step, valve limits,
number of sub-steps."""
STATE = Record("AdvanceState", "area mass pending")
"""`advance_k`'s state `st` besides x: valve area, mass, second impact pending (1.0 or 0.0)."""
ADVANCE_DTYPE, STATE_DTYPE = ADVANCE.dtype, STATE.dtype


def advance_k(k, x, st, prof, targets, C, P, law, out):
    """Control step `k` after the impact as `Plant.step` takes it, in one call: the targets from the command
    samples `prof` (no dead time: each half sub-step's opening, clamped to the valve's limits; with an empty
    `prof` `targets` is used as given), `step_k` (the new state written into `x` and `st`), then the truth at
    the step's end into `out` (layout: `N_ADVANCE`). Few arguments: each costs the caller's dispatch."""
    p = params_k(P)
    ac = view_k(C, ADVANCE_DTYPE)
    sa = view_k(st, STATE_DTYPE)
    dt, n_sub, h = ac.dt, int(ac.nsub), ac.h
    if prof.shape[0] > 0:
        targets_k(k, dt, h, n_sub, ac.lo, ac.hi, prof, targets)
    _, area, mass, pending, hit = step_k(k * dt - ac.impact, x, sa.area, targets, n_sub, h, sa.mass,
                                         sa.pending > 0.0, P, law)
    sa.area, sa.mass, sa.pending = area, mass, 1.0 if pending else 0.0
    t1 = (k + 1) * dt
    t = t1 - ac.impact
    leak = p.hasleak > 0.0 and t >= p.leakt
    F_pneu, F_dist, F_ext, F_stop, p1, p2, a = forces_k(t, x, area, mass, leak, P, law)
    out[0] = t1
    out[1] = x[0]
    out[2] = x[1]
    out[3] = a
    out[4] = p1
    out[5] = p2
    out[6] = x[4]
    out[7] = x[5]
    out[8] = x[2]
    out[9] = x[3]
    out[10] = area
    out[11] = F_pneu
    out[12] = F_dist
    out[13] = F_ext
    out[14] = F_pneu + F_dist + F_stop
    out[15] = F_stop
    out[16] = mass
    out[17] = 1.0 if pending else 0.0
    out[18] = 1.0 if hit else 0.0


def stop_rule_k(k, t, v, stop_at, rule):
    """The run's stop rule (metrics.md), the one copy every run loop applies: step `k` ended at time `t` with
    velocity `v`; `rule` = (impact time, v_stop, n_post, n_max) (`impact_run.StopRule`, a tuple in that order).
    The first step that ends after the impact with v <= v_stop is the stop's (`stop_at`, -1: not yet); the run
    ends `n_post` steps after it, or with step `n_max` - 1. Returns (stop_at, whether the run ends with step `k`).
    Called by the per-step loop (`StopRule.after`, `ImpactRun.drive`: this plain-Python copy) and by the compiled
    spans (`control._kernel.ipc_span_k`, `run_passive_span_k`)."""
    impact, v_stop, n_post, n_max = rule
    if stop_at < 0 and t > impact and v <= v_stop:
        stop_at = k
    return stop_at, (stop_at >= 0 and k - stop_at >= n_post) or k + 1 >= n_max


ROW = Record("TraceRow", ROW_COLUMNS)
"""One trace row (`trace.ROW_COLUMNS`, the layout `impact_run.TraceStore` files too), read and written by name."""
ROW_DTYPE = ROW.dtype
N_TRUTH, N_SAMPLE = len(TRUTH_COLUMNS), len(SAMPLE_COLUMNS)
SAMPLE0 = ROW.offsets[SAMPLE_COLUMNS[0]]
"""The row's truth columns come first (`advance_k`'s output starts with them, in their order), then the sample's
from `SAMPLE0` on."""
SENSED = tuple(TRUTH_COLUMNS.index(c.removeprefix("s_")) for c in SAMPLE_COLUMNS)
"""Where each sample column's quantity stands in the truth row (`s_p1` is `p1` ...): what an ideal sensor reads
from `advance_k`'s output."""


def row_k(row, truth, m, a_opt, dF, a_pred, stage, first, last, us):
    """One trace row into `row` (the record `ROW`): the truth at the step's start (`truth`, its `N_TRUTH` columns in
    order), the sample the controller was given (`m`, `SAMPLE_COLUMNS` order), the controller's signals (a_opt,
    ΔF, a_pred, the stage's index), the applied command's first and last opening and the controller's time (µs)."""
    for i in range(N_TRUTH):
        row[i] = truth[i]
    for i in range(N_SAMPLE):
        row[SAMPLE0 + i] = m[i]
    r = view_k(row, ROW_DTYPE)
    r.ctrl_a_opt = a_opt
    r.ctrl_dF = dF
    r.ctrl_a_pred = a_pred
    r.ctrl_stage = stage
    r.cmd_start = first
    r.cmd_end = last
    r.compute_us = us


def run_schedule_k(x, area, schedule, n_sub, h, mass, t_first, dt, P, law, out):
    """Integrate a whole open-loop run from the impact: `schedule[k]` is the constant commanded
    area of step k (no dead time). Writes (u, v, a, p1, p2, T1, T2, area, F_abs, F_ext) at the end
    of every step into `out`; returns whether an end stop was touched. Same arithmetic as `step_k`."""
    p = params_k(P)
    second = p.sect >= 0.0
    bottomed = False
    targets = np.empty(2 * n_sub + 1)
    for k in range(schedule.shape[0]):
        targets[:] = schedule[k]
        t0 = t_first + k * dt
        x, area, mass, second, hit = step_k(t0, x, area, targets, n_sub, h, mass, second, P, law)
        bottomed = bottomed or hit
        leak = p.hasleak > 0.0 and t0 + dt >= p.leakt
        F_pneu, F_dist, F_ext, F_stop, p1, p2, a = forces_k(t0 + dt, x, area, mass, leak, P, law)
        out[k, 0] = x[0]
        out[k, 1] = x[1]
        out[k, 2] = a
        out[k, 3] = p1
        out[k, 4] = p2
        out[k, 5] = x[4]
        out[k, 6] = x[5]
        out[k, 7] = area
        out[k, 8] = F_pneu + F_dist + F_stop
        out[k, 9] = F_ext
    return bottomed


PASSIVE_COLUMNS = ("u", "v", "a", "p1", "p2", "T1", "T2", "m1", "m2", "Av", "F_pneu", "F_dist", "F_ext", "F_stop",
                   "hit")
"""The columns of `run_passive_span_k`'s rows (named as the trace's; hit: an end stop was touched in the step)."""


PASSIVE = Record("PassiveState", "area stopat")
"""`run_passive_span_k`'s `st` (`passive_run.whole_run` fills it in this order): the valve area, the step the
object stopped at (-1: not yet)."""
PASSIVE_RUN = Record("PassiveRun", "command nmax npost vstop umax decide nsub h mass dt", constant=True)
"""`run_passive_span_k`'s constants `R` (`passive_run.run_constants`): the constant commanded area, the closed loop's
length rule (at most `nmax` steps, `npost` after the stop at v <= `vstop`), passive tuning's early verdict
(`decide` 1.0: end at a hit or at u > `umax` before the stop), the integration (sub-steps a step, their length
h, the mass, the control step dt)."""
PASSIVE_DTYPE, PASSIVE_RUN_DTYPE = PASSIVE.dtype, PASSIVE_RUN.dtype


def run_passive_span_k(x, st, R, k0, k1, P, law, out):
    """Steps `k0` to `k1` - 1 of a whole run under the constant commanded area `R.command` from the impact, every
    truth the trace keeps at the end of every step in `out` (layout: `PASSIVE_COLUMNS`), ended by the closed loop's
    stop rule (`stop_rule_k` on the record `PASSIVE_RUN`'s `vstop`, `npost`, `nmax`). `x` and `st` (valve area, the
    stop's step) carry the run from one span to the next (`passive_run.whole_run` calls it span by span, so that a
    run's time limit can act between them). With `R.decide` it ends early once the verdict of passive tuning is
    known to be "no" (its own decision, checked around the rule): at a hit, or at u > u_max before the stop (u
    grows while v > v_stop, so the stop would be beyond it). Returns the steps done so far and 0 (go on), 1 (ended
    early) or 2 (ended by the rule). Time-invariant scenarios only (no pulses, second impact,
    leakage or user force law, whose clocks it does not reproduce bit for bit)."""
    r = view_k(R, PASSIVE_RUN_DTYPE)
    n_max, u_max, decide = int(r.nmax), r.umax, r.decide > 0.0
    rule = (0.0, r.vstop, int(r.npost), n_max)  # `stop_rule_k`'s, times from the impact (every step ends after it)
    n_sub, h, mass, dt = int(r.nsub), r.h, r.mass, r.dt
    sr = view_k(st, PASSIVE_DTYPE)
    targets = np.empty(2 * n_sub + 1)
    targets[:] = r.command
    second = False
    area = sr.area
    stop_at = int(sr.stopat)
    for k in range(k0, k1):
        t0 = k * dt
        x, area, mass, second, hit = step_k(t0, x, area, targets, n_sub, h, mass, second, P, law)
        F_pneu, F_dist, F_ext, F_stop, p1, p2, a = forces_k(t0 + dt, x, area, mass, False, P, law)
        out[k, 0] = x[0]
        out[k, 1] = x[1]
        out[k, 2] = a
        out[k, 3] = p1
        out[k, 4] = p2
        out[k, 5] = x[4]
        out[k, 6] = x[5]
        out[k, 7] = x[2]
        out[k, 8] = x[3]
        out[k, 9] = area
        out[k, 10] = F_pneu
        out[k, 11] = F_dist
        out[k, 12] = F_ext
        out[k, 13] = F_stop
        out[k, 14] = 1.0 if hit else 0.0
        if decide and hit:
            return k + 1, 1
        stop_at, end = stop_rule_k(k, t0 + dt, x[1], stop_at, rule)
        if decide and stop_at < 0 and x[0] > u_max:
            return k + 1, 1
        if end:
            return k + 1, 2
    sr.area = area
    sr.stopat = stop_at
    return k1, 2 if k1 >= n_max else 0
