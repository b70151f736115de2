"""The one source of the predictive model's hot loops (`blocks.StepModel`, Eqs. 39-44, 47, 53, 55-56) and of
the state estimator's per-sample numerics (`estimation.StateEstimator`: the Kalman step, the gas state, the
chamber-2 mass tracking and the gas-state displacement), and whole corrections of the strategies
(`two_stage_k`, `constant_valve_k`, `aia_schedule_k`): one call per control step where it can be.

Imported twice (see `control/kernel.py`): as plain Python, and as a numba-compiled copy in which
every function is jitted; both run this code, operation for operation the same as the methods of
`blocks.StepModel` they stand for. The valve law and a command's opening are the plant's
(`physics/_kernel`: `flow_k`, `area_k`, `command_at`; the compiled copy's in the compiled copy).
Arguments are floats, int flags and tuples of floats, and named records (`physics.records.Record`, their fields
listed once below, read as ``c = C[0]; c.A1``): `C` the model's constants (`MODEL`), `E` the estimator's
(`ESTIMATOR`), `S` its filter state (`FILTER`, updated in place), `Q` a one-call step's constants (`STEP`), `Z` a
strategy's (`STRATEGY`); a few functions write their output into an array `out`/`prof`. Arguments that travel
together come as one tuple, unpacked by name where they are read (at most 12 arguments a function: a tuple of
floats costs numba's dispatch about what its floats one by one do, 0.25 against 0.28 µs for a sample's six
readings; a namedtuple 2-3 times more, so callers hand a `GasState` on as ``x[:]``): a state `x`, in and out,
is the 10-tuple of `blocks.GasState`; the step model's reference `ref` (`reference_k`); an assumed kinematics `kin`, its
coefficients (`blocks.polynomial_kinematics`' `poly`, `exponential_kinematics`' `exp`); a sample's readings `y`
in `physics.plant.SENSOR_CHANNELS` order; the estimator's valve state `valve` = (area, pp1, pp2, closed).
"""

import math
import time

from ..physics._kernel import N_SAMPLE, N_TRUTH, SENSED, advance_k, area_k, command_at, flow_k, row_k, stop_rule_k
from ..physics.records import Record, view_k

MODEL = Record("ModelConstants", "A1 A2 h01 h02 kappa R gR qcr cpsi e1 e2 psimax")
"""`C`: geometry, κ and R of the model; the valve law's gas constants (`physics.gas.GasConstants`)."""
MODEL_DTYPE = MODEL.dtype
AT_COMMAND, AT_SAMPLES, AT_GIVEN = 0, 1, 2
"""How `integrate_k` reads its opening profile: `ValveCommand.at`, `strategies._Samples.at`, or
already sampled at the 2 n + 1 points the RK4 steps use."""
NEGATIVE_DENSITY = "the predicted state is not physical (negative gas density in chamber 2)"
"""Raised by both copies alike (plain Python would carry on with a complex power, NumPy-style code with NaN)."""
ESTIMATOR = Record("EstimatorConstants", "A1 A2 h01 h02 R kappa T01 T02 p02 iso mtot m02 sigp Ru dt gR qcr cpsi"
                                         " e1 e2 psimax qF qD exact aen")
"""`E` (`StateEstimator.E`): geometry, R, κ, T01, T02, p02, the isentropic exponent (κ-1)/κ, the total and
chamber-2 rest gas masses, σ of a pressure reading, the displacement's measurement variance, the step, the valve
law's gas constants, the ΔF and dΔF/dt process noises, and 1.0 / 0.0 for whether the temperatures are exact and
whether the accelerometer is enabled."""
FILTER = Record("FilterState", "u v F D P:10 m2 Fpp M qu qv RF nmov suma von")
"""`S` (`StateEstimator.S`, updated in place by `est_fuse_k`): u, v, ΔF, dΔF/dt, the covariance's upper triangle
P (uu, uv, uF, ud, vv, vF, vd, FF, Fd, dd), chamber 2's tracked gas mass, the last pneumatic force; copies of the
mass and its noise terms q_u, q_v, R_F (`StateEstimator._set_noise`); the samples since the onset (up to
`REFINE_STEPS`), the sum of their accelerations, and the impact velocity estimate (refined after `REFINE_STEPS`:
`refine_k`)."""
ESTIMATOR_DTYPE, FILTER_DTYPE = ESTIMATOR.dtype, FILTER.dtype
REFINE_STEPS = 20
"""Steps after the onset at which the impact velocity estimate is refined from the filter."""
SODP_XATOL = 1e-9
"""Absolute tolerance (m²) of the bounded SODP minimisation (`blocks.sodp_bounded`)."""
SQRT_EPS = math.sqrt(2.2e-16)
GOLDEN = 0.5 * (3.0 - math.sqrt(5.0))


def samples_at(p, s):
    """`strategies._Samples.at`: equally spaced samples over [0, 1], the last one from s = 1 on."""
    n = len(p) - 1
    x = s * n
    i = int(x)
    if i >= n:
        return p[n]
    return p[i] + (p[i + 1] - p[i]) * (x - i)


def profile_at(p, mode, j, n, half):
    """Opening of profile `p` read as `mode` at s = j/n (half = 0) or at the middle of sub-step j (half = 1)."""
    if mode == AT_GIVEN:
        return p[2 * j + half]
    if half == 1:
        s = 0.5 * (j / n + (j + 1) / n)
    else:
        s = j / n
    if mode == AT_COMMAND:
        return command_at(p, s)
    return samples_at(p, s)


def begin_k(C, M, u, v, p1, p2, m1, m2):
    """The step's reference (`StepModel.begin`): its energy Ei, gas mass m, isentropic constant c2 and kinetic
    energy Kv."""
    c = view_k(C, MODEL_DTYPE)
    V1i = c.A1 * (c.h01 + u)
    V2i = c.A2 * (c.h02 - u)
    Ei = p1 * V1i + p2 * V2i
    m = m1 + m2
    rho = m2 / V2i
    if rho < 0.0:
        raise ValueError(NEGATIVE_DENSITY)
    c2 = p2 / rho ** c.kappa
    Kv = 0.5 * M * v * v
    return Ei, m, c2, Kv


def reference_k(C, M, x):
    """The step's reference `ref` from the state `x` (the 10-tuple of `blocks.GasState`): `begin_k`'s four, the
    displacement u_i at the step's start and the identified ΔF, frozen over the step (what the model's
    functions below take as `ref`)."""
    u, v, a, p1, p2, T1, T2, m1, m2, dF = x
    Ei, m, c2, Kv = begin_k(C, M, u, v, p1, p2, m1, m2)
    return Ei, m, c2, Kv, u, dF


def algebraic_k(C, M, ref, u, v, m2):
    """Eqs. 41-44: p1, p2, T1, T2 from the states (u, v, m2) under the step's reference `ref` (`reference_k`)."""
    c = view_k(C, MODEL_DTYPE)
    Ei, m, c2, Kv, ui, dF = ref
    k = c.kappa
    V1 = c.A1 * (c.h01 + u)
    V2 = c.A2 * (c.h02 - u)
    rho = m2 / V2
    if rho < 0.0:
        raise ValueError(NEGATIVE_DENSITY)
    p2 = c2 * rho ** k
    E = Ei + (k - 1.0) * (Kv - 0.5 * M * v * v + dF * (u - ui))
    p1 = (E - p2 * V2) / V1
    R = c.R
    return p1, p2, p1 * V1 / ((m - m2) * R), p2 * V2 / (m2 * R)


def accel_k(C, M, ref, u, v, m2):
    """Eq. 39: a = (ΔF - F_pneu)/M."""
    c = view_k(C, MODEL_DTYPE)
    p1, p2, _, _ = algebraic_k(c, M, ref, u, v, m2)
    return (ref[5] - p2 * c.A2 + p1 * c.A1) / M


def rhs_k(C, M, ref, u, v, m2, area):
    """d(v, m2)/dt for valve area `area` (Eq. 40, the plant's orifice law; du/dt = v)."""
    c = view_k(C, MODEL_DTYPE)
    p1, p2, T1, T2 = algebraic_k(c, M, ref, u, v, m2)
    q, _ = flow_k(area, p2, T2, p1, T1, c.gR, c.qcr, c.cpsi, c.e1, c.e2, c.psimax)
    return (ref[5] - p2 * c.A2 + p1 * c.A1) / M, -q


