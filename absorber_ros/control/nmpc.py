"""NMPC reference: the controller a control engineer would reach for instead of IPC (extra `[nmpc]`).

Same closed loop as the IPC strategies (`IPCController`: estimator, one-step observer, prediction
over the dead time, end-of-stroke handling), but the correction is a nonlinear MPC on CasADi/IPOPT:
over `N` control steps from the predicted state, minimise

    Σ_k ((a_k - a_opt) / a_opt)² + w Σ_k ((c_k - c_{k-1}) / Av_max)²,   Av_min <= c_k <= Av_max,

on the simplified model of `blocks.StepModel` (Eqs. 39-44: u, v, m2 with the energy balance and the
isentropic chamber 2, ΔF frozen, the orifice law of Eq. 2) with the nominal actuator's lag inside
the model (A' = (c - A)/τ, exact per step), single shooting with one RK4 step per control step,
warm started from the last solution shifted by one step. The first command is sent.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca

from ..signals import kept_through
from .base import ControllerConfig
from .blocks import GasState
from .registry import register
from .strategies import IPCController, Plan


class NMPC(IPCController):
    """Nonlinear MPC over `horizon` steps (see the module docstring)."""

    name = "nmpc"
    plans_actuator = True
    """The optimiser's model holds the actuator: its commands are sent as they are (no lag inversion)."""

    def __init__(self, cfg: ControllerConfig, horizon: int = 8, move_weight: float = 0.05, max_iter: int = 30,
                 **kw: object) -> None:
        self.N = horizon
        super().__init__(cfg, n_profile=2, **kw)  # type: ignore[arg-type]
        self.w = move_weight
        act = cfg.actuator
        self.e_half = math.exp(-0.5 * cfg.dt / act.time_constant) if act.model == "lag" else 0.0
        with kept_through("building the NMPC solver"):  # CasADi swallows a signal while it builds, too
            self._build(max_iter)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._z = [0.0] * self.N
        self.iterations = 0
        self.solver_status = ""

    def _build(self, max_iter: int) -> None:
        cfg, N = self.cfg, self.N
        A1, A2, h01, h02 = cfg.A1, cfg.A2, cfg.h01, cfg.h02
        k, R, g = cfg.kappa, cfg.R, cfg.gas
        dt, hi = cfg.dt, cfg.area_max
        z = ca.MX.sym("z", N)  # commands / Av_max
        p = ca.MX.sym("p", 13)
        u0, v0, m20, A0, c2, Ei, Kv, ui, dF, a_opt, c_prev, M, _ = (p[i] for i in range(13))

        def rhs(u: ca.MX, v: ca.MX, m2: ca.MX, area: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX]:
            V1, V2 = A1 * (h01 + u), A2 * (h02 - u)
            p2 = c2 * (m2 / V2) ** k
            E = Ei + (k - 1.0) * (Kv - 0.5 * M * v * v + dF * (u - ui))
            p1 = (E - p2 * V2) / V1
            T2 = p2 * V2 / (m2 * R)
            q = ca.fmin(ca.fmax(p1 / p2, g.q_cr), 1.0)
            psi = ca.sqrt(ca.fmax(g.c_psi * (q ** g.e1 - q ** g.e2), 0.0) + 1e-12)
            mdot = area * psi * p2 / ca.sqrt(R * T2)
            a = (dF - p2 * A2 + p1 * A1) / M
            return v, a, -mdot, a

        u, v, m2, A = u0, v0, m20, A0
        cost: ca.MX = ca.MX(0)
        cp = c_prev / hi
        e1 = self.e_half
        for j in range(N):
            c = z[j] * hi
            if e1 > 0.0:
                am, a1 = c + (A - c) * e1, c + (A - c) * e1 * e1
            else:
                am = a1 = c
            k1 = rhs(u, v, m2, A if e1 > 0.0 else c)
            k2 = rhs(u + 0.5 * dt * k1[0], v + 0.5 * dt * k1[1], m2 + 0.5 * dt * k1[2], am)
            k3 = rhs(u + 0.5 * dt * k2[0], v + 0.5 * dt * k2[1], m2 + 0.5 * dt * k2[2], am)
            k4 = rhs(u + dt * k3[0], v + dt * k3[1], m2 + dt * k3[2], a1)
            u = u + dt / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v = v + dt / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            m2 = m2 + dt / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            A = a1
            a_end = rhs(u, v, m2, A)[3]
            cost += ((a_end - a_opt) / a_opt) ** 2 + self.w * (z[j] - cp) ** 2
            cp = z[j]
        opts: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter,
                                "ipopt.tol": 1e-8,
                "ipopt.sb": "yes", "ipopt.warm_start_init_point": "yes"}
        nlp: dict[str, Any] = {"x": z, "p": p, "f": cost}
        self.solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
        lo = cfg.area_min / hi
        self.lbx, self.ubx = [lo] * N, [1.0] * N

    def correct(self, x: GasState, a_opt: float) -> Plan:
        cfg, m = self.cfg, self.model
        m.begin(x)
        p = [x.u, x.v, x.m2, self._area0, m.c2, m.Ei, m.Kv, x.u, x.dF, a_opt, self._last_area, m.M, 0.0]
        z0 = [*self._z[1:], self._z[-1]]
        with kept_through("the NMPC solve"):  # CasADi swallows a Ctrl-C inside IPOPT and runs on: raised after it
            r = self.solver(x0=z0, p=p, lbx=self.lbx, ubx=self.ubx)
        st = self.solver.stats()
        self.iterations = int(st.get("iter_count", 0))
        self.solver_status = str(st.get("return_status", ""))
        z = [float(v) for v in r["x"].full().ravel()]
        self._z = z
        area = min(max(z[0] * cfg.area_max, cfg.area_min), cfg.area_max)
        return (area,), self._label([area], "track"), math.nan


register("nmpc", lambda cfg: NMPC(cfg), tags=("reference",))
