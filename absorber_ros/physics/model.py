"""The full six-state model (Eqs. 1-10) with the plant's extensions, and the simplified model.

State vector of the full model (``X_*`` indices): the six physical states ``u, v, m1, m2, T1, T2``
followed by bookkeeping integrals used by the energy balance and the metrics:
``W_dist = ∫F_dist v``, ``W_ext = ∫F_ext v``, ``W_pneu = ∫F_pneu v``, ``Q_in = ∫(Q1+Q2)``,
``W_stop = ∫F_stop v``, ``H_out`` (enthalpy to ambient), ``m_out`` (mass to ambient).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import ScenarioError
from ..params import Scenario
from .gas import GasConstants, orifice_flow

X_U, X_V, X_M1, X_M2, X_T1, X_T2, X_WDIST, X_WEXT, X_WPNEU, X_QIN, X_WSTOP, X_HOUT, X_MOUT = range(13)
N_STATE = 13

ForceLaw = Callable[[float, float, float], float]


@dataclass(frozen=True)
class Forces:
    """Forces at one instant (N); F_abs = F_pneu + F_dist + F_stop (Eq. 32)."""

    F_pneu: float
    F_dist: float
    F_ext: float
    F_stop: float
    p1: float
    p2: float
    a: float

    @property
    def F_abs(self) -> float:
        return self.F_pneu + self.F_dist + self.F_stop


def load_force_law(spec: str | None) -> ForceLaw | None:
    """Resolve a user force law ``'module:function'`` to ``f(t, u, v) -> N``."""
    if not spec:
        return None
    mod_name, _, fn_name = spec.partition(":")
    if not fn_name:
        raise ScenarioError("disturbance.custom", f"{spec!r} must be 'module:function'")
    try:
        fn = getattr(importlib.import_module(mod_name), fn_name)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError("disturbance.custom", f"cannot load {spec!r}: {exc}") from exc
    if not callable(fn):
        raise ScenarioError("disturbance.custom", f"{spec!r} is not callable")
    return fn


def external_force(s: Scenario) -> Callable[[float], float] | None:
    """F_ext(t) from the scenario's pulses (t from the impact), or None when there are none."""
    pulses = [(p.time, p.duration, p.force, p.shape == "half_sine") for p in s.impact.pulses]
    if not pulses:
        return None

    def f_ext(t: float) -> float:
        total = 0.0
        for t0, dur, force, sine in pulses:
            if t0 <= t < t0 + dur:
                total += force * math.sin(math.pi * (t - t0) / dur) if sine else force
        return total

    return f_ext