def rk4_k(C, M, ref, u, v, m2, h, a0, am, a1):
    """One RK4 step of length `h` of the step model, the valve area at its start, middle and end."""
    c = view_k(C, MODEL_DTYPE)
    k1v, k1m = rhs_k(c, M, ref, u, v, m2, a0)
    hh = 0.5 * h
    k2u = v + hh * k1v
    k2v, k2m = rhs_k(c, M, ref, u + hh * v, k2u, m2 + hh * k1m, am)
    k3u = v + hh * k2v
    k3v, k3m = rhs_k(c, M, ref, u + hh * k2u, k3u, m2 + hh * k2m, am)
    k4u = v + h * k3v
    k4v, k4m = rhs_k(c, M, ref, u + h * k3u, k4u, m2 + h * k3m, a1)
    h6 = h / 6.0
    return (u + h6 * (v + 2.0 * (k2u + k3u) + k4u),
            v + h6 * (k1v + 2.0 * (k2v + k3v) + k4v),
            m2 + h6 * (k1m + 2.0 * (k2m + k3m) + k4m))


def state_k(C, M, ref, u, v, m2):
    """The `blocks.GasState` fields at (u, v, m2) under the step's reference `ref`."""
    c = view_k(C, MODEL_DTYPE)
    p1, p2, T1, T2 = algebraic_k(c, M, ref, u, v, m2)
    m, dF = ref[1], ref[5]
    a = (dF - p2 * c.A2 + p1 * c.A1) / M
    return u, v, a, p1, p2, T1, T2, m - m2, m2, dF


def integrate_k(C, M, x, prof, mode, duration, n):
    """`StepModel.integrate`: the state after `duration` from the state `x` (the 10-tuple of `blocks.GasState`)
    under the opening `prof` (read as `mode`), RK4 in `n` steps."""
    c = view_k(C, MODEL_DTYPE)
    ref = reference_k(c, M, x)
    u, v, m2 = x[0], x[1], x[8]
    h = duration / n
    for j in range(n):
        u, v, m2 = rk4_k(c, M, ref, u, v, m2, h, profile_at(prof, mode, j, n, 0), profile_at(prof, mode, j, n, 1),
                         profile_at(prof, mode, j + 1, n, 0))
    return state_k(c, M, ref, u, v, m2)


def sdp_k(C, M, x, a_target, area, dt, n):
    """`blocks.sdp` from the state `x` with a constant extreme opening: (flag, s, state). flag 1: reached inside
    the step at s; 0: not reached (s = 1); -1: reached at the start (the state is the given one)."""
    c = view_k(C, MODEL_DTYPE)
    u, v, a, p1, p2, T1, T2, m1, m2, dF = x
    ref = reference_k(c, M, x)
    e_prev = a - a_target
    if e_prev == 0.0:
        return -1, 0.0, (u, v, a, p1, p2, 0.0, 0.0, m1, m2, dF)
    h = dt / n
    for j in range(n):
        u1, v1, m21 = rk4_k(c, M, ref, u, v, m2, h, area, area, area)
        e = accel_k(c, M, ref, u1, v1, m21) - a_target
        if (e > 0.0) != (e_prev > 0.0) or e == 0.0:
            f = e_prev / (e_prev - e)
            uc, vc, m2c = rk4_k(c, M, ref, u, v, m2, f * h, area, area, area)
            return 1, (j + f) / n, state_k(c, M, ref, uc, vc, m2c)
        u, v, m2, e_prev = u1, v1, m21, e
    return 0, 1.0, state_k(c, M, ref, u, v, m2)


def sdp_given_k(C, M, x, a_target, dt, n, samples):
    """`blocks.sdp` from the state `x` with the opening given as `samples` (at j/n, j/n + 0.5/n, j/n + 1.0/n for
    sub-step j): (flag, j, f, u, v, m2, state). flag 1: the target is crossed in sub-step j at fraction f,
    (u, v, m2) at its start; 0: not reached, the state at the end; -1: reached at the start."""
    c = view_k(C, MODEL_DTYPE)
    u, v, a, p1, p2, T1, T2, m1, m2, dF = x
    ref = reference_k(c, M, x)
    none = (u, v, a, p1, p2, 0.0, 0.0, m1, m2, dF)
    e_prev = a - a_target
    if e_prev == 0.0:
        return -1, 0, 0.0, u, v, m2, none
    h = dt / n
    for j in range(n):
        u1, v1, m21 = rk4_k(c, M, ref, u, v, m2, h, samples[3 * j], samples[3 * j + 1], samples[3 * j + 2])
        e = accel_k(c, M, ref, u1, v1, m21) - a_target
        if (e > 0.0) != (e_prev > 0.0) or e == 0.0:
            return 1, j, e_prev / (e_prev - e), u, v, m2, none
        u, v, m2, e_prev = u1, v1, m21, e
    return 0, n, 1.0, u, v, m2, state_k(c, M, ref, u, v, m2)


def rk4_from_k(C, M, x, u, v, m2, h, a0, am, a1):
    """The step's reference from the state `x`, one RK4 step from (u, v, m2), the state there."""
    c = view_k(C, MODEL_DTYPE)
    ref = reference_k(c, M, x)
    u, v, m2 = rk4_k(c, M, ref, u, v, m2, h, a0, am, a1)
    return state_k(c, M, ref, u, v, m2)


def step_cost_k(C, M, x, area, a_opt, dt, n):
    """`blocks.step_cost` (Eq. 55) from the state `x`: ∫ (a(Av, t) - a_opt)² dt over the step (RK4 + Simpson)."""
    c = view_k(C, MODEL_DTYPE)
    ref = reference_k(c, M, x)
    u, v, a, m2 = x[0], x[1], x[2], x[8]
    h = dt / n
    e = a - a_opt
    acc = e * e
    for j in range(n):
        u, v, m2 = rk4_k(c, M, ref, u, v, m2, h, area, area, area)
        e = accel_k(c, M, ref, u, v, m2) - a_opt
        acc += (e * e) * (1.0 if j == n - 1 else (4.0 if j % 2 == 0 else 2.0))
    return acc * h / 3.0


def _sign(d):
    """numpy's sign on a float (NaN stays NaN)."""
    if d > 0.0:
        return 1.0
    if d < 0.0:
        return -1.0
    return d


def fminbound_k(C, M, x, a_opt, dt, n, x1, x2, xatol, maxfun):
    """Bounded minimisation over [x1, x2] of `step_cost_k` from the state `x`: SciPy's
    `minimize_scalar(method='bounded')` (Brent's fminbound) step for step, so the same iterates `xt` and the same
    answer: (the minimiser, number of evaluations)."""
    c = view_k(C, MODEL_DTYPE)
    a_, b = x1, x2
    fulc = a_ + GOLDEN * (b - a_)
    nfc, xf = fulc, fulc
    rat = e = 0.0
    xt = xf
    fx = step_cost_k(c, M, x, xt, a_opt, dt, n)
    num = 1
    ffulc = fnfc = fx
    xm = 0.5 * (a_ + b)
    tol1 = SQRT_EPS * abs(xf) + xatol / 3.0
    tol2 = 2.0 * tol1
    while abs(xf - xm) > (tol2 - 0.5 * (b - a_)):
        golden = True
        if abs(e) > tol1:
            golden = False
            r = (xf - nfc) * (fx - ffulc)
            q = (xf - fulc) * (fx - fnfc)
            p = (xf - fulc) * q - (xf - nfc) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            r = e
            e = rat
            if (abs(p) < abs(0.5 * q * r)) and (p > q * (a_ - xf)) and (p < q * (b - xf)):
                rat = (p + 0.0) / q
                xt = xf + rat
                if ((xt - a_) < tol2) or ((b - xt) < tol2):
                    d = xm - xf
                    rat = tol1 * (_sign(d) + (1.0 if d == 0.0 else 0.0))
            else:
                golden = True
        if golden:
            if xf >= xm:
                e = a_ - xf
            else:
                e = b - xf
            rat = GOLDEN * e
        si = _sign(rat) + (1.0 if rat == 0.0 else 0.0)
        ar = abs(rat)
        xt = xf + si * (ar if (ar >= tol1 or ar != ar) else tol1)
        fu = step_cost_k(c, M, x, xt, a_opt, dt, n)
        num += 1
        if fu <= fx:
            if xt >= xf:
                a_ = xf
            else:
                b = xf
            fulc, ffulc = nfc, fnfc
            nfc, fnfc = xf, fx
            xf, fx = xt, fu
        else:
            if xt < xf:
                a_ = xt
            else:
                b = xt
            if (fu <= fnfc) or (nfc == xf):
                fulc, ffulc = nfc, fnfc
                nfc, fnfc = xt, fu
            elif (fu <= ffulc) or (fulc == xf) or (fulc == nfc):
                fulc, ffulc = xt, fu
        xm = 0.5 * (a_ + b)
        tol1 = SQRT_EPS * abs(xf) + xatol / 3.0
        tol2 = 2.0 * tol1
        if num >= maxfun:
            break
    return xf, num


