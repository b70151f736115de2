"""The feasible optimum's closed-valve integration (`oracle`) in one call: SciPy's
``solve_ivp(method="DOP853", events=...)`` on the plant's full model (`_kernel.rhs_into`) at a constant
valve area, ending at the first Kinematic Optimality Condition crossing (Eq. 30) or stop.

The same method as SciPy's, step for step: its tableau (`_dop853_tableau`, passed in), first step
(`select_initial_step`), step-size control (`RungeKutta._step_impl`), error norm, dense output and event
location (Brent's method, SciPy's ``brentq`` with ``xtol = rtol = 4 eps``, on the dense output).
Sums run in index order where NumPy calls BLAS, so results agree with SciPy's to rounding, not bit for bit.
Imported twice like `_kernel` (`kernel.dop853`): plain Python, and a numba-compiled copy whose `rhs_into`
is the compiled plant kernel's.

Why not `solve_ivp` itself (style item 15): SciPy's stepper is Python around each step, so even with the
compiled right-hand side one oracle takes 17.3 ms against 0.31 ms here (the default impact, 95 steps, best of
5, 2026-12-25 on this 2-core VM). The robustness campaign solves 1008 truths (every grid point, its strategies
sharing the cached result): +17 s of worker time, about +8.5 s on 2 workers, over its 60 s budget. A fixed-step
RK4 oracle would move the golden runs' `feasible_optimum_deceleration` (checked to 1e-9). `tests/test_oracle.py`
holds this copy to `solve_ivp`'s result on every case.
"""

import math

import numpy as np

from ._kernel import rhs_into

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
ERROR_EXPONENT = -1.0 / 8.0
"""-1 / (error estimator order + 1), the estimator's order being 7."""
XTOL = 4.0 * 2.220446049250313e-16
N_STAGES = 12
ENDED, KOC, STOPPED, FAILED = 0, 1, 2, 3
"""How `koc_crossing_k` ended: at t_end, at the KOC crossing, at the stop (v = 0), or on a step below the
smallest SciPy allows."""
U, V = 0, 1


def fun_k(t, y, area, mass, leak_t, P, law, out):
    """dx/dt at a constant valve area, leakage from `leak_t` on (inf: none)."""
    rhs_into(t, y, area, mass, t >= leak_t, P, law, out)


def rms_k(x, scale):
    """SciPy's `norm(x / scale)`: the RMS norm."""
    s = 0.0
    for i in range(x.shape[0]):
        e = x[i] / scale[i]
        s += e * e
    return math.sqrt(s) / x.shape[0] ** 0.5


def koc_gap_k(t, y, d, area, mass, leak_t, P, law, w):
    """The KOC event: deceleration less the KOC level v²/(2 (d - u)) (negative before the crossing)."""
    fun_k(t, y, area, mass, leak_t, P, law, w)
    return -w[V] - y[V] ** 2 / (2.0 * max(d - y[U], 1e-12))


def dense_k(F, y_old, t_old, h, t, out):
    """The step's DOP853 interpolant (`Dop853DenseOutput`) at `t`, into `out`."""
    x = (t - t_old) / h
    n = y_old.shape[0]
    m = F.shape[0]
    for j in range(n):
        out[j] = 0.0
    for i in range(m):
        fac = x if i % 2 == 0 else 1.0 - x
        for j in range(n):
            out[j] = (out[j] + F[m - 1 - i, j]) * fac
    for j in range(n):
        out[j] += y_old[j]


def event_at(kind, t, F, y_old, t_old, h, d, area, mass, leak_t, P, law, y, w):
    dense_k(F, y_old, t_old, h, t, y)
    if kind == KOC:
        return koc_gap_k(t, y, d, area, mass, leak_t, P, law, w)
    return y[V]


