"""The feasible optimum's closed-valve phase (`oracle`) in one call: the plant's own RK4 step (`_kernel.rk4_k`)
at the constant valve area, with fine fixed steps, to the first Kinematic Optimality Condition crossing (Eq. 30),
the stop (v falling through 0) or the run's end.

Why this and not `scipy.integrate.solve_ivp` (style item 15): SciPy's stepper is Python around every step; with
the compiled right-hand side one truth took 17.3 ms (DOP853, rtol 1e-11) against 0.62 ms here (`oracle._solve` on
the robustness campaign's 1008 truths, best of 3, 2026-12-25, loaded 2-core VM), the campaign solves all 1008,
and a run would load `scipy.integrate`. Why this accuracy: the golden runs hold `feasible_optimum_deceleration`
to 1e-9, so the crossing is integrated to about 1e-11 relative (`tests/test_oracle.py` holds it to `solve_ivp`'s
DOP853 at rtol 1e-11 on every case: measured 5e-14 on smooth ones at `oracle.STEP`). RK4's error is O(h^4) on a
smooth right-hand side, so the steps are uniform and exactly split where the right-hand side jumps (the
leakage's onset, the force pulses' edges: `breaks`), each segment's last step ending just before its break
(its stages see the left limit); where an orifice's flow goes as sqrt(1 - q) they are sub-divided (`near_q1_k`).
A second impact is not modelled here (as before: the closed valve's optimum is the first impact's).

The event is located inside the step it falls in, on the same method: the gap after a partial RK4 step of a
fraction θ of the step, from the step's start, is bisected to the float in θ. (Bisection, not Brent: it runs
inside this compiled call, where SciPy's root finders cannot be called; fifty partial steps are nothing beside
the steps before them.)

Imported twice like `_kernel` (`kernel.closed_valve`): plain Python (a user force law), and a numba-compiled copy
whose `rk4_k` and `rhs_into` are the compiled plant kernel's.
"""

import math

import numpy as np

from ._kernel import params_k, pressures_k, rhs_into, rk4_k

ENDED, KOC, STOPPED = 0, 1, 2
"""How `koc_crossing_k` ended: at t_end, at the KOC crossing, at the stop (v = 0)."""
U, V = 0, 1
FINE, SPLIT = 0.02, 512
"""Steps that start with an open orifice's pressure ratio within `FINE` of 1 are split in `SPLIT` (`near_q1_k`)."""
BISECTIONS = 60
"""Halvings of the step fraction: past the float resolution of [0, 1] near 1 (53 bits)."""


def gap_k(t, x, d, area, mass, leak, P, law, w):
    """The KOC event: deceleration less the KOC level v²/(2 (d - u)) (negative before the crossing); the
    slopes are left in `w`."""
    rhs_into(t, x, area, mass, leak, P, law, w)
    return -w[V] - x[V] ** 2 / (2.0 * max(d - x[U], 1e-12))


def partial_k(t, x0, h, area, mass, leak, P, law, w, y):
    """One RK4 step of size `h` from (t, x0) at the constant area, into `y` (x0 kept)."""
    for i in range(x0.shape[0]):
        y[i] = x0[i]
    rk4_k(t, y, h, area, area, area, mass, leak, P, law, w)


def event_k(kind, theta, step, d, area, mass, leak, P, law, w, y):
    """The event `kind`'s function after the fraction `theta` of the step `step` = (t, x0, h); the state into
    `y`."""
    t, x0, h = step
    partial_k(t, x0, theta * h, area, mass, leak, P, law, w, y)
    if kind == KOC:
        return gap_k(t + theta * h, y, d, area, mass, leak, P, law, w[0])
    return y[V]


def locate_k(kind, t, x0, h, d, area, mass, leak, P, law, w, y):
    """The fraction θ in (0, 1] of the step where the event `kind` happens (its function changes sign between
    0 and 1: the sign at 0 is taken as given), by bisection; its state into `y`."""
    lo, hi = 0.0, 1.0
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        g = event_k(kind, mid, (t, x0, h), d, area, mass, leak, P, law, w, y)
        if (g >= 0.0) if kind == KOC else (g <= 0.0):
            hi = mid
        else:
            lo = mid
    event_k(kind, hi, (t, x0, h), d, area, mass, leak, P, law, w, y)
    return hi