def area_c(mdot, p_up, T_up, p_dn, C):
    """`physics.gas.area_for_flow` (Eq. 53) with the model's gas constants `C`."""
    c = view_k(C, MODEL_DTYPE)
    return area_k(mdot, p_up, T_up, p_dn, c.gR, c.qcr, c.cpsi, c.e1, c.e2, c.psimax)


def idp_at_k(C, M, x, kin, tau):
    """`blocks.inverse_dynamics` from the state `x` at one instant τ for the polynomial kinematics
    kin = (a0, c1, c2, v0, u0): a0 + c1 τ + c2 τ², v and u integrated from v0, u0 (`blocks.polynomial_kinematics`'s
    `poly`; Eqs. 48-53, 59-69): the unclipped area (NaN where the plan asks for a non-physical pressure)."""
    c = view_k(C, MODEL_DTYPE)
    a0, c1, c2, v0, u0 = kin
    a, v, u, j = poly_kin_k(a0, c1, c2, v0, u0, tau)
    return idp_kin_k(c, M, x, a, v, u, j)


def poly_kin_k(a0, c1, c2, v0, u0, t):
    """`blocks.polynomial_kinematics` at τ = t: (a, v, u, jerk) of a = a0 + c1 τ + c2 τ², v and u integrated."""
    t2 = t * t
    return (a0 + c1 * t + c2 * t2, v0 + a0 * t + 0.5 * c1 * t2 + c2 * t2 * t / 3.0,
            u0 + v0 * t + 0.5 * a0 * t2 + c1 * t2 * t / 6.0 + c2 * t2 * t2 / 12.0, c1 + 2.0 * c2 * t)


def idp_kin_k(C, M, x, a, v, u, j):
    """`blocks.inverse_dynamics` from the state `x` (its u, v, a, p1, p2, m2) at one instant whose planned
    acceleration, velocity, displacement and jerk are a, v, u, j (Eqs. 48-53, 59-69): the unclipped area (NaN for
    a non-physical pressure)."""
    c = view_k(C, MODEL_DTYPE)
    xu, xv, xa, xp1, xp2, _, _, _, xm2, _ = x
    A1, A2, h01, h02, k, R = c.A1, c.A2, c.h01, c.h02, c.kappa, c.R
    Fp_i = xp2 * A2 - xp1 * A1
    dF = M * xa + Fp_i
    V1i, V2i = A1 * (h01 + xu), A2 * (h02 - xu)
    Ei = xp1 * V1i + xp2 * V2i
    Kv = 0.5 * M * xv * xv
    r = A2 / A1
    inv_k = 1.0 / k
    m2i, p2i = xm2, xp2
    Fp = Fp_i - M * (a - xa)
    V1, V2 = A1 * (h01 + u), A2 * (h02 - u)
    E = Ei + (k - 1.0) * (Kv - 0.5 * M * v * v + dF * (u - xu))
    den = r * V1 + V2
    p2 = (E + Fp * V1 / A1) / den
    p1 = (p2 * A2 - Fp) / A1
    if p2 <= 0.0 or p1 <= 0.0:
        return math.nan
    m2 = m2i * (p2 / p2i) ** inv_k * V2 / V2i
    T2 = p2 * V2 / (m2 * R)
    dp2 = (k * v * Fp - M * j * V1 / A1) / den
    dm2 = m2 * (inv_k * dp2 / p2 - A2 * v / V2)
    return area_c(-dm2, p2, T2, p1, c) if p2 > p1 else (0.0 if dm2 >= 0.0 else math.inf)


def exp_kin_k(a_opt, e0, lam, v0, u0, t):
    """`blocks.exponential_kinematics` at τ = t: (a, v, u, jerk) of a = a_opt + e0 exp(-lam τ)."""
    ex = math.exp(-lam * t)
    i1 = (1.0 - ex) / lam
    i2 = (t - i1) / lam
    return a_opt + e0 * ex, v0 + a_opt * t + e0 * i1, u0 + v0 * t + 0.5 * a_opt * t * t + e0 * i2, -lam * e0 * ex


def inverse_dynamics_exp_k(C, M, x, kin, out):
    """`idp_kin_k` from the state `x` along `exp_kin_k` of kin = (a_opt, e0, lam, v0, u0)
    (`blocks.exponential_kinematics`' `exp`) at the instants `out` holds, written over them."""
    c = view_k(C, MODEL_DTYPE)
    a_opt, e0, lam, v0, u0 = kin
    for i in range(len(out)):
        a, v, u, j = exp_kin_k(a_opt, e0, lam, v0, u0, out[i])
        out[i] = idp_kin_k(c, M, x, a, v, u, j)
    return out


def inverse_dynamics_k(C, M, x, kin, out):
    """`idp_at_k` at the instants `out` holds, written over them."""
    c = view_k(C, MODEL_DTYPE)
    for i in range(len(out)):
        out[i] = idp_at_k(c, M, x, kin, out[i])
    return out


def inverse_dynamics3_k(C, M, x, kin, t0, t1, t2):
    """`idp_at_k` at three instants (start, middle, end of the step: assumed_kinematics), as a tuple."""
    c = view_k(C, MODEL_DTYPE)
    return idp_at_k(c, M, x, kin, t0), idp_at_k(c, M, x, kin, t1), idp_at_k(c, M, x, kin, t2)


def inverse_dynamics5_k(C, M, x, kin, t0, t1, t2, t3, t4):
    """`idp_at_k` at five instants (the curved families' profile), as a tuple."""
    c = view_k(C, MODEL_DTYPE)
    return (idp_at_k(c, M, x, kin, t0), idp_at_k(c, M, x, kin, t1), idp_at_k(c, M, x, kin, t2),
            idp_at_k(c, M, x, kin, t3), idp_at_k(c, M, x, kin, t4))


def sodp_linear_k(C, M, x, a_opt, dt, area_min, area_max):
    """`blocks.sodp_linear` (Eqs. 57-58) from the state `x`: the closed-form constant opening from one explicit Euler
    step of the predictive model (`begin_k`, `algebraic_k`, the valve law per m² of opening, `accel_k`). Unclipped."""
    c = view_k(C, MODEL_DTYPE)
    u, v, a, m2 = x[0], x[1], x[2], x[8]
    ref = reference_k(c, M, x)
    P1, P2, T1, T2 = algebraic_k(c, M, ref, u, v, m2)
    q_unit, _ = flow_k(1.0, P2, T2, P1, T1, c.gR, c.qcr, c.cpsi, c.e1, c.e2, c.psimax)
    u1, v1 = u + v * dt, v + a * dt
    a_closed = accel_k(c, M, ref, u1, v1, m2)
    ref_area = area_max if area_max > 0.0 else 1e-6
    a_ref = accel_k(c, M, ref, u1, v1, m2 - q_unit * ref_area * dt)
    slope = (a_ref - a_closed) / ref_area
    target = a - 1.5 * (a - a_opt)
    if slope == 0.0:
        return area_min if target > a_closed else area_max
    return (target - a_closed) / slope


