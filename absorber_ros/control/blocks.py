"""The IPC blocks (control.md, Figs. 5-6), each a separate, testable unit.

- `koc`: kinematic block, Kinematic Optimality Condition (Eq. 30)
- `identify`: identification block, the force difference ΔF (Eq. 38)
- `StepModel`: the one-step predictive model (Eqs. 39-44), a simplification of the plant's model
  that reuses the gas and valve laws of `physics.gas` (no second copy)
- `sdp`: Straightforward Dynamics Prediction with an extreme valve (Eq. 47)
- `inverse_dynamics`: IDP (Eqs. 48-53) and Generalised IDP (Eqs. 59-69) for a kinematics family
- `sodp_bounded`, `sodp_linear`: Sub-Optimal Dynamics Prediction (Eqs. 54-58)

Hot-path code on plain Python floats (NumPy scalar arithmetic is several times slower); the loops
(`StepModel.integrate`, `sdp`, `step_cost`, `sodp_bounded`, `inverse_dynamics`) run in `control/_kernel`,
compiled by numba when it is installed (`control/kernel.py`), the same source as plain Python otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from ..physics.plant import ValveCommand
from . import _kernel as _k
from .base import ControllerConfig
from .kernel import KernelUser, kernel


class GasState(NamedTuple):
    """The (estimated) rig state at one instant: kinematics, both chambers and the identified ΔF."""

    u: float
    v: float
    a: float
    p1: float
    p2: float
    T1: float
    T2: float
    m1: float
    m2: float
    dF: float


_new = tuple.__new__


class Samples:
    """Equally spaced samples over [0, 1] as an `at(s)` function (the actual opening over a window)."""

    __slots__ = ("n", "v")

    def __init__(self, v: tuple[float, ...]) -> None:
        self.v = v
        self.n = len(v) - 1

    def at(self, s: float) -> float:
        x = s * self.n
        i = int(x)
        if i >= self.n:
            return self.v[-1]
        return self.v[i] + (self.v[i + 1] - self.v[i]) * (x - i)


def koc(u: float, v: float, d: float, eps: float = 1e-6) -> float:
    """Eq. 30: the constant acceleration that stops the object exactly at `d`, -v²/(2 (d - u)).

    `eps` (m) bounds the divisor so that the condition stays finite at the end of the stroke.
    """
    return -v * v / (2.0 * max(d - u, eps))


def identify(mass: float, a: float, p1: float, p2: float, A1: float, A2: float) -> float:
    """Eq. 38: ΔF = F_ext - F_dist = M a + F_pneu, assumed constant over the coming step (N)."""
    return mass * a + p2 * A2 - p1 * A1


class StepModel(KernelUser):
    """One-step predictive model (Eqs. 39-44) from the state at `t_i` with ΔF frozen.

    States ``u, v, m2``: ``m1 = m - m2``; ``p2`` from the upstream isentropic relation
    ``p2 V2^κ / m2^κ = p2_i V2_i^κ / m2_i^κ``; ``p1`` from the step's energy balance
    ``½ M v_i² - ½ M v² + ΔF (u - u_i) = (p1 V1 + p2 V2 - p1_i V1_i - p2_i V2_i)/(κ-1)``;
    the valve flow from `physics.gas.orifice_flow` (the plant's law); ``M a = ΔF - F_pneu``.
    The model's arithmetic is `control/_kernel` (`begin_k` ... `state_k`, `integrate_k`), compiled or not.
    """

    KERNEL_ATTR = "K"

    def __init__(self, cfg: ControllerConfig, mass: float | None = None) -> None:
        self.cfg = cfg
        self.g = cfg.gas
        self.A1, self.A2, self.h01, self.h02 = cfg.A1, cfg.A2, cfg.h01, cfg.h02
        self.k = cfg.kappa
        self.R = cfg.R
        self.M = float(cfg.mass if mass is None else mass)
        g = self.g
        self.K = kernel()
        self.C = _k.MODEL.new(self.K is _k, A1=self.A1, A2=self.A2, h01=self.h01, h02=self.h02, kappa=self.k, R=self.R,
                              gR=g.R, qcr=g.q_cr, cpsi=g.c_psi, e1=g.e1, e2=g.e2, psimax=g.psi_max)

    @property
    def C(self) -> Any:
        """The model's constants, the record `_kernel.MODEL` (floats, in the container the kernel copy `K` takes)."""
        return self._C

    @C.setter
    def C(self, value: Any) -> None:
        """A record of either copy, or its flat floats in `MODEL`'s order: kept as the container `K` takes."""
        self._C = _k.MODEL.convert(value, self.K is _k)

    def __setstate__(self, d: dict) -> None:
        """As `KernelUser`'s, with `C` in the container the kernel found here takes."""
        super().__setstate__(d)
        self.C = self._C

    def begin(self, x: GasState) -> None:
        """Freeze the step's reference state: its energy `Ei`, gas mass `m`, isentropic constant `c2` and kinetic
        energy `Kv` (`_kernel.begin_k`, the one copy of Eqs. 41-44's constants; the NMPC's model takes them)."""
        self.Ei, self.m, self.c2, self.Kv = map(float, _k.begin_k(self.C, self.M, x.u, x.v, x.p1, x.p2, x.m1, x.m2))

    def integrate(self, x: GasState, area: Callable[[float], float], duration: float, n: int = 2) -> GasState:
        """Predict the state after `duration` under the opening `area(s)`, s in [0, 1] (RK4, `n` steps).

        A `ValveCommand.at` or `Samples.at` is read inside the kernel; any other callable is sampled
        at the 2 n + 1 points first. (Unlike `begin`, leaves no step reference behind.)"""
        own = getattr(area, "__self__", None)
        tp = type(own)
        if tp is ValveCommand:
            prof, mode = own.profile, _k.AT_COMMAND  # type: ignore[union-attr]
        elif tp is Samples:
            prof, mode = own.v, _k.AT_SAMPLES  # type: ignore[union-attr]
        else:
            pts = [area(0.0)]
            for j in range(n):
                s0, s1 = j / n, (j + 1) / n
                pts.append(area(0.5 * (s0 + s1)))
                pts.append(area(s1))
            prof, mode = tuple(float(a) for a in pts), _k.AT_GIVEN
        t = self.K.integrate_k(self.C, self.M, x[:], prof, mode, duration, n)
        return _new(GasState, t)


# ----------------------------------------------------------------------------- SDP (Eq. 47)

class SDPResult(NamedTuple):
    """Outcome of the straightforward prediction with an extreme valve."""

    reached: bool
    """Whether the predicted `a` reaches the target inside the step."""
    s: float
    """Fraction of the step at which it does (1.0 when it does not)."""
    state: GasState
    """Predicted state at `s`."""
    area: float
    """The extreme opening used."""


def extreme_area(cfg: ControllerConfig, a: float, a_target: float) -> float:
    """Eq. 47: closed valve when the deceleration is too small (a > a_opt), fully open otherwise."""
    return cfg.area_min if a > a_target else cfg.area_max


def sdp(model: StepModel, x: GasState, a_target: float, dt: float, n: int = 4,
        area_fn: Callable[[float], float] | None = None) -> SDPResult:
    """Straightforward Dynamics Prediction: integrate with the extreme valve and find `t_cc`.

    Returns where the predicted acceleration first crosses `a_target` inside the step (linear
    interpolation between RK4 sub-steps, then an RK4 step to that instant for the state).
    `area_fn(s)` (s in [0, 1] of the step): the actual opening while the valve is commanded to the
    extreme, for an actuator that gets there with a lag (default: the extreme at once).
    """
    area = extreme_area(model.cfg, x.a, a_target)
    if area_fn is None:
        flag, s, st = model.K.sdp_k(model.C, model.M, x[:], a_target, area, dt, n)
        if flag < 0:
            return SDPResult(True, 0.0, x, area)
        return SDPResult(flag == 1, s, _new(GasState, st), area)
    pts: list[float] = []
    for j in range(n):
        s0 = j / n
        pts += (float(area_fn(s0)), float(area_fn(s0 + 0.5 / n)), float(area_fn(s0 + 1.0 / n)))
    K, C, M = model.K, model.C, model.M
    xt = x[:]
    flag, j, f, u, v, m2, st = K.sdp_given_k(C, M, xt, a_target, dt, n, tuple(pts))
    if flag < 0:
        return SDPResult(True, 0.0, x, area)
    if flag == 0:
        return SDPResult(False, 1.0, _new(GasState, st), area)
    s0 = j / n
    st = K.rk4_from_k(C, M, xt, u, v, m2, f * (dt / n), pts[3 * j], float(area_fn(s0 + 0.5 * f / n)),
                      float(area_fn(s0 + f / n)))
    return SDPResult(True, (j + f) / n, _new(GasState, st), area)


# ----------------------------------------------------------------------------- IDP / GIDP (Eqs. 48-53, 59-69)

Kinematics = Callable[[float], tuple[float, float, float, float]]
"""τ (s from the base instant) -> (a, v, u, jerk) of an assumed motion."""


def polynomial_kinematics(x: GasState, c1: float, c2: float = 0.0, c0: float | None = None) -> Kinematics:
    """a(τ) = c0 + c1 τ + c2 τ² from the base state `x` (c0 defaults to x.a), with v, u integrated."""
    a0 = x.a if c0 is None else c0
    v0, u0 = x.v, x.u

    def kin(t: float) -> tuple[float, float, float, float]:
        return _k.poly_kin_k(a0, c1, c2, v0, u0, t)  # type: ignore[no-any-return]

    kin.poly = (a0, c1, c2, v0, u0)  # type: ignore[attr-defined]  # lets inverse_dynamics run it in the kernel
    return kin


def inverse_dynamics(model: StepModel, x: GasState, kin: Kinematics, taus: Sequence[float]) -> list[float]:
    """Valve areas that make the rig follow the kinematics `kin` from the base state `x`.

    At each τ: the pneumatic force follows the motion equation, F_pneu = F_pneu_i - M (a* - a_i)
    (Eqs. 49/66); with the energy balance (Eqs. 51/68) this is a 2×2 linear system for p1, p2;
    m2 from the isentropic relation (Eqs. 52/69); T2 = p2 V2/(m2 R); ṁ2 from the time derivative of
    the same relations (p1' V1 + p2' V2 = κ v F_pneu, p2' A2 - p1' A1 = -M jerk); Av from Eq. 53.
    Unclipped: a negative area means the valve cannot follow (it asks for gas into chamber 2).
    """
    poly = getattr(kin, "poly", None)
    if poly is not None:
        return inverse_dynamics_poly(model, x, poly, taus)
    K, C, M = model.K, model.C, model.M
    ex = getattr(kin, "exp", None)
    if ex is not None and len(taus) > 0:  # `exponential_kinematics`: the whole loop in the kernel
        out: list[float] | np.ndarray = list(taus) if K is _k else np.array(taus, dtype=float)
        K.inverse_dynamics_exp_k(C, M, x[:], ex, out)
        return out if isinstance(out, list) else out.tolist()  # type: ignore[no-any-return]
    xt = x[:]
    return [K.idp_kin_k(C, M, xt, *kin(tau)) for tau in taus]


def inverse_dynamics_poly(model: StepModel, x: GasState, poly: tuple[float, float, float, float, float],
                          taus: Sequence[float]) -> list[float]:
    """`inverse_dynamics` for the kinematics a0 + c1 τ + c2 τ² (poly = (a0, c1, c2, v0, u0), as
    `polynomial_kinematics` builds them), in the kernel."""
    if len(taus) == 0:
        return []
    K = model.K
    if len(taus) == 1:  # one instant: `idp_at_k` itself (IDP's plateau opening, SODP's guess)
        return [K.idp_at_k(model.C, model.M, x[:], poly, taus[0])]
    if len(taus) == 3 or len(taus) == 5:  # the step's start, middle, end (linear) or the curved families' five
        f = K.inverse_dynamics3_k if len(taus) == 3 else K.inverse_dynamics5_k
        return list(f(model.C, model.M, x[:], poly, *taus))
    if K is _k:
        out = list(taus)
        K.inverse_dynamics_k(model.C, model.M, x[:], poly, out)
        return out
    arr = np.array(taus, dtype=float)
    K.inverse_dynamics_k(model.C, model.M, x[:], poly, arr)
    return arr.tolist()  # type: ignore[no-any-return]


def gidp_linear_target(a_i: float, a_opt: float) -> float:
    """Eq. 62 (derived): b_opt = (3 a_opt - a_i)/2 minimises ∫_0^1 (a_i (1-s) + b s - a_opt)² ds."""
    return 0.5 * (3.0 * a_opt - a_i)


def linear_kinematics(x: GasState, a_opt: float, dt: float) -> Kinematics:
    """Eq. 60: a(t) = a_i + (b_opt - a_i) τ/Δt."""
    return polynomial_kinematics(x, (gidp_linear_target(x.a, a_opt) - x.a) / dt)


def quadratic_kinematics(x: GasState, a_opt: float, dt: float) -> Kinematics:
    """a(t) = a_i + c1 τ + c2 τ² minimising ∫_0^1 (a - a_opt)² ds: c1 = -4 e0/Δt, c2 = 10 e0/(3 Δt²).

    (e0 = a_i - a_opt; the best L2 approximation of -e0 in span{s, s²}; ends at e0/3.)
    """
    e0 = x.a - a_opt
    return polynomial_kinematics(x, -4.0 * e0 / dt, 10.0 * e0 / (3.0 * dt * dt))


def exponential_kinematics(x: GasState, a_opt: float, dt: float, rate: float = _k.EXP_RATE) -> Kinematics:
    """a(t) = a_opt + (a_i - a_opt) exp(-rate τ/Δt): the discrepancy decays by e^-rate per step."""
    e0 = x.a - a_opt
    lam = rate / dt
    v0, u0 = x.v, x.u

    def kin(t: float) -> tuple[float, float, float, float]:
        return _k.exp_kin_k(a_opt, e0, lam, v0, u0, t)  # type: ignore[no-any-return]

    kin.exp = (a_opt, e0, lam, v0, u0)  # type: ignore[attr-defined]  # lets inverse_dynamics run it in the kernel
    return kin


KINEMATICS: dict[str, Callable[[GasState, float, float], Kinematics]] = {
    "linear": linear_kinematics,
    "quadratic": quadratic_kinematics,
    "exponential": exponential_kinematics,
}
KINEMATICS_CODE = {"linear": _k.KIN_LINEAR, "quadratic": _k.KIN_QUADRATIC, "exponential": _k.KIN_EXPONENTIAL}
"""Each family's code in the kernel's correction (`_kernel.gidp_correct_k`)."""


def turns(kin: Kinematics, h: float) -> bool:
    """Whether the assumed acceleration turns within the horizon `h`: a polynomial one whose derivative
    c1 + 2 c2 τ changes sign in (0, h) (the quadratic family passes a_opt and comes back at τ = 0.6 h).

    Such a plan that the rig cannot start (its first opening out of reach) is computed on a trajectory the
    rig is not on: its later openings relax a deceleration never reached, and open the valve at the end of
    every step while the pressure is still building (7.5 kg at 3 m/s bottomed, ratio 84.6).
    `AssumedKinematics` then takes the linear family's plan for the step, which only moves towards a_opt."""
    poly = getattr(kin, "poly", None)
    if poly is None:
        return False
    c1, c2 = poly[1], poly[2]
    return bool(c2 != 0.0 and 0.0 < -c1 / (2.0 * c2) < h)


def idp(model: StepModel, x: GasState, taus: Sequence[float]) -> list[float]:
    """Eqs. 48-53: hold the acceleration at x.a from the base state (constant pneumatic force)."""
    return inverse_dynamics_poly(model, x, (x.a, 0.0, 0.0, x.v, x.u), taus)  # polynomial_kinematics(x, 0.0).poly


# ----------------------------------------------------------------------------- SODP (Eqs. 54-58)

def step_cost(model: StepModel, x: GasState, area: float, a_opt: float, dt: float, n: int = 4) -> float:
    """Eq. 55: ∫_{t_i}^{t_i+Δt} (a(Av, t) - a_opt)² dt on the predictive model (RK4 + Simpson)."""
    return float(model.K.step_cost_k(model.C, model.M, x[:], area, a_opt, dt, n))


def sodp_bounded(model: StepModel, x: GasState, a_opt: float, dt: float, guess: float | None = None,
                 xatol: float = _k.SODP_XATOL) -> float:
    """Eqs. 55-56: bounded scalar minimisation of `step_cost` over [Av_min, Av_max] near the IDP guess.

    The cost is convex in Av; the search starts on a bracket around the guess and widens to the
    full range if the minimum sits on the bracket's edge (`_kernel.sodp_bounded_k`). The minimiser is
    SciPy's bounded Brent (`minimize_scalar(method="bounded")`), step for step in the kernel (`fminbound_k`).
    """
    cfg = model.cfg
    lo, hi = float(cfg.area_min), float(cfg.area_max)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"valve bounds [{lo}, {hi}] must be finite and ordered")
    xt = tuple(map(float, x))
    g = float(guess) if guess is not None else math.nan
    return float(model.K.sodp_bounded_k(model.C, float(model.M), xt, float(a_opt), float(dt), g, lo, hi, float(xatol)))


def sodp_linear(model: StepModel, x: GasState, a_opt: float, dt: float) -> float:
    """Eqs. 57-58: closed-form constant opening from one explicit Euler step of the predictive model.

    One Euler step gives the end-of-step acceleration a_1(Av), affine in Av (the flow is linear in
    the area at the step's start); with a linear in time over the step the cost
    ∫_0^1 (e0 + (a_1 - a_i) s)² ds is minimal at a_1 = a_i - 3 e0/2 (e0 = a_i - a_opt).
    Unclipped. In the kernel (`_kernel.sodp_linear_k`).
    """
    cfg = model.cfg
    return model.K.sodp_linear_k(model.C, model.M, x[:], a_opt, dt, cfg.area_min, cfg.area_max)  # type: ignore[no-any-return]