"""Gas and valve functions shared by the plant, the predictive model and the estimator.

Isentropic orifice flow (Eq. 2) with the choked limit, in both directions; ideal gas (Eqs. 6-7).
Scalar functions on Python floats; the formulas themselves live once, in `_kernel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import ModuleType

from . import _kernel as _k


@dataclass(frozen=True)
class GasConstants:
    """Precomputed constants of Eq. 2 for one gas."""

    R: float
    kappa: float
    cv: float
    cp: float
    q_cr: float
    c_psi: float
    e1: float
    e2: float
    psi_max: float

    @classmethod
    def of(cls, R: float, kappa: float) -> GasConstants:
        q_cr = critical_ratio(kappa)
        c_psi = 2.0 * kappa / (kappa - 1.0)
        e1, e2 = 2.0 / kappa, (kappa + 1.0) / kappa
        psi_max = math.sqrt(c_psi * (q_cr**e1 - q_cr**e2))
        cv = R / (kappa - 1.0)
        return cls(R, kappa, cv, kappa * cv, q_cr, c_psi, e1, e2, psi_max)


def critical_ratio(kappa: float) -> float:
    """Critical pressure ratio q_cr = (2/(κ+1))^(κ/(κ-1)); the flow chokes below it."""
    return (2.0 / (kappa + 1.0)) ** (kappa / (kappa - 1.0))


def psi(q: float, g: GasConstants) -> float:
    """Flow function Ψ(q) of Eq. 2 with q clamped to [q_cr, 1] (constant when choked)."""
    return _k.psi_k(q, g.q_cr, g.c_psi, g.e1, g.e2, g.psi_max)


def orifice_flow(area: float, pa: float, Ta: float, pb: float, Tb: float, g: GasConstants) -> tuple[float, float]:
    """Signed mass flow (kg/s) from side a to side b through `area`, and the upstream temperature.

    Positive when pa > pb; the upstream side sets the density and temperature (Eq. 2).
    """
    return _k.flow_k(area, pa, Ta, pb, Tb, g.R, g.q_cr, g.c_psi, g.e1, g.e2, g.psi_max)


def area_for_flow(mdot: float, p_up: float, T_up: float, p_dn: float, g: GasConstants) -> float:
    """Valve area that passes `mdot` from the upstream to the downstream side (Eq. 53)."""
    return _k.area_k(mdot, p_up, T_up, p_dn, g.R, g.q_cr, g.c_psi, g.e1, g.e2, g.psi_max)


def quasi_steady_ratio(psi_needed: float, g: GasConstants, K: ModuleType = _k) -> float:
    """Largest q = p_dn/p_up on the subsonic branch with Ψ(q) = psi_needed (q_cr if it chokes): 60 bisections
    (`_kernel.quasi_steady_k`) in the kernel copy `K` (the oracle passes its model's compiled one)."""
    return float(K.quasi_steady_k(psi_needed, g.q_cr, g.c_psi, g.e1, g.e2, g.psi_max))