def sodp_bounded_k(C, M, x, a_opt, dt, guess, lo, hi, xatol):
    """`blocks.sodp_bounded` (Eqs. 55-56) from the state `x` on the ordered finite range [lo, hi]: `fminbound_k` of
    the step cost on a bracket of a tenth of the range around the finite `guess` (clipped), and over the whole range
    when the minimum sits on the bracket's edge or there is no guess (NaN). Python's min/max, operand for operand."""
    c = view_k(C, MODEL_DTYPE)
    if math.isfinite(guess):
        g = lo if lo > guess else guess
        g = hi if hi < g else g
        span = hi - lo
        blo = g - 0.1 * span
        blo = blo if blo > lo else lo
        bhi = g + 0.1 * span
        bhi = bhi if bhi < hi else hi
        rx = fminbound_k(c, M, x, a_opt, dt, 4, blo, bhi, xatol, 500)[0]
        if (rx - blo > 2 * xatol or blo == lo) and (bhi - rx > 2 * xatol or bhi == hi):
            return rx
    return fminbound_k(c, M, x, a_opt, dt, 4, lo, hi, xatol, 500)[0]


def constant_valve_k(C, M, x, a_opt, area, dt, lo, hi, standard, bounded):
    """`strategies.ConstantValve.correct` from the state `x` before its clipping: with `standard` the prediction step
    first (SDP, 2 sub-steps, with the extreme opening `area`), then the SODP opening, `sodp_bounded_k` from the IDP
    guess (`bounded`) or `sodp_linear_k`. Returns (False, `area`, the acceleration at the end of the step) when a_opt
    is out of reach in the step, else (True, the unclipped opening, 0.0)."""
    c = view_k(C, MODEL_DTYPE)
    if standard:
        flag, _, st = sdp_k(c, M, x, a_opt, area, dt, 2)
        if flag == 0:
            return False, area, st[2]
    if bounded:
        u, v, a = x[0], x[1], x[2]
        g = idp_at_k(c, M, x, (a, 0.0, 0.0, v, u), 0.0)
        return True, sodp_bounded_k(c, M, x, a_opt, dt, g, lo, hi, SODP_XATOL), 0.0
    return True, sodp_linear_k(c, M, x, a_opt, dt, lo, hi), 0.0


def aia_schedule_k(C, M, x, kin, t_sw, T, dt, grid, lo, hi, out):
    """`strategies.AIA._plan`'s valve schedule from the state `x`: for step k and grid fraction s, at t = (k + s) dt,
    the IDP opening of the plateau kinematics `kin` (as `idp_at_k`'s) at τ = clip(t - t_sw, 0, T) (`idp_at_k`),
    closed before the switch `t_sw` and where the plan asks for less than `lo`, at most `hi`; written into `out`
    (steps x grid)."""
    c = view_k(C, MODEL_DTYPE)
    for k in range(out.shape[0]):
        for j in range(len(grid)):
            t = (k + grid[j]) * dt
            tau = t - t_sw
            tau = 0.0 if 0.0 > tau else tau  # Python's max(tau, 0.0), then min(., T)
            tau = T if T < tau else tau
            a = idp_at_k(c, M, x, kin, tau)
            out[k, j] = lo if (t < t_sw or not (a >= lo)) else (hi if hi < a else a)
    return out


def idp_tail_k(C, M, x, sc, dt, grid, prof):
    """`strategies.TwoStage.correct` after the crossing s_cc of the state `x`: the IDP opening (Eq. 53) at the grid
    fractions after s_cc, written over the extreme opening's profile `prof`, and the interval holding s_cc set so
    that its mean opening is right (extreme before, IDP after)."""
    c = view_k(C, MODEL_DTYPE)
    kin = (x[2], 0.0, 0.0, x[1], x[0])  # the acceleration held (`blocks.idp`)
    a_c0 = idp_at_k(c, M, x, kin, 0.0)
    j1 = -1
    for j in range(len(grid)):
        if grid[j] > sc:
            prof[j] = idp_at_k(c, M, x, kin, (grid[j] - sc) * dt)
            if j1 < 0:
                j1 = j
    if j1 > 0:
        s0, s1 = grid[j1 - 1], grid[j1]
        w = (sc - s0) / (s1 - s0)
        a_b = prof[j1 - 1]
        a_c = a_c0 if math.isfinite(a_c0) else a_b
        mean = w * a_b + (1.0 - w) * 0.5 * (a_c + prof[j1])
        prof[j1 - 1] = 2.0 * mean - prof[j1]
    elif j1 == 0:
        prof[0] = a_c0
    return prof


def two_stage_k(C, M, x, a_target, area, dt, n, grid, prof):
    """`strategies.TwoStage.correct` from the state `x` with an ideal valve: SDP with the extreme opening `area`
    (`sdp_k`, `n` sub-steps), then `idp_tail_k`; the profile over `grid` written into `prof`. Returns (reached, s_cc,
    the acceleration at the crossing, or at the end of the step when not reached)."""
    c = view_k(C, MODEL_DTYPE)
    flag, sc, st = sdp_k(c, M, x, a_target, area, dt, n)
    if flag == 0:
        return False, sc, st[2]
    if flag < 0:
        sc = 0.0
        u, v, a, p1, p2, T1, T2, m1, m2, dF = x
        st = (u, v, a, p1, p2, 0.0, 0.0, m1, m2, dF)
    for j in range(len(grid)):
        prof[j] = area
    idp_tail_k(c, M, st, sc, dt, grid, prof)
    return True, sc, st[2]


def delay_chain_k(C, M, x, wins, dt, half):
    """`IPCController._predict_delay` from the state `x` over whole dead steps: one RK4 step per window of actual
    openings (`Actuator.window`), ΔF moved by `half` before and after each. Returns the states after the first
    and after the last window."""
    c = view_k(C, MODEL_DTYPE)
    u, v, a, p1, p2, T1, T2, m1, m2, dF = x
    first = (u, v, a, p1, p2, 0.0, 0.0, m1, m2, dF)
    last = first
    for i in range(len(wins)):
        last = integrate_k(c, M, (u, v, a, p1, p2, T1, T2, m1, m2, dF + half), wins[i], AT_SAMPLES, dt, 1)
        u, v, a, p1, p2, T1, T2, m1, m2, dF = last
        dF = dF + half
        last = (u, v, a, p1, p2, T1, T2, m1, m2, dF)
        if i == 0:
            first = last
    return first, last


def kf_update_k(i, z, R, u, v, F, D, P):
    """`StateEstimator._update`: a scalar measurement of state component `i` (0: u, 2: ΔF)."""
    uu, uv, uF, ud, vv, vF, vd, FF, Fd, dd = P
    if i == 0:
        h0, h1, h2, h3 = uu, uv, uF, ud
        y = z - u
        S = h0 + R
    else:
        h0, h1, h2, h3 = uF, vF, FF, Fd
        y = z - F
        S = h2 + R
    ku, kv, kF, kd = h0 / S, h1 / S, h2 / S, h3 / S
    u += ku * y
    v += kv * y
    F += kF * y
    D += kd * y
    return u, v, F, D, (uu - ku * h0, uv - ku * h1, uF - ku * h2, ud - ku * h3, vv - kv * h1, vF - kv * h2,
                        vd - kv * h3, FF - kF * h2, Fd - kF * h3, dd - kd * h3)


def kf_step_k(f, P, dt, M, Fp_prev, Fp, q, zu, zF):
    """`StateEstimator._predict` of the filter's state f = (u, v, F, D) and covariance `P` with the process noises
    q = (q_u, q_v, q_F, q_D) and the measured pneumatic force `Fp`, then the displacement and the identified force
    updates, each a measurement (has, z, R) applied where it has one: (u, v, F, D, P)."""
    u, v, F, D = f
    q_u, q_v, q_F, q_D = q
    has_u, z_u, R_u = zu
    has_F, z_F, R_F = zF
    F0 = Fp_prev if math.isfinite(Fp_prev) else Fp
    c, e, c3 = 0.5 * dt * dt / M, dt / M, dt * dt * dt / (6.0 * M)
    u += v * dt + c * F + c3 * D - dt * dt * (F0 / 3.0 + Fp / 6.0) / M
    v += e * F + c * D - 0.5 * dt * (F0 + Fp) / M
    F1 = F + dt * D
    uu, uv, uF, ud, vv, vF, vd, FF, Fd, dd = P
    # A = Φ P (rows u, v, F, d; the symmetric entries read from the upper triangle)
    au_u = uu + dt * uv + c * uF + c3 * ud
    au_v = uv + dt * vv + c * vF + c3 * vd
    au_F = uF + dt * vF + c * FF + c3 * Fd
    au_d = ud + dt * vd + c * Fd + c3 * dd
    av_v = vv + e * vF + c * vd
    av_F = vF + e * FF + c * Fd
    av_d = vd + e * Fd + c * dd
    aF_F = FF + dt * Fd
    aF_d = Fd + dt * dd
    P = (
        au_u + dt * au_v + c * au_F + c3 * au_d + q_u,
        au_v + e * au_F + c * au_d,
        au_F + dt * au_d,
        au_d,
        av_v + e * av_F + c * av_d + q_v,
        av_F + dt * av_d,
        av_d,
        aF_F + dt * aF_d + q_F,
        aF_d,
        dd + q_D,
    )
    F = F1
    if has_u:
        u, v, F, D, P = kf_update_k(0, z_u, R_u, u, v, F, D, P)
    if has_F:
        u, v, F, D, P = kf_update_k(2, z_F, R_F, u, v, F, D, P)
    return u, v, F, D, P


