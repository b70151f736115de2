"""The full six-state model (Eqs. 1-10) with the plant's extensions, and the simplified model.

State vector of the full model (``X_*`` indices): the six physical states ``u, v, m1, m2, T1, T2``
followed by bookkeeping integrals used by the energy balance and the metrics:
``W_dist = ∫F_dist v``, ``W_ext = ∫F_ext v``, ``W_pneu = ∫F_pneu v``, ``Q_in = ∫(Q1+Q2)``,
``W_stop = ∫F_stop v``, ``H_out`` (enthalpy to ambient), ``m_out`` (mass to ambient).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from ..forcelaw import CheckedForceLaw
from ..params import Scenario
from . import _kernel as py_kernel
from .gas import GasConstants, orifice_flow
from .kernel import kernel, pack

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
    return CheckedForceLaw(fn, spec)


class FullModel:
    """The plant's full model for one scenario: a thin wrapper over `_kernel` with `P` packed once."""

    def __init__(self, s: Scenario, force_law: ForceLaw | None = None) -> None:
        r, g = s.rig, s.gas
        self.s = s
        self.gas = GasConstants.of(g.R, g.kappa)
        self.A1, self.A2 = r.A1, r.A2
        self.custom = force_law if force_law is not None else load_force_law(s.disturbance.custom)
        self.K = kernel(custom=self.custom is not None)
        self.P = pack(s)

    def initial_state(self) -> np.ndarray:
        r, R = self.s.rig, self.s.gas.R
        x = np.zeros(N_STATE)
        x[X_M1] = r.p01 * r.V01 / (R * r.T01)
        x[X_M2] = r.p02 * r.V02 / (R * r.T02)
        x[X_T1], x[X_T2] = r.T01, r.T02
        return x

    def pressures(self, x: Sequence[float]) -> tuple[float, float]:
        p1, p2 = py_kernel.pressures_k(x, self.P)
        return float(p1), float(p2)

    def dist_force(self, t: float, u: float, v: float) -> float:
        return float(self.K.dist_k(float(t), float(u), float(v), self.P, self.custom))

    def rhs(self, t: float, x: Sequence[float] | np.ndarray, area: float, mass: float, leak: bool) -> np.ndarray:
        """dx/dt of the full model at time `t` (from the impact) for valve area `area` (m²); `x` any sequence
        (an array is used as it is when contiguous)."""
        return self.K.rhs_k(float(t), np.ascontiguousarray(x, dtype=float), float(area), float(mass), bool(leak),
                            self.P, self.custom)

    def forces(self, t: float, x: Sequence[float] | np.ndarray, area: float, mass: float, leak: bool) -> Forces:
        """The forces and acceleration at one instant (for sensors, truth and metrics)."""
        return Forces(*self.K.forces_k(float(t), np.asarray(x, dtype=float), float(area), float(mass), bool(leak),
                                       self.P, self.custom))

    def energy(self, x: Sequence[float], mass: float) -> float:
        """Kinetic + internal energy (J)."""
        cv = self.gas.cv
        return 0.5 * mass * x[X_V] ** 2 + cv * (x[X_M1] * x[X_T1] + x[X_M2] * x[X_T2])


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