def brentq_k(kind, xa, xb, F, y_old, t_old, h, d, area, mass, leak_t, P, law, y, w):
    """SciPy's `brentq` (its C source, `Zeros/brentq.c`) on the event `kind` over [xa, xb]."""
    xpre, xcur = xa, xb
    xblk, fblk, spre, scur = 0.0, 0.0, 0.0, 0.0
    fpre = event_at(kind, xpre, F, y_old, t_old, h, d, area, mass, leak_t, P, law, y, w)
    fcur = event_at(kind, xcur, F, y_old, t_old, h, d, area, mass, leak_t, P, law, y, w)
    if fpre == 0.0:
        return xpre
    if fcur == 0.0:
        return xcur
    if (fpre < 0.0) == (fcur < 0.0):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(100):
        if fpre != 0.0 and fcur != 0.0 and (fpre < 0.0) != (fcur < 0.0):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (XTOL + XTOL * abs(xcur)) / 2.0
        sbis = (xblk - xcur) / 2.0
        if fcur == 0.0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2.0 * abs(stry) < min(abs(spre), 3.0 * abs(sbis) - delta):
                spre, scur = scur, stry
            else:
                spre = scur = sbis
        else:
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0.0 else -delta
        fcur = event_at(kind, xcur, F, y_old, t_old, h, d, area, mass, leak_t, P, law, y, w)
    raise RuntimeError("the event's root did not converge in 100 iterations")


def combine_k(K, s, a, h, y, out):
    """out = y + h sum_{j < s} a[j] K[j] (SciPy's ``y + np.dot(K[:s].T, a[:s]) * h``)."""
    for i in range(y.shape[0]):
        acc = 0.0
        for j in range(s):
            acc += K[j, i] * a[j]
        out[i] = y[i] + acc * h


def stage_k(K, s, a, h, t, c, y, area, mass, leak_t, P, law, ys):
    """Stage `s`: K[s] = f(t + c h, y + h sum_j a[j] K[j])."""
    combine_k(K, s, a, h, y, ys)
    fun_k(t + c * h, ys, area, mass, leak_t, P, law, K[s])


def rk_step_k(K, t, y, h, A, B, C, area, mass, leak_t, P, law, ys, y_new):
    """SciPy's `rk_step` from K[0] = f(t, y): the stages, y_new, and K[12] = f(t + h, y_new)."""
    for s in range(1, N_STAGES):
        stage_k(K, s, A[s], h, t, C[s], y, area, mass, leak_t, P, law, ys)
    combine_k(K, N_STAGES, B, h, y, y_new)
    fun_k(t + h, y_new, area, mass, leak_t, P, law, K[N_STAGES])


def error_norm_k(K, E3, E5, h, y, y_new, rtol, atol):
    """DOP853's `_estimate_error_norm` at SciPy's scale atol + max(|y|, |y_new|) rtol."""
    n = y.shape[0]
    e5 = 0.0
    e3 = 0.0
    for i in range(n):
        scale = atol + max(abs(y[i]), abs(y_new[i])) * rtol
        a5 = 0.0
        a3 = 0.0
        for j in range(N_STAGES + 1):
            a5 += K[j, i] * E5[j]
            a3 += K[j, i] * E3[j]
        a5 /= scale
        a3 /= scale
        e5 += a5 * a5
        e3 += a3 * a3
    e5 = math.sqrt(e5) ** 2
    e3 = math.sqrt(e3) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * n)