def lag_sub_k(p, s, a, e, lo, hi):
    """`Actuator._step_window`, one sub-step of a lag from the opening `a`: the command profile `p` read
    as `ValveCommand.at` (the plant kernel's `command_at`) at the sub-step's middle `s` and clipped; the openings
    at the middle and the end."""
    tgm = command_at(p, s)
    tgm = lo if tgm < lo else (hi if tgm > hi else tgm)
    return tgm + (a - tgm) * e, tgm + (a - tgm) * e * e


def lag_window_k(p, area, e, lo, hi, mids, out):
    """A lag's whole-step window from `area` (sub-step middles `mids`), written into `out` (2 len(mids) + 1)."""
    out[0] = area
    a = area
    for j in range(len(mids)):
        am, a = lag_sub_k(p, mids[j], a, e, lo, hi)
        out[2 * j + 1] = am
        out[2 * j + 2] = a
    return out


def lag_window2_k(p, area, e, lo, hi, s0, s1):
    """`lag_window_k` for two sub-steps, as a tuple."""
    am0, a0 = lag_sub_k(p, s0, area, e, lo, hi)
    am1, a1 = lag_sub_k(p, s1, a0, e, lo, hi)
    return area, am0, a0, am1, a1

def est_gas_k(E, exact, u, v, a, p1, p2, T1m, T2m, F):
    """`StateEstimator._gas`: the GasState fields from the kinematics and the (bias-free) pressures; T2 the
    measured one when `exact` (and positive), else chamber 2's isentropic law; T1 from the gas law."""
    e = view_k(E, ESTIMATOR_DTYPE)
    R = e.R
    V1 = e.A1 * (e.h01 + u)
    V2 = e.A2 * (e.h02 - u)
    if exact and T2m > 0.0:
        T2 = T2m
    else:
        T2 = e.T02 * (p2 / e.p02) ** e.iso  # chamber 2 only loses gas: isentropic
    m2 = p2 * V2 / (R * T2)
    m1 = e.mtot - m2
    if m1 > 0.0:
        T1 = p1 * V1 / (m1 * R)
    elif T1m > 0.0:
        T1 = T1m
    else:
        T1 = e.T01
    return u, v, a, p1, p2, T1, T2, m1, m2, F


def est_gas_u_k(E, p1, p2, T1, T2):
    """`StateEstimator.gas_displacement` (control.md): u from the gas state with m1 + m2 = m (NaN when
    ill-conditioned)."""
    e = view_k(E, ESTIMATOR_DTYPE)
    R = e.R
    r1, r2 = p1 * e.A1 / (R * T1), p2 * e.A2 / (R * T2)
    den = r1 - r2
    if abs(den) < 0.05 * r2:
        return math.nan
    return (e.mtot - r1 * e.h01 - r2 * e.h02) / den


def est_pseudo_u_k(E, exact, closed, m2_track, p1, p2, T1m, T2m):
    """`StateEstimator._pseudo_u`: the displacement from the gas, (value, variance); chamber 2's rest mass
    while the valve has stayed `closed`, else its tracked mass `m2_track`."""
    e = view_k(E, ESTIMATOR_DTYPE)
    if exact and T1m > 0.0 and T2m > 0.0:
        u = est_gas_u_k(e, p1, p2, T1m, T2m)
        if math.isfinite(u):
            return u, 1e-12
    T2 = e.T02 * (p2 / e.p02) ** e.iso
    m2 = e.m02 if closed else m2_track
    V2 = m2 * e.R * T2 / p2
    u = e.h02 - V2 / e.A2
    s = V2 / (e.A2 * e.kappa * p2) * e.sigp
    return u, s * s + (0.0 if closed else 1e-10)


def est_track_k(E, m2, area, pp1, pp2, p1, p2):
    """`StateEstimator._track_mass`: chamber 2's gas mass `m2` after one sensor interval through the mean
    opening `area` (Eq. 2 at the interval's mean pressures, from (pp1, pp2) to (p1, p2))."""
    e = view_k(E, ESTIMATOR_DTYPE)
    pa, pb = 0.5 * (pp1 + p1), 0.5 * (pp2 + p2)
    T2 = e.T02 * (pb / e.p02) ** e.iso
    q, _ = flow_k(area, pb, T2, pa, T2, e.gR, e.qcr, e.cpsi, e.e1, e.e2, e.psimax)
    return m2 - q * e.dt


def est_fuse_k(E, S, y, valve):
    """`StateEstimator._fuse`'s numerics for one sample on the filter state `S` (updated in place), its readings
    `y` (`physics.plant.SENSOR_CHANNELS` order; the pressures bias-free, a missing, disabled or garbage
    acceleration or displacement NaN) and the valve state `valve` = (area, pp1, pp2, closed): the mean tracked
    opening over the last interval, the pressures at its start, whether the valve has stayed closed. The mass
    tracking (when `area` > 0), the displacement or its gas-state stand-in, the Kalman step with the measured
    pneumatic force (left in `S` as the last one), the state. Returns the GasState fields."""
    e = view_k(E, ESTIMATOR_DTYPE)
    s = view_k(S, FILTER_DTYPE)
    p1, p2, T1m, T2m, am, um = y
    area, pp1, pp2, closed = valve
    exact = e.exact > 0.0
    M = s.M
    Fp = p2 * e.A2 - p1 * e.A1
    m2_track = s.m2
    if area > 0.0:
        m2_track = est_track_k(e, m2_track, area, pp1, pp2, p1, p2)
        s.m2 = m2_track
    if math.isfinite(um):
        has_u, z_u, R_u = True, um, e.Ru
    else:
        ug, Rg = est_pseudo_u_k(e, exact, closed, m2_track, p1, p2, T1m, T2m)
        has_u, z_u, R_u = math.isfinite(ug), ug, Rg + e.Ru
    has_F = e.aen > 0.0 and math.isfinite(am)
    z_F = M * am + Fp if has_F else 0.0
    sP = s.P
    P = (sP[0], sP[1], sP[2], sP[3], sP[4], sP[5], sP[6], sP[7], sP[8], sP[9])
    u, v, F, D, P = kf_step_k((s.u, s.v, s.F, s.D), P, e.dt, M, s.Fpp, Fp, (s.qu, s.qv, e.qF, e.qD),
                              (has_u, z_u, R_u), (has_F, z_F, s.RF))
    s.u, s.v, s.F, s.D, s.Fpp = u, v, F, D, Fp
    for i in range(10):
        sP[i] = P[i]
    return est_gas_k(e, exact, u, v, (F - Fp) / M, p1, p2, T1m, T2m, F)


