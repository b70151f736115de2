"""State estimator: u, v, a, the gas state and ΔF from the sensor samples only (control.md).

A four-state Kalman filter ``[u, v, ΔF, dΔF/dt]`` in the sensors' time base:

- process: ``M a = ΔF - F_pneu`` with the *measured* pneumatic force as a known input (the
  pressure sensors are far more precise than the accelerometer: 0.5 kPa on 1257 mm² is 0.6 N,
  2 m/s² on 5 kg is 10 N), integrated exactly for an acceleration linear over the step;
  ΔF (Eq. 38) is an integrated random walk (elastic k·v and viscous c·a make it ramp);
- measurements: displacement ``u`` and the identified force ``M a_meas + F_pneu_meas = ΔF``;
  when the displacement reading is missing (sensor off or dropout) the gas state replaces it:
  control.md's formula with exact temperatures, else chamber 2's isentropic law with its mass
  tracked from rest through the valve law and the commands sent.

Impact onset is detected from the displacement (or the gas state) crossing 6σ of its rest
noise; the velocity starts at u/Δt and the filter refines it; the impact-velocity estimate used
for thresholds is refined 2 ms later. The total gas mass comes from the known rest state; the
pressure bias is calibrated at rest when statistically significant. Temperatures come from the
isentropic law of chamber 2 unless the sensors are lag- and noise-free. A saturated p2 reading
(quantised range) is replaced by chamber 2's isentropic pressure. A latency of L steps is bridged
by predicting forward through the last L commands with the controller's own one-step model
(`control.blocks.StepModel`). Lost samples are coasted through; garbage gives a fault string.
Plain Python floats throughout (this runs every 0.1 ms); a sample's numbers (mass tracking, Kalman step,
gas state) in one call of `control/_kernel` (`est_fuse_k`) on the filter state vector `S`.
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

from ..physics.plant import SensorSample, ValveCommand
from . import _kernel as _k
from ._kernel import AT_COMMAND
from .base import ControllerConfig
from .blocks import GasState, StepModel
from .kernel import KernelUser, kernel

_new = tuple.__new__
ID_WINDOW = 5e-3
"""s: time constant of the exponential window of the M_eq fit."""
MIN_ADOPT_SAMPLES = 5
"""Samples after the onset before M_eq is adopted."""
ID_ADOPT_REL = 0.125
"""Relative standard error of 1/M_eq at which it is adopted (the acceleration's spread 8σ of its noise)."""
ID_INTERCEPT_Z = 2.0
"""Standard errors by which the free fit's intercept must differ from zero to be taken (`mass_fit`)."""
DECISION_Z = 1.5
"""Standard errors by which the decision mass errs on the light side (`StateEstimator.decision_mass`)."""
RISE_STALE_SAMPLES = 3
"""Samples without a new maximum of the pneumatic force after which the identification ends."""
RISE_FRACTION = 0.1
"""A new maximum counts when it passes the last by this fraction of the fastest rise per sample so far
(and by 3σ of the force's noise): the plateau's slow drift (ΔF = -c v, -k u) is not a rise."""
_P0 = _k.FILTER.offsets["P"]
"""Where the covariance starts in the compiled copy's filter state."""
PROVISIONAL_MASS = 1.0
"""kg: the filter's mass with `controller.mass: unknown` before the first sample of the impact (its
kinematics do not depend on it: ΔF is measured with the same mass)."""


class Estimate(NamedTuple):
    """The estimator's answer for one sample."""

    phase: str
    """'rest' before the impact is detected, 'moving' after."""
    state: GasState | None
    """Estimated state at the sample's control instant (None at rest or on a fault)."""
    fault: str
    """Non-empty when the sample cannot be used (says why)."""


def _in_state(name: str, doc: str) -> property:
    """The attribute kept in the field `name` of the filter state `StateEstimator.S` (read as a plain float): in
    the compiled copy's float array at the field's offset (`Record.offsets`: the quickest read there is)."""
    i = _k.FILTER.offsets[name]

    def get(self: StateEstimator) -> float:
        S = self.S
        return getattr(S, name) if self._plain else float(S[i])  # type: ignore[no-any-return]

    def put(self: StateEstimator, value: float) -> None:
        if self._plain:
            setattr(self.S, name, float(value))
        else:
            self.S[i] = value

    return property(get, put, doc=doc)


class StateEstimator(KernelUser):
    """Kalman filter on the four states [u, v, ΔF, dΔF/dt] with the pressures as input; see the module docstring.

    The filter's state lives in one record `S` (`_kernel.FILTER`) that the per-sample kernel call updates
    in place; `u`, `v`, `F`, `D`, `P`, `m2_track` and `Fp_prev` read and write it."""

    u = _in_state("u", "Estimated displacement, m.")
    v = _in_state("v", "Estimated velocity, m/s.")
    F = _in_state("F", "Estimated ΔF, N.")
    D = _in_state("D", "Estimated dΔF/dt, N/s.")
    m2_track = _in_state("m2", "Chamber 2's gas mass tracked through the valve law (`_track_mass`), kg.")
    Fp_prev = _in_state("Fpp", "The pneumatic force of the last sample, N (NaN before the impact).")
    sum_a = _in_state("suma", "The sum of the estimated accelerations since the onset, m/s² (up to REFINE_STEPS).")
    v_onset = _in_state("von", "Impact velocity estimate: u/Δt at detection, refined after REFINE_STEPS (KF + ∫a"
                               " back), m/s (NaN before the onset).")

    @property
    def n_moving(self) -> int:
        """Samples fused since the onset, up to `REFINE_STEPS`."""
        return int(self._sf["nmov"])

    @n_moving.setter
    def n_moving(self, n: int) -> None:
        self._sf["nmov"] = float(n)

    @property
    def P(self) -> tuple[float, ...]:
        """The covariance of [u, v, ΔF, dΔF/dt] as its upper triangle (uu, uv, uF, ud, vv, vF, vd, FF, Fd, dd)."""
        if self._plain:
            return tuple(self.S.P)  # type: ignore[union-attr]
        return tuple(self.S[_P0:_P0 + 10].tolist())

    @P.setter
    def P(self, P: tuple[float, ...] | list[float]) -> None:
        if len(P) != 10:
            raise ValueError(f"the covariance's upper triangle has 10 entries, not {len(P)}")
        if self._plain:
            self.S.P = [float(x) for x in P]  # type: ignore[union-attr]
        else:
            self.S[_P0:_P0 + 10] = P

    def __init__(self, cfg: ControllerConfig, model: StepModel | None = None,
                 q_force: float = 2.0e3, q_force_rate: float = 3.0e6, q_accel: float = 0.3) -> None:
        """Process noise (1σ): `q_force` ΔF random walk (N/s), `q_force_rate` random walk of dΔF/dt
        (N/s²), `q_accel` model acceleration error (m/s²)."""
        self.cfg = cfg
        self.model = model if model is not None else StepModel(cfg)
        self._K = kernel()
        sk = cfg.sensors
        self.L = max(sk.pressure.latency, sk.acceleration.latency, sk.displacement.latency)
        self.dt = cfg.dt
        self.mass_known = cfg.mass_known
        self.q_accel = q_accel
        sp = math.hypot(sk.pressure.noise, sk.pressure.lsb / math.sqrt(12.0))
        self.sig_p = sp
        pk = sk.pressure
        self.p_sat = pk.range_max - 0.5 * pk.lsb - 3.0 * pk.noise if math.isfinite(pk.range_max) else math.inf
        self.sig_Fp = sp * math.hypot(cfg.A1, cfg.A2)
        su = math.hypot(sk.displacement.noise, sk.displacement.lsb / math.sqrt(12.0))
        self.sig_u = su
        self.R_u = su * su + 1e-14
        dt = self.dt
        self.sig_a2 = sk.acceleration.noise ** 2
        self.q_F = (dt * q_force) ** 2
        self.q_D = (dt * q_force_rate) ** 2
        tk = sk.temperature
        self.temps_exact = tk.enabled and tk.noise == 0.0 and tk.lag == 0.0 and tk.latency == self.L
        self.u_enabled = sk.displacement.enabled
        self.a_enabled = sk.acceleration.enabled
        # detection threshold: 6 sigma of the displacement reading (or of chamber 2's gas-state one)
        su_gas = cfg.h02 / (cfg.kappa * cfg.p02) * sp
        self.u_thr = max(6.0 * su + 2.0 * sk.displacement.lsb, 2e-6)
        self.u_thr_gas = max(6.0 * su_gas, 2e-6)
        R, k = cfg.R, cfg.kappa
        self.m_total = cfg.p01 * cfg.A1 * cfg.h01 / (R * cfg.T01) + cfg.p02 * cfg.A2 * cfg.h02 / (R * cfg.T02)
        self.m02 = cfg.p02 * cfg.A2 * cfg.h02 / (R * cfg.T02)
        self.F_rest = cfg.p02 * cfg.A2 - cfg.p01 * cfg.A1
        """The pneumatic force at rest (balanced by ΔF at rest: a = 0)."""
        self.iso_e = (k - 1.0) / k
        self._id_forget = math.exp(-self.dt / ID_WINDOW)
        g = cfg.gas
        plain = self._K is _k
        self.E = _k.ESTIMATOR.new(plain, (cfg.A1, cfg.A2, cfg.h01, cfg.h02, R, k, cfg.T01, cfg.T02, cfg.p02, self.iso_e,
                                          self.m_total, self.m02, sp, self.R_u, dt, g.R, g.q_cr, g.c_psi, g.e1, g.e2,
                                          g.psi_max, self.q_F, self.q_D, self.temps_exact, self.a_enabled))
        """The constants of `control/_kernel`'s estimator functions (the record `_kernel.ESTIMATOR`)."""
        self.S = _k.FILTER.new(plain)
        """The filter state (the record `_kernel.FILTER`), updated in place by the kernel."""
        self._plain = plain
        self._sf = _k.FILTER.fields_of(self.S)
        """`S` by field name (a view, for what is read or written seldom)."""
        self.reset()

    def __setstate__(self, d: dict) -> None:
        """As `KernelUser`'s, with `E` and `S` in the container the kernel found here takes (a copy pickled
        where the other copy ran)."""
        super().__setstate__(d)
        plain = self._K is _k
        self.E, self.S = _k.ESTIMATOR.convert(self.E, plain), _k.FILTER.convert(self.S, plain)
        self._plain = plain
        self._sf = _k.FILTER.fields_of(self.S)

    def __getstate__(self) -> dict:
        d = super().__getstate__()
        d.pop("_sf", None)  # a view of `S`: made again from it
        return d

    def _set_noise(self, M: float) -> None:
        """The mass and the filter's mass-dependent noise terms (the only writer of `M`: it copies them into `S`)."""
        dt = self.dt
        M = self.M = float(M)
        self.R_F = M * M * (self.sig_a2 + 1e-4) + self.sig_Fp**2
        self.q_v = (dt * (self.sig_Fp / M + self.q_accel)) ** 2
        self.q_u = (0.5 * dt * dt * (self.sig_Fp / M + self.q_accel)) ** 2
        r = self._sf
        r["M"], r["qu"], r["qv"], r["RF"] = M, self.q_u, self.q_v, self.R_F  # once per mass

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        self._set_noise(self.cfg.mass if self.mass_known else PROVISIONAL_MASS)
        self.model.M = self.M
        self._n_id = 0
        self._w_id = self._s_a = self._s_f = self._s_ff = self._s_af = 0.0
        self.identifying = not self.mass_known
        """Whether M_eq is still being fitted (mass unknown, the pneumatic force still rising)."""
        self._f_top, self._f_stale = -math.inf, 0
        self._Fp_id, self._Fp_rate, self._rise_max = math.nan, 0.0, 0.0
        self._mass_tracked = False
        """Whether the filter has run on the pending fit's mass (then ΔF needs no restart at adoption)."""
        self.mass_ready = self.mass_known
        """Whether `M` is the told or an adopted M_eq (False: the provisional mass or the pending fit's)."""
        self.phase = "rest"
        self.n_rest = 0
        self.sum_p1 = self.sum_p2 = 0.0
        self.bias1 = self.bias2 = 0.0
        self.u = self.v = self.F = self.D = 0.0
        self.P = [0.0] * 10
        self.Fp_prev = math.nan
        self.cmds: deque[ValveCommand] = deque(maxlen=self.L + 1)
        self.valve_closed_so_far = True
        self.m2_track = self.m02
        self.p_prev: tuple[float, float] | None = None
        self.v_onset = math.nan
        self.n_moving = 0
        self.sum_a = 0.0
        self._refining = True
        """Whether v0's refinement takes more samples (`_kernel.refine_k` says when it is done)."""
        self.last: GasState | None = None
        self.last_step: int | None = None
        self.a_meas = 0.0
        """The last finite acceleration reading (raw, m/s²)."""
        self.notes: tuple[str, ...] = ()
        """Conditions of the last sample worth a diagnostic (a saturated channel bridged by the model)."""

    def commanded(self, cmd: ValveCommand) -> None:
        """Tell the estimator the (clipped) command sent for the coming step (for the latency bridge)."""
        self.cmds.append(cmd)
        if self.valve_closed_so_far and self.phase == "moving" and max(cmd.profile) > self.cfg.area_min:
            self.valve_closed_so_far = False

    # ------------------------------------------------------------------ helpers
    def _gas(self, u: float, v: float, a: float, p1: float, p2: float, T1m: float, T2m: float, F: float) -> GasState:
        """The state from the kinematics and the pressures (`_kernel.est_gas_k`); T1m, T2m the readings."""
        return _new(GasState, self._K.est_gas_k(self.E, self.temps_exact, u, v, a, p1, p2, T1m, T2m, F))

    def gas_state(self, u: float, v: float, a: float, p1: float, p2: float, F: float) -> GasState:
        """The full state from the kinematics and the (bias-free) pressures, temperatures from the gas law."""
        return self._gas(u, v, a, p1, p2, math.nan, math.nan, F)

    def gas_displacement(self, p1: float, p2: float, T1: float, T2: float) -> float:
        """control.md: u from the gas state with m1 + m2 = m (NaN when ill-conditioned)."""
        return self._K.est_gas_u_k(self.E, p1, p2, T1, T2)  # type: ignore[no-any-return]

    def _track_mass(self, p1: float, p2: float) -> None:
        """Chamber 2's gas mass from its rest value through the valve law and the commands sent
        (Eq. 2 at the interval's mean pressures). Open loop, independent of the displacement reading,
        so that it can stand in for it. The command acting over the sensors' last interval was sent
        L + 1 steps ago.
        """
        area = self._track_area()
        if area > 0.0:
            pp1, pp2 = self.p_prev  # type: ignore[misc]
            self.m2_track = self._K.est_track_k(self.E, self.m2_track, area, pp1, pp2, p1, p2)

    def _track_area(self) -> float:
        """The mean opening over the sensors' last interval for `_track_mass`; 0.0 when there is nothing to
        track (no earlier sample, or no command acting yet)."""
        if self.p_prev is None or len(self.cmds) < self.L + 1:
            return 0.0
        prof = self.cmds[0].profile
        return _k.mean_opening_k(prof, len(prof))  # type: ignore[no-any-return]

    def _pseudo_u(self, p1: float, p2: float, T1m: float, T2m: float) -> tuple[float, float]:
        """Displacement from the gas when the sensor gives none: (value, variance) or (NaN, 0).

        Exact temperatures: control.md's formula with m1 + m2 = m. Otherwise chamber 2 alone
        (isentropic, so its temperature follows from p2) with its mass from `_track_mass`
        (the rest mass while the valve has stayed closed): V2 = m2 R T2 / p2.
        """
        return self._K.est_pseudo_u_k(self.E, self.temps_exact, self.valve_closed_so_far,  # type: ignore[no-any-return]
                                      self.m2_track, p1, p2, T1m, T2m)

    # ------------------------------------------------------------------ main entry
    def update(self, s: SensorSample) -> Estimate:
        """Fuse one sample; returns the state at the sample's control instant."""
        last, step = self.last_step, s.step
        if last is not None and step <= last:
            return Estimate(self.phase, None, f"sample out of order (step {step} after {last})")
        self.last_step = step
        if last is not None and step - last > 1:
            for _ in range(step - last - 1):  # lost samples: coast through them
                self._coast()
        self.notes = ()
        # plain floats: NumPy scalars (the plant's kernel hands out float64) make every operation slower
        try:
            p1, p2 = float(s.p1), float(s.p2)
            ua, aa, T1m, T2m = float(s.u), float(s.a), float(s.T1), float(s.T2)
        except (TypeError, ValueError):
            self._coast()
            return Estimate(self.phase, None, "sample holds a value that is not a number")
        moving = self.phase == "moving"
        sat1, sat2 = moving and p1 >= self.p_sat, moving and p2 >= self.p_sat
        if not _k.usable_k(p1, p2) or (sat1 and sat2):
            self._coast()
            return Estimate(self.phase, None, f"pressure sample unusable (p1={p1!r} Pa, p2={p2!r} Pa)")
        um, am = _k.readings_k(ua, aa, self.u_enabled, 10.0 * self.cfg.h02)
        if math.isfinite(am):
            self.a_meas = am
        if not moving:
            return self._detect_onset(p1, p2, um, am, T1m, T2m)
        if sat1 or sat2:
            p1, p2 = self._bridge_saturation(p1 - self.bias1, p2 - self.bias2, sat1, sat2, T1m)
            return self._fuse(p1, p2, um, am, T1m, T2m, False)
        return self._fuse(p1 - self.bias1, p2 - self.bias2, um, am, T1m, T2m, True)

    def _detect_onset(self, p1: float, p2: float, um: float, am: float, T1m: float, T2m: float) -> Estimate:
        """At rest: collect the pressure bias; at the impact (u past 6σ of its rest noise) start the filter."""
        thr = self.u_thr
        if not math.isfinite(um):
            um = self._pseudo_u(p1 - self.bias1, p2 - self.bias2, T1m, T2m)[0]
            thr = self.u_thr_gas
        if not (um > thr):
            self.n_rest += 1
            self.sum_p1 += p1
            self.sum_p2 += p2
            return Estimate("rest", None, "")
        self._calibrate()
        cfg, M, dt = self.cfg, self.M, self.dt
        p1, p2 = p1 - self.bias1, p2 - self.bias2
        Fp = p2 * cfg.A2 - p1 * cfg.A1
        F = M * am + Fp if math.isfinite(am) else 0.0
        # the impact happened within the last step: u grew from 0 in about one step
        v0 = um / dt
        self.u, self.v, self.F, self.D = um, v0, F, 0.0
        P = [0.0] * 10
        P[0] = self.R_u + um * um * 0.01
        P[4] = (0.5 * v0) ** 2 + 4.0 * self.R_u / (dt * dt)
        P[7] = self.R_F + (M * 50.0) ** 2
        P[9] = (M * 2e4) ** 2  # ΔF may be changing at up to ~1e5 N/s at onset
        self.P = P
        self.Fp_prev = Fp
        self.phase = "moving"
        self.v_onset = v0
        self.p_prev = (p1, p2)
        self._identify_mass(am, Fp)
        st = self._gas(self.u, self.v, (F - Fp) / M, p1, p2, T1m, T2m, F)
        return Estimate("moving", self._bridge(st), "")

    def _bridge_saturation(self, p1: float, p2: float, sat1: bool, sat2: bool, T1m: float) -> tuple[float, float]:
        """A pressure reading at its quantiser's range limit is replaced by the model's (control.md):
        p2 from chamber 2's isentropic law with its tracked gas mass at the predicted displacement,
        p1 from the rest of the gas (mass conservation) in chamber 1's volume."""
        cfg = self.cfg
        if sat2:
            V2 = cfg.A2 * (cfg.h02 - (self.u + self.v * self.dt))
            p2 = max(p2, cfg.p02 * (self.m2_track * cfg.A2 * cfg.h02 / (V2 * self.m02)) ** cfg.kappa)
            self.notes = ("p2 at the sensor's range limit: bridged by the model",)
        elif sat1:
            u = self.u + self.v * self.dt
            V1, V2 = cfg.A1 * (cfg.h01 + u), cfg.A2 * (cfg.h02 - u)
            T2 = cfg.T02 * (p2 / cfg.p02) ** self.iso_e
            m1 = self.m_total - p2 * V2 / (cfg.R * T2)
            T1 = T1m if T1m > 0.0 else (self.last.T1 if self.last is not None else cfg.T01)
            p1 = max(p1, m1 * cfg.R * T1 / V1)
            self.notes = ("p1 at the sensor's range limit: bridged by the model",)
        return p1, p2

    def _fuse(self, p1: float, p2: float, um: float, am: float, T1m: float, T2m: float, p_ok: bool) -> Estimate:
        """One Kalman step: predict with the measured pneumatic force, then the displacement (or its
        gas-state pseudo-measurement) and the identified force; refine v0 and the mass."""
        return self.conclude(self._filter(p1, p2, um, am, T1m, T2m, p_ok))

    def fused(self, step: int, a_meas: float) -> None:
        """What `update` keeps of a usable sample of `step` whose numbers a controller's one-call step fused
        (`strategies.IPCController._fast_step`, the spans): its step, no notes, the acceleration reading (NaN:
        none to keep)."""
        self.last_step = step
        self.notes = ()
        if a_meas == a_meas:
            self.a_meas = a_meas

    def adopt(self, st: GasState) -> None:
        """`conclude`'s end for a fused state `st` found physical, v0 refined and no latency to bridge (what the
        one-call step checked): its pressures kept, the state the last one."""
        self.p_prev = (st.p1, st.p2)
        self.last = st

    def conclude(self, st: GasState, refine: bool = True) -> Estimate:
        """`_fuse`'s end for the state `st` of a sample fused (by `_filter`, or by a controller's one-call step,
        `strategies.IPCController._fast_step`, which has refined v0 itself: `refine` False): its pressures kept
        for the mass tracking, v0 refined, the state checked and bridged across the latency."""
        cfg = self.cfg
        self.p_prev = (st.p1, st.p2)
        if refine and self._refining:
            self._refining = self._K.refine_k(self.S, st.a, self.dt)
        if not _k.physical_k(st.u, st.m1, st.m2, cfg.h01, cfg.h02):
            return Estimate(self.phase, None, f"estimated state not physical (u={st.u:.4g} m, m1={st.m1:.3g} kg)")
        return _new(Estimate, ("moving", self._bridge(st), ""))

    def _filter(self, p1: float, p2: float, um: float, am: float, T1m: float, T2m: float, p_ok: bool) -> GasState:
        """`_fuse`'s numbers: `_track_mass` (open loop: independent of the filter's state), the displacement
        or `_pseudo_u`, `_kf`, the mass identification (`p_ok`) and `_gas`; all but the identification in one
        kernel call (`_kernel.est_fuse_k`), the state again after an identification (it may change M)."""
        area = self._track_area()
        pp1, pp2 = self.p_prev if area > 0.0 else (0.0, 0.0)  # type: ignore[misc]
        t = self._K.est_fuse_k(self.E, self.S, (p1, p2, T1m, T2m, am, um), (area, pp1, pp2, self.valve_closed_so_far))
        if p_ok and self.identifying:
            Fp = self.Fp_prev
            self._identify_mass(am, Fp)
            return self._gas(self.u, self.v, (self.F - Fp) / self.M, p1, p2, T1m, T2m, self.F)
        return _new(GasState, t)

    # ------------------------------------------------------------------ mass identification (EPPC)
    def _identify_mass(self, am: float, Fp: float) -> None:
        """`controller.mass: unknown`: θ = 1/M_eq from a = θ (ΔF - F_pneu) by least squares of the measured
        acceleration on the measured pneumatic force (the precise regressor: no errors-in-variables bias),
        exponentially weighted over `ID_WINDOW` (ΔF drifts), over the whole rise of the pneumatic force
        (Newton's law holds whatever the valve does; the rise is the excitation; `mass_fit`). Adopted
        once θ's relative standard error is `ID_ADOPT_REL`; until then the filter runs with the fit's
        mass as it stands. docs/control.md, "Mass-blind operation"."""
        if self.mass_known or not self.identifying or not math.isfinite(am):
            return
        lam = self._id_forget
        f = Fp - self.F_rest
        self._n_id += 1
        self._w_id = lam * self._w_id + 1.0
        self._s_a = lam * self._s_a + am
        self._s_f = lam * self._s_f + f
        self._s_ff = lam * self._s_ff + f * f
        self._s_af = lam * self._s_af + am * f
        if math.isfinite(self._Fp_id):
            self._Fp_rate = (Fp - self._Fp_id) / self.dt
            self._rise_max = max(self._rise_max, Fp - self._Fp_id)
        self._Fp_id = Fp
        if Fp > self._f_top + max(3.0 * self.sig_Fp, RISE_FRACTION * self._rise_max):
            self._f_top, self._f_stale = Fp, 0
        else:
            self._f_stale += 1
        fit = self.mass_fit()
        if fit is None:
            return
        theta, sig, dF = fit
        if self._n_id >= MIN_ADOPT_SAMPLES and sig <= ID_ADOPT_REL * theta:
            self._adopt(1.0 / theta, dF)
        elif not self.mass_ready:
            self.set_mass(1.0 / theta)
            self._mass_tracked = True
        if self.mass_ready and self._f_stale >= RISE_STALE_SAMPLES:
            self.identifying = False  # the pneumatic force has stopped rising: no excitation left

    def mass_fit(self) -> tuple[float, float, float] | None:
        """(θ = 1/M_eq, its standard error, ΔF) of the fit that the data support, or None (no sample, or
        θ not positive). Two fits of a = b - θ (F_pneu - F_rest): with b = 0 (ΔF at its rest value; from
        the first sample on) and with b free (two parameters); the free one is taken once its b differs
        from zero by `ID_INTERCEPT_Z` standard errors (a disturbance acts: damping, friction)."""
        if self._n_id < 1 or not self._s_ff > 0.0:
            return None
        W, sa2 = self._w_id, self.sig_a2
        theta, sig, dF = -self._s_af / self._s_ff, math.sqrt(sa2 / self._s_ff), self.F_rest
        if self._n_id >= 2:
            sff = self._s_ff - self._s_f * self._s_f / W
            if sff > 0.0:
                th1 = -(self._s_af - self._s_a * self._s_f / W) / sff
                b = (self._s_a + th1 * self._s_f) / W
                if th1 > 0.0 and b * b * W * sff > ID_INTERCEPT_Z**2 * sa2 * self._s_ff:
                    theta, sig, dF = th1, math.sqrt(sa2 / sff), b / th1 + self.F_rest
        return (theta, sig, dF) if theta > 0.0 else None

    def decision_mass(self) -> float:
        """The mass that the lead decision uses while M_eq is pending: the light-side bound
        1/(θ + z σ_θ) of `mass_fit` (z = `DECISION_Z`), so that the timing errs on the early side
        (with ΔF taken at its rest value, a resisting disturbance also reads as a lighter mass).
        NaN before the first sample."""
        fit = self.mass_fit()
        return 1.0 / (fit[0] + DECISION_Z * fit[1]) if fit is not None else math.nan

    def _adopt(self, M: float, dF: float) -> None:
        """Work with the identified M_eq. If the filter ran on the provisional mass, ΔF restarts at the
        fit's intercept (the filter's ΔF, measured with that mass, carries its error); after the
        pending fit's mass it is only re-expressed (`set_mass`), which keeps a continuous."""
        first = not self.mass_ready and not self._mass_tracked
        self.set_mass(M)
        self.mass_ready = True
        if first and self.phase == "moving":
            self.F, self.D = dF, 0.0
            P = list(self.P)
            P[2] = P[3] = P[5] = P[6] = P[8] = 0.0
            P[7] = self.R_F
            P[9] = (M * 2e4) ** 2
            self.P = P

    def force_mass(self) -> bool:
        """Take the fit as it stands (the identification ends before it was precise enough); False when
        there is none."""
        fit = self.mass_fit()
        if fit is None:
            return False
        self._adopt(1.0 / fit[0], fit[2])
        return True

    def set_mass(self, M: float) -> None:
        """Work with the mass `M` from now on: ΔF = M a + F_pneu re-expressed (and its rate,
        dΔF/dt = M da/dt + dF_pneu/dt), noise terms rescaled."""
        r = M / self.M
        if self.phase == "moving" and math.isfinite(self.Fp_prev):
            self.F = r * self.F + (1.0 - r) * self.Fp_prev
            self.D = r * self.D + (1.0 - r) * self._Fp_rate
            uu, uv, uF, ud, vv, vF, vd, FF, Fd, dd = self.P
            self.P = [uu, uv, r * uF, r * ud, vv, r * vF, r * vd, r * r * FF, r * r * Fd, r * r * dd]
        self._set_noise(M)
        self.model.M = M

    def _calibrate(self) -> None:
        """Pressure bias from the rest samples, applied only when significant (3 sigma)."""
        n = self.n_rest
        if n == 0:
            return
        tol = 3.0 * self.sig_p / math.sqrt(n) + 1e-9
        b1 = self.sum_p1 / n - self.cfg.p01
        b2 = self.sum_p2 / n - self.cfg.p02
        self.bias1 = b1 if abs(b1) > tol else 0.0
        self.bias2 = b2 if abs(b2) > tol else 0.0

    def _bridge(self, st: GasState) -> GasState:
        """Predict across the sensor latency through the commands already sent (StepModel)."""
        self.last = st
        if self.L == 0 or not self.cmds:
            return st
        if self.L == 1:  # StepModel.integrate under the last command, straight to the kernel
            m = self.model
            t = m.K.integrate_k(m.C, m.M, st[:], self.cmds[-1].profile, AT_COMMAND, self.dt, 2)
            return _new(GasState, t)
        x = st
        for c in list(self.cmds)[-self.L:]:
            x = self.model.integrate(x, c.at, self.dt, 2)
        return x

    # ------------------------------------------------------------------ Kalman filter
    # state [u, v, F, D]: F = ΔF, D = dΔF/dt (integrated random walk); P stored as its upper triangle
    def _coast(self) -> None:
        if self.phase == "moving":
            self._predict(self.Fp_prev)

    def _kf(self, Fp: float, has_u: bool, z_u: float, R_u: float, has_F: bool, z_F: float) -> None:
        """`_predict`, then `_update(0, z_u, R_u)` if `has_u`, `_update(2, z_F, R_F)` if `has_F`: one kernel call."""
        self.u, self.v, self.F, self.D, self.P = self._K.kf_step_k(
            (self.u, self.v, self.F, self.D), self.P, self.dt, float(self.M), self.Fp_prev, Fp,
            (self.q_u, self.q_v, self.q_F, self.q_D), (has_u, z_u, R_u), (has_F, z_F, self.R_F))
        self.Fp_prev = Fp

    def _predict(self, Fp: float) -> None:
        """x_k = Φ x_{k-1} + input: a = (ΔF(t) - F_pneu(t))/M, both linear over the step."""
        self._kf(Fp, False, 0.0, 0.0, False, 0.0)

    def _update(self, i: int, z: float, R: float) -> None:
        """Scalar measurement of state component `i` (0: u, 2: ΔF)."""
        self.u, self.v, self.F, self.D, self.P = self._K.kf_update_k(i, z, R, self.u, self.v, self.F, self.D, self.P)