class FullModel:
    """Right-hand side of the plant's full model for one scenario (constants bound once)."""

    def __init__(self, s: Scenario, force_law: ForceLaw | None = None) -> None:
        r, g = s.rig, s.gas
        self.s = s
        self.gas = GasConstants.of(g.R, g.kappa)
        self.A1, self.A2 = r.A1, r.A2
        self.custom = force_law if force_law is not None else load_force_law(s.disturbance.custom)
        self.f_ext = external_force(s)
        perim = 2.0 * math.sqrt(math.pi * r.A1), 2.0 * math.sqrt(math.pi * r.A2)
        self.heat = s.heat.coefficient
        self.perim = perim

    def initial_state(self) -> list[float]:
        r, R = self.s.rig, self.s.gas.R
        m1 = r.p01 * r.V01 / (R * r.T01)
        m2 = r.p02 * r.V02 / (R * r.T02)
        x = [0.0] * N_STATE
        x[X_M1], x[X_M2], x[X_T1], x[X_T2] = m1, m2, r.T01, r.T02
        return x

    def pressures(self, x: list[float]) -> tuple[float, float]:
        r, R = self.s.rig, self.s.gas.R
        u = x[X_U]
        return (x[X_M1] * R * x[X_T1] / (self.A1 * (r.h01 + u)), x[X_M2] * R * x[X_T2] / (self.A2 * (r.h02 - u)))

    def dist_force(self, t: float, u: float, v: float) -> float:
        d = self.s.disturbance
        f = d.stiffness * u + d.damping * v
        if d.friction:
            f += d.friction * math.tanh(v / d.friction_velocity)
        if self.custom is not None:
            f += float(self.custom(t, u, v))
        return f

    def stop_force(self, u: float, v: float) -> float:
        r = self.s.rig
        if u > r.stop_high:
            return max(0.0, r.stop_stiffness * (u - r.stop_high) + r.stop_damping * v)
        if u < r.stop_low:
            return min(0.0, r.stop_stiffness * (u - r.stop_low) + r.stop_damping * v)
        return 0.0

    def rhs(self, t: float, x: list[float], area: float, mass: float, leak: bool) -> list[float]:
        """dx/dt of the full model at time `t` (from the impact) for valve area `area` (m²)."""
        s, g = self.s, self.gas
        r = s.rig
        R, cv, cp = g.R, g.cv, g.cp
        u, v, m1, m2, T1, T2 = x[0], x[1], x[2], x[3], x[4], x[5]
        A1, A2 = self.A1, self.A2
        V1 = A1 * (r.h01 + u)
        V2 = A2 * (r.h02 - u)
        p1 = m1 * R * T1 / V1
        p2 = m2 * R * T2 / V2
        # flow from 2 to 1 through the valve (and the inter-chamber leak)
        a_between = area + (s.leakage.area_between if leak else 0.0)
        q21, T_up = orifice_flow(a_between, p2, T2, p1, T1, g)
        # energy terms (W): enthalpy in minus out, per chamber
        dm1, dm2 = q21, -q21
        h1 = cp * T_up * q21
        h2 = -h1
        H_out = 0.0
        m_out = 0.0
        if leak and s.leakage.area_atmosphere > 0.0:
            la, pa, Ta = s.leakage.area_atmosphere, s.leakage.p_atm, s.leakage.T_atm
            q1a, T1u = orifice_flow(la, p1, T1, pa, Ta, g)
            q2a, T2u = orifice_flow(la, p2, T2, pa, Ta, g)
            dm1 -= q1a
            dm2 -= q2a
            h1 -= cp * T1u * q1a
            h2 -= cp * T2u * q2a
            H_out = cp * (T1u * q1a + T2u * q2a)
            m_out = q1a + q2a
        Q1 = Q2 = 0.0
        if self.heat > 0.0:
            Tw = s.heat.wall_temperature
            S1 = 2.0 * A1 + self.perim[0] * (r.h01 + u)
            S2 = 2.0 * A2 + self.perim[1] * (r.h02 - u)
            Q1 = self.heat * S1 * (Tw - T1)
            Q2 = self.heat * S2 * (Tw - T2)
        # Eqs. 4-5: d(m cv T) = h_in - h_out + Q - p dV
        dT1 = (h1 + Q1 - p1 * A1 * v - cv * T1 * dm1) / (m1 * cv)
        dT2 = (h2 + Q2 + p2 * A2 * v - cv * T2 * dm2) / (m2 * cv)
        F_pneu = p2 * A2 - p1 * A1
        F_dist = self.dist_force(t, u, v)
        F_ext = self.f_ext(t) if self.f_ext is not None else 0.0
        F_stop = self.stop_force(u, v) if (u > r.stop_high or u < r.stop_low) else 0.0
        a = (F_ext - F_pneu - F_dist - F_stop) / mass
        return [v, a, dm1, dm2, dT1, dT2, F_dist * v, F_ext * v, F_pneu * v, Q1 + Q2, F_stop * v, H_out, m_out]

    def forces(self, t: float, x: list[float], area: float, mass: float, leak: bool) -> Forces:
        """The forces and acceleration at one instant (for sensors, truth and metrics)."""
        p1, p2 = self.pressures(x)
        u, v = x[X_U], x[X_V]
        F_pneu = p2 * self.A2 - p1 * self.A1
        F_dist = self.dist_force(t, u, v)
        F_ext = self.f_ext(t) if self.f_ext is not None else 0.0
        F_stop = self.stop_force(u, v)
        return Forces(F_pneu, F_dist, F_ext, F_stop, p1, p2, (F_ext - F_pneu - F_dist - F_stop) / mass)

    def energy(self, x: list[float], mass: float) -> float:
        """Kinetic + internal energy (J)."""
        cv = self.gas.cv
        return 0.5 * mass * x[X_V] ** 2 + cv * (x[X_M1] * x[X_T1] + x[X_M2] * x[X_T2])