P_MAX = 1.0e8
"""Pressures above this (Pa) are garbage (`estimation.StateEstimator.update`)."""
STEP = Record("StepConstants", "bias1 bias2 uen stopf lead freeze d lo hi dt post rearm")
"""`Q`: the constants of a controller's one-call step (`strategies.ControllerFrame._kernel_constants`), fixed from
the onset on: the pressure biases, 1.0 / 0.0 for whether the displacement sensor is enabled, the stop fraction,
the opening lead, the freeze fraction, the stroke, the valve limits, the step, the opening after the stop, the
fraction of v0 that controls again after it (inf: never)."""
STRATEGY = Record("StrategyConstants", "lo hi dt nsdp standard bounded family horizon aplat")
"""`Z` (`strategies.ControllerFrame._strategy_constants`): the valve limits, the step, two_stage's SDP sub-steps,
constant_valve's 1.0 / 0.0 for the prediction step and the bounded minimisation, the assumed kinematics' family
(`KIN_*`) and horizon (s), AIA's plateau deceleration."""
STEP_DTYPE, STRATEGY_DTYPE = STEP.dtype, STRATEGY.dtype
BAD_BOUNDS = "the bounded SODP needs valve bounds that are finite and ordered"
"""Raised by `constant_valve_correct_k` (as `blocks.sodp_bounded`)."""
ST_NONE, ST_CLOSED, ST_OPEN, ST_SDP, ST_IDP, ST_SODP, ST_GIDP, ST_TRACK, ST_STOPPED = range(9)
"""The stage a one-call step planned (`strategies.FAST_STAGES` names them)."""
KIN_LINEAR, KIN_QUADRATIC, KIN_EXPONENTIAL = range(3)
"""The assumed-kinematics families of `gidp_correct_k` (`blocks.KINEMATICS_CODE` names them)."""
EXP_RATE = 3.0
"""The exponential family's decay of the discrepancy, e^-EXP_RATE per horizon (`blocks.exponential_kinematics`)."""
FAST_HANDOFF, FAST_PLANNED, FAST_ESTIMATED = 0, 1, 2
NO_STATE = (math.nan,) * 10
"""The state of a sample the one-call step hands off (none: NaN)."""
"""What a one-call step did: nothing (the sample is the Python path's: it changed no state); estimated and
planned; estimated only (the plan is the Python path's: a stop, a state that is not physical, ...)."""


def koc_k(u, v, d):
    """`blocks.koc`: Eq. 30, the divisor bounded by 1e-6 m (Python's max(d - u, 1e-6))."""
    den = d - u
    if 1e-6 > den:
        den = 1e-6
    return -v * v / (2.0 * den)


def stops_k(v, v_on, a_freeze, stop_fraction, lead):
    """Whether the object counts as stopped (`IPCController._plan`, `AIA._step`, the one-call step): its velocity
    at most `stop_fraction` of the onset's, or within the opening lead of a stop at the frozen target."""
    return v <= stop_fraction * v_on or v <= -a_freeze * lead


def rearms_k(v, v_on, rearm_fraction):
    """Whether an object counted as stopped is hit again (`IPCController._plan`, `stopped_step_k`): faster than
    `rearm_fraction` of the onset velocity; the strategy controls again."""
    return v > rearm_fraction * v_on


def target_k(u, v, v_on, a_freeze, freeze_fraction, d):
    """The KOC target (Eq. 30) of a step and the frozen one: below `freeze_fraction` of the onset velocity the
    target is frozen at its first value there (its divisor d - u vanishes at the end of the stroke).
    Returns (a_freeze, a_opt)."""
    if v < freeze_fraction * v_on:
        if math.isnan(a_freeze):
            a_freeze = koc_k(u, v, d)
        return a_freeze, a_freeze
    return a_freeze, koc_k(u, v, d)


def extremes_k(prof, n):
    """(max, min) of the first `n` samples of `prof` as Python's `max` and `min` give them (a NaN kept only in
    first place)."""
    top = prof[0]
    bottom = prof[0]
    for j in range(1, n):
        if prof[j] > top:
            top = prof[j]
        if prof[j] < bottom:
            bottom = prof[j]
    return top, bottom


def label_k(prof, n, lo, hi, default):
    """The stage of a plan (the first `n` samples of `prof`) at an extreme, else `default`
    (`strategies.IPCController._label` calls it too)."""
    top, bottom = extremes_k(prof, n)
    if top != top or bottom != bottom:
        return default
    if top <= lo:
        return ST_CLOSED
    if bottom >= hi:
        return ST_OPEN
    return default


def clip_k(prof, n, lo, hi, ext):
    """`strategies.IPCController._plan`'s clipping of the first `n` samples of `prof` in place (a NaN takes the
    extreme opening `ext`)."""
    for j in range(n):
        a = prof[j]
        prof[j] = ((lo if a < lo else (hi if a > hi else a)) if a == a else ext)


def usable_k(p1, p2):
    """Whether a sample's pressures can be used (`StateEstimator.update`, `est_moving_k`): both in (0, `P_MAX`)."""
    return 0.0 < p1 < P_MAX and 0.0 < p2 < P_MAX


def readings_k(ua, aa, u_enabled, u_max):
    """The displacement and acceleration readings a sample gives the filter (`StateEstimator.update`,
    `est_moving_k`): NaN for a missing, disabled or garbage one (|u| >= `u_max`, |a| >= 1e6 m/s²)."""
    um = ua if (u_enabled and math.isfinite(ua) and abs(ua) < u_max) else math.nan
    am = aa if (math.isfinite(aa) and abs(aa) < 1e6) else math.nan
    return um, am


def refine_k(S, a, dt):
    """The impact velocity's refinement (`StateEstimator.conclude`, `est_moving_k`): the estimated accelerations
    of the first `REFINE_STEPS` samples after the onset summed into `S`, v0 taken back from the filter after
    them (v - ∫a). Returns whether samples are still to come (False: later calls change nothing)."""
    s = view_k(S, FILTER_DTYPE)
    if s.nmov < REFINE_STEPS:
        s.nmov += 1.0
        s.suma += a
        if s.nmov == REFINE_STEPS:
            s.von = s.v - s.suma * dt
    return s.nmov < REFINE_STEPS


def physical_k(u, m1, m2, h01, h02):
    """Whether an estimated state is physical: both gas masses positive, the piston inside the cylinder."""
    return m1 > 0.0 and m2 > 0.0 and -h01 < u < h02


def est_moving_k(E, S, Q, y, valve):
    """`StateEstimator.update` of a sample while moving (no latency, saturation or mass identification; v0
    refined as `StateEstimator.conclude` does), its readings `y` as received (`physics.plant.SENSOR_CHANNELS`
    order: p1, p2, T1, T2, a, u) and the valve state `valve` (as `est_fuse_k`'s): (status, the state `x` as the
    10-tuple of `blocks.GasState`, the acceleration reading kept or NaN). FAST_HANDOFF before any change when a
    pressure is unusable, FAST_ESTIMATED when the state is not physical, else FAST_PLANNED."""
    e = view_k(E, ESTIMATOR_DTYPE)
    s = view_k(S, FILTER_DTYPE)
    q = view_k(Q, STEP_DTYPE)
    nan = math.nan
    p1, p2, T1m, T2m, aa, ua = y
    if not usable_k(p1, p2):
        return FAST_HANDOFF, NO_STATE, nan
    um, am = readings_k(ua, aa, q.uen > 0.0, 10.0 * e.h02)
    x = est_fuse_k(e, s, (p1 - q.bias1, p2 - q.bias2, T1m, T2m, am, um), valve)
    refine_k(s, x[2], e.dt)
    ok = physical_k(x[0], x[7], x[8], e.h01, e.h02)
    return FAST_PLANNED if ok else FAST_ESTIMATED, x, am


def stopped_step_k(E, S, Q, y, valve, a_freeze, prof):
    """A controller's step after the stop (`IPCController._plan`, `AIA._step`): the estimate of the sample `y`
    (`est_moving_k`), then the opening
    after the stop into `prof`; FAST_ESTIMATED (the Python path plans) when the object moves again faster than
    `Q.rearm` of v0 or the state is not physical. As `ipc_step_k` returns."""
    e = view_k(E, ESTIMATOR_DTYPE)
    s = view_k(S, FILTER_DTYPE)
    q = view_k(Q, STEP_DTYPE)
    status, x, am = est_moving_k(e, s, q, y, valve)
    if status == FAST_PLANNED and rearms_k(x[1], s.von, q.rearm):
        status = FAST_ESTIMATED
    prof[0] = q.post
    return (status, x, a_freeze, math.nan, am), math.nan, ST_STOPPED, 1