def interpolant_k(K, A, C, D, h, t_old, y_old, y, f, area, mass, leak_t, P, law, ys, F):
    """SciPy's `_dense_output_impl` for the last step (from t_old, y_old to y, f): the three extra stages into
    K and the interpolant's coefficients into F."""
    for s in range(N_STAGES + 1, 16):
        stage_k(K, s, A[s], h, t_old, C[s], y_old, area, mass, leak_t, P, law, ys)
    for i in range(y.shape[0]):
        dy = y[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (f[i] + K[0, i])
        for r in range(4):
            acc = 0.0
            for j in range(16):
                acc += D[r, j] * K[j, i]
            F[3 + r, i] = h * acc


def first_step_k(t0, y0, f0, t_end, max_step, rtol, atol, area, mass, leak_t, P, law, w):
    """SciPy's `select_initial_step` for an order-7 error estimator."""
    n = y0.shape[0]
    interval = abs(t_end - t0)
    if interval == 0.0:
        return 0.0
    scale = np.empty(n)
    for i in range(n):
        scale[i] = atol + abs(y0[i]) * rtol
    d0 = rms_k(y0, scale)
    d1 = rms_k(f0, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    y1 = np.empty(n)
    for i in range(n):
        y1[i] = y0[i] + h0 * f0[i]
    f1 = w[0]
    fun_k(t0 + h0, y1, area, mass, leak_t, P, law, f1)
    df = np.empty(n)
    for i in range(n):
        df[i] = f1[i] - f0[i]
    d2 = rms_k(df, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** 0.125
    return min(100.0 * h0, h1, interval, max_step)


def _peak(v, peak):
    """np.max over the points so far: NaN once any is NaN."""
    if peak != peak:
        return peak
    return v if (v != v or v > peak) else peak


def koc_crossing_k(y0, t_end, max_step, rtol, atol, area, mass, d, leak_t, P, law, A, B, C, E3, E5, D, out):
    """Integrate from (0, y0) to the first KOC crossing (upwards) or stop (v falling through 0), or `t_end`.

    Returns (how it ended, the event's time, the peak deceleration -dv/dt over the solver's points: its start,
    every accepted step and the stop's instant, as `sol.t` holds them). At `KOC` the crossing's state is
    written into `out`."""
    n = y0.shape[0]
    K = np.empty((16, n))
    w = np.empty((2, n))
    F = np.empty((7, n))
    y = y0.copy()
    y_new = np.empty(n)
    y_old = np.empty(n)
    ys = np.empty(n)
    f = np.empty(n)
    t = 0.0
    fun_k(t, y, area, mass, leak_t, P, law, f)
    h_abs = first_step_k(t, y, f, t_end, max_step, rtol, atol, area, mass, leak_t, P, law, w)
    g_koc = koc_gap_k(t, y, d, area, mass, leak_t, P, law, w[0])
    g_stop = y[V]
    peak = -f[V]
    t_old = t
    h = 0.0
    while t != t_end:
        min_step = 10.0 * abs(np.nextafter(t, np.inf) - t)
        ha = max_step if h_abs > max_step else (min_step if h_abs < min_step else h_abs)
        accepted = False
        rejected = False
        t_new = t
        while not accepted:
            if ha < min_step:
                return FAILED, math.nan, peak
            t_new = t + ha
            if t_new - t_end > 0.0:
                t_new = t_end
            h = t_new - t
            ha = abs(h)
            for i in range(n):
                K[0, i] = f[i]
            rk_step_k(K, t, y, h, A, B, C, area, mass, leak_t, P, law, ys, y_new)
            err = error_norm_k(K, E3, E5, h, y, y_new, rtol, atol)
            if err < 1.0:
                factor = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                ha *= factor
                accepted = True
            else:
                ha *= max(MIN_FACTOR, SAFETY * err ** ERROR_EXPONENT)
                rejected = True
        t_old = t
        for i in range(n):
            y_old[i] = y[i]
            y[i] = y_new[i]
            f[i] = K[N_STAGES, i]
        t = t_new
        h_abs = ha
        gk = koc_gap_k(t, y, d, area, mass, leak_t, P, law, w[0])
        gs = y[V]
        koc = g_koc <= 0.0 and gk >= 0.0
        stop = g_stop >= 0.0 and gs <= 0.0
        if koc or stop:
            interpolant_k(K, A, C, D, h, t_old, y_old, y, f, area, mass, leak_t, P, law, ys, F)
            hd = t - t_old
            rk = rs = np.inf
            if koc:
                rk = brentq_k(KOC, t_old, t, F, y_old, t_old, hd, d, area, mass, leak_t, P, law, ys, w[0])
            if stop:
                rs = brentq_k(STOPPED, t_old, t, F, y_old, t_old, hd, d, area, mass, leak_t, P, law, ys, w[0])
            if koc and rk <= rs:
                dense_k(F, y_old, t_old, hd, rk, out)
                return KOC, rk, peak
            dense_k(F, y_old, t_old, hd, rs, ys)
            fun_k(rs, ys, area, mass, leak_t, P, law, w[1])
            return STOPPED, rs, _peak(-w[1, V], peak)
        g_koc, g_stop = gk, gs
        fun_k(t, y, area, mass, leak_t, P, law, w[1])
        peak = _peak(-w[1, V], peak)
    return ENDED, math.nan, peak