def rk4_step(f: Callable[..., list[float]], t: float, x: list[float], h: float, areas: tuple[float, float, float],
             mass: float, leak: bool) -> list[float]:
    """One classical RK4 step with the valve area at the start, middle and end of the sub-step."""
    a0, am, a1 = areas
    n = len(x)
    k1 = f(t, x, a0, mass, leak)
    hh = 0.5 * h
    x2 = [x[i] + hh * k1[i] for i in range(n)]
    k2 = f(t + hh, x2, am, mass, leak)
    x3 = [x[i] + hh * k2[i] for i in range(n)]
    k3 = f(t + hh, x3, am, mass, leak)
    x4 = [x[i] + h * k3[i] for i in range(n)]
    k4 = f(t + h, x4, a1, mass, leak)
    h6 = h / 6.0
    return [x[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]) for i in range(n)]


class SimplifiedModel:
    """The three-state simplified model (Eqs. 11-20): adiabatic, ΔF = F_ext - F_dist constant.

    States ``u, v, m1``; ``m2`` from mass (Eq. 13), ``p2`` from the upstream isentropic relation
    (Eq. 15), ``p1`` from the global energy balance (Eq. 14). Flow is 2 -> 1 only (chamber 2 is the
    upstream one), as the paper assumes.
    """

    def __init__(self, s: Scenario, dF: float = 0.0) -> None:
        r = s.rig
        self.s = s
        self.gas = GasConstants.of(s.gas.R, s.gas.kappa)
        self.A1, self.A2 = r.A1, r.A2
        R = s.gas.R
        self.m01 = r.p01 * r.V01 / (R * r.T01)
        self.m02 = r.p02 * r.V02 / (R * r.T02)
        self.m = self.m01 + self.m02
        self.dF = dF
        self.E0 = (r.p01 * r.V01 + r.p02 * r.V02) / (s.gas.kappa - 1.0)
        self.iso = r.p02 * (r.V02 / self.m02) ** s.gas.kappa
        self.M = s.impact.mass
        self.v0 = s.impact.velocity

    def algebraic(self, u: float, v: float, m1: float) -> tuple[float, float, float, float]:
        """p1, p2, T1, T2 from the three states."""
        r, k, R = self.s.rig, self.s.gas.kappa, self.s.gas.R
        V1 = self.A1 * (r.h01 + u)
        V2 = self.A2 * (r.h02 - u)
        m2 = self.m - m1
        p2 = self.iso * (m2 / V2) ** k
        work = 0.5 * self.M * (self.v0**2 - v**2) + self.dF * u
        p1 = ((k - 1.0) * (work + self.E0) - p2 * V2) / V1
        return p1, p2, p1 * V1 / (m1 * R), p2 * V2 / (m2 * R)

    def rhs(self, t: float, y: list[float], area: float) -> list[float]:
        u, v, m1 = y
        p1, p2, T1, T2 = self.algebraic(u, v, m1)
        q, _ = orifice_flow(area, p2, T2, p1, T1, self.gas)
        a = (self.dF - (p2 * self.A2 - p1 * self.A1)) / self.M
        return [v, a, q]