def near_q1_k(x, area, leak, P, fine):
    """Whether an open orifice's pressure ratio is within `fine` of 1 (the valve or the leak between the
    chambers: p1 against p2; the leak to the atmosphere: either chamber against p_atm), where the flow goes as
    sqrt(1 - q) and RK4 loses its order (`_kernel.step_k` splits such steps too)."""
    p = params_k(P)
    p1, p2 = pressures_k(x, P)
    if (area > 0.0 or (leak and p.lb > 0.0)) and abs(p1 - p2) < fine * max(p1, p2):
        return True
    if leak and p.la > 0.0:
        return abs(p1 - p.patm) < fine * max(p1, p.patm) or abs(p2 - p.patm) < fine * max(p2, p.patm)
    return False


def _peak(a, peak):
    """The running maximum: NaN once any value is NaN."""
    if peak != peak:
        return peak
    return a if (a != a or a > peak) else peak


def koc_crossing_k(x0, t_end, h_max, area, mass, d, breaks, leak_t, P, law, out):
    """Integrate from (0, x0) at the constant valve `area` to the first KOC crossing (upwards), the stop (v
    falling through 0), or `t_end`, in RK4 steps of at most `h_max`, the segments between the sorted times
    `breaks` (in (0, t_end)) stepped uniformly; leakage from `leak_t` on (inf: none; it must be one of `breaks`).

    Returns (how it ended, the event's time, the peak deceleration -dv/dt over the start, the step ends, each
    segment's start and the stop's instant: an interior maximum to O(h^2), a monotone one exactly).
    At `KOC` and `STOPPED` the event's state is written into `out`."""
    n = x0.shape[0]
    w = np.empty((5, n))
    f = np.empty(n)
    x = x0.copy()
    xs = np.empty(n)
    leak = 0.0 >= leak_t
    g_koc = gap_k(0.0, x, d, area, mass, leak, P, law, f)
    g_stop = x[V]
    peak = -f[V]
    a = 0.0
    nb = breaks.shape[0]
    for seg in range(nb + 1):
        b = breaks[seg] if seg < nb else t_end
        if seg > 0:
            # the right-hand side jumps at `a`: the event's function may cross at the break itself
            leak = a >= leak_t
            g = gap_k(a, x, d, area, mass, leak, P, law, f)
            if g_koc <= 0.0 and g >= 0.0:
                for i in range(n):
                    out[i] = x[i]
                return KOC, a, peak
            g_koc = g
            peak = _peak(-f[V], peak)
        m = max(1, int(math.ceil((b - a) / h_max)))
        h = (b - a) / m
        t_last = b if seg == nb else np.nextafter(b, -np.inf)
        for j in range(m):
            tj = a + j * h
            hj = t_last - tj if j == m - 1 else h
            ns = SPLIT if near_q1_k(x, area, leak, P, FINE) else 1
            for q in range(ns):
                t = tj + q * (hj / ns)
                hq = tj + hj - t if q == ns - 1 else hj / ns
                for i in range(n):
                    xs[i] = x[i]
                rk4_k(t, x, hq, area, area, area, mass, leak, P, law, w)
                t1 = t + hq
                gk = gap_k(t1, x, d, area, mass, leak, P, law, f)
                gs = x[V]
                koc = g_koc <= 0.0 and gk >= 0.0
                stop = g_stop >= 0.0 and gs <= 0.0
                if koc or stop:
                    # which first: the crossing if both fall in this step and it comes no later
                    th_k = locate_k(KOC, t, xs, hq, d, area, mass, leak, P, law, w, out) if koc else 2.0
                    th_s = locate_k(STOPPED, t, xs, hq, d, area, mass, leak, P, law, w, x) if stop else 2.0
                    if koc and th_k <= th_s:
                        return KOC, t + th_k * hq, peak
                    for i in range(n):
                        out[i] = x[i]
                    ts = t + th_s * hq
                    rhs_into(ts, x, area, mass, leak, P, law, f)
                    return STOPPED, ts, _peak(-f[V], peak)
                g_koc, g_stop = gk, gs
                peak = _peak(-f[V], peak)
        a = b
    return ENDED, math.nan, peak