def ipc_prelude_k(E, S, Q, y, valve, a_freeze):
    """`est_moving_k` of the sample `y`, then `IPCController._plan` up to the KOC target: (status, the state `x` as
    the 10-tuple of `blocks.GasState`, a_freeze, a_opt, the acceleration reading kept or NaN). FAST_HANDOFF before
    any change when a pressure is unusable; FAST_ESTIMATED when the state is not physical or the object counts as
    stopped (the Python path plans)."""
    s = view_k(S, FILTER_DTYPE)
    q = view_k(Q, STEP_DTYPE)
    st, x, am = est_moving_k(E, s, q, y, valve)
    if st == FAST_HANDOFF:
        return FAST_HANDOFF, x, a_freeze, math.nan, math.nan
    u, v, v_on = x[0], x[1], s.von
    if st != FAST_PLANNED or stops_k(v, v_on, a_freeze, q.stopf, q.lead):
        return FAST_ESTIMATED, x, a_freeze, math.nan, am
    a_freeze, a_opt = target_k(u, v, v_on, a_freeze, q.freeze, q.d)
    return FAST_PLANNED, x, a_freeze, a_opt, am


def two_stage_correct_k(C, M, x, a_opt, Z, grid, prof):
    """`strategies.TwoStage.correct` with an ideal valve: SDP with the extreme opening (`two_stage_k`, `Z.n_sdp`
    sub-steps), the profile over `grid` into `prof` (unclipped): (a_pred, stage, the profile's length)."""
    c = view_k(C, MODEL_DTYPE)
    z = view_k(Z, STRATEGY_DTYPE)
    lo, hi = z.lo, z.hi
    a = x[2]
    ext = lo if a > a_opt else hi
    reached, sc, a_x = two_stage_k(c, M, x, a_opt, ext, z.dt, int(z.nsdp), grid, prof)
    if reached:
        return a_x, ST_IDP if sc < 1e-9 else ST_SDP, len(grid)
    prof[0] = ext
    return a_x, ST_CLOSED if ext <= lo else ST_OPEN, 1


def constant_valve_correct_k(C, M, x, a_opt, Z, grid, prof):
    """`strategies.ConstantValve.correct` (`constant_valve_k`: SDP first when `Z.standard`, SODP from the IDP guess
    when `Z.bounded`, else its closed form), the opening clipped into `prof[0]`: (a_pred, stage, 1). The bounded
    minimisation refuses valve bounds that are not finite and ordered."""
    c = view_k(C, MODEL_DTYPE)
    z = view_k(Z, STRATEGY_DTYPE)
    lo, hi = z.lo, z.hi
    bounded = z.bounded > 0.0
    if bounded and not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(BAD_BOUNDS)
    a = x[2]
    ext = lo if a > a_opt else hi
    reached, area_v, a_end = constant_valve_k(c, M, x, a_opt, ext, z.dt, lo, hi, z.standard > 0.0, bounded)
    if not reached:
        prof[0] = area_v
        return a_end, ST_CLOSED if area_v <= lo else ST_OPEN, 1
    if math.isfinite(area_v):  # Python's min(max(area, lo), hi), operand for operand
        area_c = lo if lo > area_v else area_v
        area_c = hi if hi < area_c else area_c
    else:
        area_c = lo
    prof[0] = area_c
    return a - 1.5 * (a - a_opt) if area_c == area_v else math.nan, label_k(prof, 1, lo, hi, ST_SODP), 1


def gidp_correct_k(C, M, x, a_opt, Z, taus, prof):
    """`strategies.AssumedKinematics.correct`: GIDP at the instants `taus` on the assumed kinematics of the family
    `Z.family` (`KIN_*`) that reach b_opt after `Z.horizon` seconds; a quadratic plan that turns and that the rig
    cannot start takes the linear one (`blocks.turns`). The profile into `prof` (unclipped): (a_pred, stage, n)."""
    c = view_k(C, MODEL_DTYPE)
    z = view_k(Z, STRATEGY_DTYPE)
    u, v, a = x[0], x[1], x[2]
    dt, lo, hi, h = z.dt, z.lo, z.hi, z.horizon
    family = int(z.family)
    n = len(taus)
    linear = family == KIN_LINEAR
    a_pred = math.nan
    if family == KIN_EXPONENTIAL:  # `blocks.exponential_kinematics`
        e0 = a - a_opt
        lam = EXP_RATE / h
        for j in range(n):
            ka, kv, ku, kj = exp_kin_k(a_opt, e0, lam, v, u, taus[j])
            prof[j] = idp_kin_k(c, M, x, ka, kv, ku, kj)
        a_pred = exp_kin_k(a_opt, e0, lam, v, u, dt)[0]
    elif family == KIN_QUADRATIC:  # `blocks.quadratic_kinematics`
        e0 = a - a_opt
        c1 = -4.0 * e0 / h
        c2 = 10.0 * e0 / (3.0 * h * h)
        for j in range(n):
            prof[j] = idp_at_k(c, M, x, (a, c1, c2, v, u), taus[j])
        a0 = prof[0]
        if c2 != 0.0 and 0.0 < -c1 / (2.0 * c2) < h and (a0 != a0 or (a0 < lo if a > a_opt else a0 > hi)):
            linear = True
        else:
            a_pred = a + c1 * dt + c2 * (dt * dt)
    if linear:  # `blocks.linear_kinematics`, b_opt by Eq. 62
        c1 = (0.5 * (3.0 * a_opt - a) - a) / h
        for j in range(n):
            prof[j] = idp_at_k(c, M, x, (a, c1, 0.0, v, u), taus[j])
        a_pred = a + c1 * dt + 0.0 * (dt * dt)
    return a_pred, label_k(prof, n, lo, hi, ST_GIDP), n


def correct_k(kind, C, M, x, a_opt, Z, grid, prof):
    """The correction of the IPC strategy `kind` (`SPAN_*`) from the state `x` (the `blocks.GasState` fields) for
    the KOC target `a_opt`, its constants `Z` and its profile instants `grid`, into `prof`: (a_pred, stage, the
    profile's length). What the strategies' `correct` and the one-call step (`ipc_step_k`) both call."""
    c = view_k(C, MODEL_DTYPE)
    z = view_k(Z, STRATEGY_DTYPE)
    if kind == SPAN_TWO_STAGE:
        return two_stage_correct_k(c, M, x, a_opt, z, grid, prof)
    if kind == SPAN_CONSTANT_VALVE:
        return constant_valve_correct_k(c, M, x, a_opt, z, grid, prof)
    return gidp_correct_k(c, M, x, a_opt, z, grid, prof)


def ipc_step_k(kind, E, S, C, M, Q, Z, grid, y, valve, a_freeze, prof):
    """`ipc_prelude_k` of the sample `y` (`est_moving_k`), then the strategy's correction (`correct_k`) and the
    clipping (`clip_k`), into `prof`: (the prelude's tuple, a_pred, stage, the profile's length; -1 when the
    strategy's numerics raised, which the Python path then meets and reports)."""
    c = view_k(C, MODEL_DTYPE)
    e = view_k(E, ESTIMATOR_DTYPE)
    s = view_k(S, FILTER_DTYPE)
    q = view_k(Q, STEP_DTYPE)
    z = view_k(Z, STRATEGY_DTYPE)
    r = ipc_prelude_k(e, s, q, y, valve, a_freeze)
    if r[0] != FAST_PLANNED:
        return r, math.nan, ST_NONE, 0
    x, a_opt = r[1], r[3]
    a = x[2]
    try:
        a_pred, stage, n = correct_k(kind, c, M, x, a_opt, z, grid, prof)
    except Exception:  # noqa: BLE001 - the Python path plans again, meets the error and reports it
        return r, math.nan, ST_NONE, -1
    clip_k(prof, n, q.lo, q.hi, q.lo if a > a_opt else q.hi)
    return r, a_pred, stage, n


def mean_opening_k(prof, n):
    """`StateEstimator._track_area`: the exact mean of the first `n` samples of a command's profile joined
    linearly over its step (0.0 when not positive); the sum from the first sample on, one by one."""
    if n == 1:
        area = prof[0]
    else:
        total = 0.0
        for j in range(n):
            total += prof[j]
        area = (total - 0.5 * (prof[0] + prof[n - 1])) / (n - 1)
    return area if area > 0.0 else 0.0


def clock_k():
    """Wall clock, ns (`time.perf_counter_ns`; the compiled copy reads it in numba's object mode)."""
    return time.perf_counter_ns()


SPAN_TWO_STAGE, SPAN_CONSTANT_VALVE, SPAN_GIDP, SPAN_AIA = range(4)
"""The strategies `ipc_span_k` runs: the IPC kernels, and AIA's schedule played back."""
LOOP = Record("SpanConstants", "lo hi lot hit impact vstop npost nmax zero")
"""`ipc_span_k`'s loop constants `D` (`impact_run.ImpactRun.drive`'s, a float array of `LOOP.size`, read by name
through `LOOP_DTYPE`): the valve limits, the same widened by the clamp tolerance, the impact time, v_stop, the
steps after the stop, the last step, 0 °C in K."""
SPAN = Record("SpanState", "k t m:6 row:15 area pp1 pp2 closed afreeze stopat clamped n nlast done bottomed ameas"
                           " g:10 kplan stopped postk")
"""`ipc_span_k`'s loop state `L`, read and written (a float array of `L_SIZE`, read by name through `SPAN_DTYPE`):
the step k and its time t, its measured values m (the sensor sample's order), the truth row filed with it, the
next step's mean tracked opening and last pressures, whether the valve has stayed closed, a_freeze, the step of
the stop (-1: none), the clamped commands, the rows filed by the span, the last command's length, 1.0 once the run
is over, 1.0 once an end stop was hit, the last finite acceleration reading (NaN: none), the last estimated
GasState g, AIA's next schedule row, 1.0 when the controller counts the object as stopped (a span then plays the
opening after the stop: `stopped_step_k`), the steps after the stop."""
LOOP_DTYPE, SPAN_DTYPE = LOOP.dtype, SPAN.dtype
(L_K, L_T, L_M, L_ROW, L_AREA, L_PP1, L_PP2, L_CLOSED, L_AFREEZE, L_STOPAT, L_CLAMPED, L_N, L_NLAST, L_DONE,
 L_BOTTOMED, L_AMEAS, L_G, L_KPLAN, L_STOPPED, L_POSTK) = SPAN.offsets.values()
L_SIZE = SPAN.size
"""`L`'s fields as indices of the flat array its holders fill (`SPAN.offsets`)."""


def aia_step_k(E, S, Q, sched, k_plan, y, valve, prof):
    """`strategies.AIA._step` once its schedule is planned: the estimate of the sample `y` (`ipc_prelude_k`, which
    tells the stop
    and a state that is not physical), then the schedule's row `k_plan` (its last opening held past its end),
    into `prof`: (the prelude's tuple, a_pred NaN, stage, the profile's length); its a_opt is -a_plat and its
    ΔF none (`ipc_span_k` files them so)."""
    e = view_k(E, ESTIMATOR_DTYPE)
    s = view_k(S, FILTER_DTYPE)
    q = view_k(Q, STEP_DTYPE)
    r = ipc_prelude_k(e, s, q, y, valve, math.nan)
    if r[0] != FAST_PLANNED:
        return r, math.nan, ST_NONE, 0
    stage, n = aia_row_k(sched, k_plan, q.lo, prof)
    return r, math.nan, stage, n


def aia_row_k(sched, k_plan, lo, prof):
    """`strategies.AIA._step`'s opening: the schedule's row `k_plan` into `prof`, its last opening held past the
    schedule's end: (stage, the profile's length), closed where the row stays at most `lo`, else tracking."""
    rows = sched.shape[0]
    row = sched[min(k_plan, rows - 1)]
    if k_plan >= rows:
        n = 1
        prof[0] = row[row.shape[0] - 1]
    else:
        n = row.shape[0]
        for j in range(n):
            prof[j] = row[j]
    return ST_CLOSED if extremes_k(prof, n)[0] <= lo else ST_TRACK, n


def ipc_span_k(ctrl, D, L, rows, stage_index, plant, prof, last):
    """`impact_run.ImpactRun.drive` after the impact with an IPC controller's one-call step, step after step in one
    call: the sample as received (K -> °C -> K), the step, the trace row into `rows` (`row_k`: the one layout), the
    command (within the valve's limits) to the plant (`advance_k`), the stop rule (`stop_rule_k`: the one copy). The
    controller `ctrl` = (kind, Z, grid, sched, E, S, C, M, Q, Sb) (`strategies.ControllerFrame.span_args`):
    `ipc_step_k` of `kind`, its constants `Z`, on the profile instants `grid` (AIA: its schedule `sched` played
    back, the estimator only telling the stop), the estimator's records `E`, `S`, the model's `C` and mass `M`, the
    step's constants `Q`, the copy of `S` that a step it hands off puts back (`Sb`); the plant `plant` = (x, st,
    targets, AC, P, out), `advance_k`'s (`impact_run`'s `Stepper`). Ends with the run (`L`'s done), or before a step
    that the one-call step does not plan itself (the filter state `S` put back as it was); the Python path takes
    that step. `last` gets the last command's profile. Each step's controller time is read with `clock_k` (µs, the
    row's compute_us: the wall time of the controller's kernel call, which is also its own time)."""
    kind, Z, grid, sched, E, S, C, M, Q, Sb = ctrl
    x, st, targets, AC, P, out = plant
    d = view_k(D, LOOP_DTYPE)
    sp = view_k(L, SPAN_DTYPE)
    lo, lo_t, hi_t = d.lo, d.lot, d.hit
    z = d.zero
    rule = (d.impact, d.vstop, int(d.npost), int(d.nmax))  # `stop_rule_k`'s (`impact_run.StopRule`)
    k = int(sp.k)
    n_rows = int(sp.n)
    stop_at = int(sp.stopat)
    area, pp1, pp2 = sp.area, sp.pp1, sp.pp2
    closed = sp.closed > 0.0
    a_freeze = sp.afreeze
    stopped = sp.stopped > 0.0
    m, g, truth = sp.m, sp.g, sp.row  # the vectors bound once (views of `L`)
    ns = S.shape[0]
    while True:
        y = (m[0], m[1], (m[2] - z) + z, (m[3] - z) + z, m[4], m[5])
        valve = (area, pp1, pp2, closed)
        for i in range(ns):
            Sb[i] = S[i]
        c0 = clock_k()
        if stopped:
            res = stopped_step_k(E, S, Q, y, valve, a_freeze, prof)
        elif kind != SPAN_AIA:
            res = ipc_step_k(kind, E, S, C, M, Q, Z, grid, y, valve, a_freeze, prof)
        else:
            res = aia_step_k(E, S, Q, sched, int(sp.kplan), y, valve, prof)
        us = (clock_k() - c0) * 1e-3
        r, a_pred, stage, n = res
        if r[0] != FAST_PLANNED or n < 0:
            for i in range(ns):
                S[i] = Sb[i]
            break
        x_est = r[1]
        pp1, pp2 = x_est[3], x_est[4]
        if stopped:
            sp.postk += 1.0
        if kind == SPAN_AIA:
            sp.kplan += 1.0
        else:
            a_freeze = r[2]
        if r[4] == r[4]:
            sp.ameas = r[4]
        for i in range(10):
            g[i] = x_est[i]
        top, bottom = extremes_k(prof, n)
        if closed and top > lo:
            closed = False
        area = mean_opening_k(prof, n)
        for j in range(n):
            last[j] = prof[j]
        sp.nlast = n
        if kind == SPAN_AIA:
            a_opt, dF = math.nan if stopped else -view_k(Z, STRATEGY_DTYPE).aplat, math.nan
        else:
            a_opt, dF = r[3], x_est[9]
        row_k(rows[n_rows], truth, m, a_opt, dF, a_pred, stage_index[stage], prof[0], prof[n - 1], us)
        n_rows += 1
        if bottom < lo_t or top > hi_t:
            sp.clamped += 1.0
        advance_k(k, x, st, prof[:n], targets, AC, P, None, out)
        if out[18] > 0.0:
            sp.bottomed = 1.0
        for i in range(N_TRUTH):
            truth[i] = out[i]
        for i in range(N_SAMPLE):  # ideal sensors
            m[i] = out[SENSED[i]]
        sp.t = out[0]
        stop_at, end = stop_rule_k(k, out[0], out[2], stop_at, rule)
        if end:
            sp.done = 1.0
            k += 1
            break
        k += 1
    sp.k, sp.n, sp.stopat = k, n_rows, stop_at
    sp.area, sp.pp1, sp.pp2, sp.closed, sp.afreeze = area, pp1, pp2, 1.0 if closed else 0.0, a_freeze
