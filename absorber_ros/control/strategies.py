"""The IPC strategies (Table 1) and the classical AIA baseline, registered by name.

Every controller sees only its `ControllerConfig` and the `SensorSample`s; a `StateEstimator`
turns the samples into the state at the control instant. Per step (control.md):
kinematic block (KOC) -> identification (ΔF, inside the estimator) -> prediction -> correction.

- `two_stage`: SDP with the extreme valve until a reaches a_opt, then IDP for the rest of the step
- `constant_valve`: SDP first (extreme opening when a_opt is not reachable), else one SODP opening
  (closed form, Eqs. 57-58); `constant_valve_bounded` uses the bounded minimisation (Eqs. 55-56)
- `constant_valve_alt`: no prediction step, closed-form SODP every step, clipped
- `assumed_kinematics`: GIDP with linear assumed kinematics (Eqs. 59-69);
  `assumed_kinematics_quadratic`, `assumed_kinematics_exponential`: the other families
- `aia`: identify v0 at onset, plan the feasible path once, track it open-loop in time

End of the stroke: below `freeze_fraction` of the onset velocity the KOC target is frozen (its
divisor d - u vanishes there); once the estimated velocity falls below `stop_fraction` of it, the
object counts as stopped and the valve opens fully so that the pressures equalise (small rebound).
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from ..physics.plant import SENSOR_CHANNELS, SensorSample, ValveCommand
from . import _kernel
from .actuator import Actuator
from .base import ControllerConfig, PassiveController, Stage, StepCommand, step_command, valve_command
from .blocks import (
    KINEMATICS,
    KINEMATICS_CODE,
    GasState,
    StepModel,
    extreme_area,
    idp,
    koc,
    polynomial_kinematics,
    sdp,
)
from .blocks import Samples as _Samples
from .estimation import Estimate, StateEstimator
from .registry import register

_new = tuple.__new__

Plan = tuple[tuple[float, ...], str, float]
"""(profile of areas over the step, stage, predicted end-of-step acceleration)."""


FAST_STAGES: tuple[str, ...] = ("", "closed", "open", "sdp", "idp", "sodp", "gidp", "track", "stopped")
"""The stages a one-call step plans, by `_kernel.ST_*` (the strings the strategies' `correct` returns)."""


_readings = operator.attrgetter(*SENSOR_CHANNELS)
"""A sample's readings as the kernel takes them (`_kernel.est_moving_k`'s `y`: a tuple in `SENSOR_CHANNELS`
order)."""
_NO_SCHEDULE = np.empty((1, 1))
"""`ipc_span_k`'s schedule argument for the strategies that have none (AIA's only)."""


class StepPlan(NamedTuple):
    """What `_step` decided: the required opening over the step and the signals that explain it."""

    profile: tuple[float, ...]
    stage: str
    a_opt: float = math.nan
    dF: float = math.nan
    a_pred: float = math.nan
    fault: str = ""


class ControllerFrame:
    """What every model-based controller here shares: the estimator, the actuator model, the loop that
    never raises (faults fall back to the safe opening), and the valve after the stop."""

    name = "frame"

    def __init__(self, cfg: ControllerConfig, n_profile: int = 5, stop_fraction: float = 0.002,
                 post_stop: str = "open", post_ramp: int = 0) -> None:
        self.cfg = cfg
        self.model = StepModel(cfg)
        self.est = StateEstimator(cfg, StepModel(cfg))
        self.act = Actuator(cfg.actuator, cfg.dt, cfg.area_min, cfg.area_max, cfg.substeps)
        self.tuning = cfg.tuning
        self.n = max(n_profile, 2)
        self.grid = tuple(j / (self.n - 1) for j in range(self.n))
        self.taus = tuple(s * cfg.dt for s in self.grid)
        self.stop_fraction = stop_fraction
        self.post_area = cfg.area_max if post_stop == "open" else cfg.area_min
        self.post_ramp = post_ramp
        self._Z: Any = None
        """The strategy's constants, the record `_kernel.STRATEGY` (`_strategy_constants`), built on first use."""

    def _strategy_constants(self, **own: float) -> Any:
        """The record `_kernel.STRATEGY`: the valve limits and the step, then the strategy's own fields `own`, as
        floats, in the container the kernel copy takes (as `StepModel.C`)."""
        cfg = self.cfg
        return _kernel.STRATEGY.new(self.model.K is _kernel, own, lo=cfg.area_min, hi=cfg.area_max, dt=cfg.dt)

    def reset(self) -> None:
        self.est.reset()
        self.act.reset()
        self._fast_q: np.ndarray | None = None
        """The one-call numbers' constants (`_kernel_constants`), fixed from v0's refinement on: built then."""
        self._area_prev = ValveCommand.constant(self.cfg.area_min)
        self.stopped = False
        self._last_area = self.cfg.area_min
        self._post_k = 0
        self.x_last: GasState | None = None
        """The estimated state the last command was computed from (for tests and diagnostics)."""

    def step(self, sample: SensorSample) -> StepCommand:
        t0 = time.perf_counter()
        try:
            p = self._step(sample)
            cmd = valve_command(p.profile, sample.step)
        except Exception as exc:  # never raise into the loop: report and fall back to the safe area
            cmd = ValveCommand.constant(self.cfg.safe_area, sample.step)
            p = StepPlan(cmd.profile, Stage.SAFE, fault=f"internal error: {type(exc).__name__}: {exc}")
        if self.act.ideal:
            actual = cmd
        else:
            self.act.push(sample.step, cmd)
            actual = valve_command(self.act.advance(sample.step), sample.step)
        est = self.est
        est.commanded(actual)
        self._area_prev = actual
        if not self.stopped:
            self._last_area = cmd.profile[-1]
        return step_command(command=cmd, stage=p.stage, a_opt=p.a_opt, dF=p.dF, a_pred=p.a_pred,
                            compute_s=time.perf_counter() - t0, fault=p.fault, A_act_pred=actual.profile[-1],
                            M_eq=est.M, notes=est.notes)

    def _step(self, sample: SensorSample) -> StepPlan:
        raise NotImplementedError

    def kernel_work(self) -> bool:
        """Whether the strategy's own numerics are kernel calls (what `control.kernel.warm_up` builds)."""
        return False

    # ------------------------------------------------------------------ the in-process loop's spans
    def _kernel_ready(self) -> bool:
        """Whether the estimator's and the model's numbers may run in one kernel call a step: the compiled copy
        for both, no sensor latency, no quantiser range to saturate, the mass told, an ideal actuator."""
        est, K = self.est, self.model.K
        return not (K is _kernel or est._K is not K or est.L != 0 or not est.mass_known or math.isfinite(est.p_sat)
                    or not self.act.ideal)

    def _span_buffers_new(self) -> None:
        self._fast_prof = np.empty(max(len(self.grid), 3))
        self._span_last = np.empty_like(self._fast_prof)
        self._span_Sb = np.empty_like(self.est.S)

    def _kernel_constants(self, stop_fraction: float, open_lead: float, freeze_fraction: float,
                          rearm_fraction: float) -> np.ndarray:
        """The record `_kernel.STEP`, fixed from the onset on (the compiled copy's: the one-call step is its only
        user); and the mass (`_fast_M`), as the kernel takes it."""
        cfg, est = self.cfg, self.est
        self._fast_M = float(est.M)
        return _kernel.STEP.new(  # type: ignore[no-any-return]
            False, bias1=est.bias1, bias2=est.bias2, uen=1.0 if est.u_enabled else 0.0, stopf=stop_fraction,
            lead=open_lead, freeze=freeze_fraction, d=cfg.stroke, lo=cfg.area_min, hi=cfg.area_max, dt=cfg.dt,
            post=self.post_area, rearm=rearm_fraction)

    def _span_stopped_ok(self) -> bool:
        """Whether a span may play the opening after the stop: not stopped, or past the ramp to it."""
        return not self.stopped or self._post_k >= self.post_ramp

    def span_ready(self, step: int) -> bool:
        """Whether the in-process loop may run from `step` on in one kernel call (`_kernel.ipc_span_k`)."""
        return False

    def span_args(self, L: np.ndarray) -> tuple:
        """`_kernel.ipc_span_k`'s controller `ctrl`, one tuple (its strategy, estimator and model records); the
        controller's part of its loop state `L` filled in (the tracked opening, the last pressures, the valve closed
        so far, ...)."""
        est = self.est
        sp = L.view(_kernel.SPAN_DTYPE)[0]
        sp["area"] = est._track_area()
        sp["pp1"], sp["pp2"] = est.p_prev  # type: ignore[misc]
        sp["closed"] = 1.0 if est.valve_closed_so_far else 0.0
        sp["ameas"] = math.nan
        sp["stopped"] = 1.0 if self.stopped else 0.0
        sp["postk"] = self._post_k
        return (*self._span_strategy(L), est.E, est.S, self.model.C, self._fast_M, self._fast_q, self._span_Sb)

    def span_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """`ipc_span_k`'s scratch profile and where it writes the last command's profile."""
        return self._fast_prof, self._span_last

    def span_done(self, L: np.ndarray, step: int) -> None:
        """The state after a span whose last step was `step`, as its steps one by one leave it (`step`)."""
        est = self.est
        sp = L.view(_kernel.SPAN_DTYPE)[0]
        est.fused(step, float(sp["ameas"]))
        st = _new(GasState, tuple(sp["g"].tolist()))
        est.adopt(st)
        est.valve_closed_so_far = bool(sp["closed"] > 0.0)
        cmd = valve_command(tuple(self._span_last[:int(sp["nlast"])].tolist()), step)
        est.cmds.append(cmd)
        self._area_prev = cmd
        if not self.stopped:
            self._last_area = cmd.profile[-1]
        self._post_k = int(sp["postk"])
        self._span_state(L, st)

    def _span_strategy(self, L: np.ndarray) -> tuple:
        """`ipc_span_k`'s arguments from `kind` to `a_plat`; the strategy's own part of `L` filled in."""
        raise NotImplementedError

    def _span_state(self, L: np.ndarray, st: GasState) -> None:
        """The strategy's own state after a span (`span_done`), `st` the last estimate."""

    def _post_stop(self) -> tuple[float, ...]:
        """After the stop: move the valve to `post_area` over `post_ramp` steps (pressures equalise)."""
        a0 = self._last_area
        n = self.post_ramp
        k = self._post_k
        self._post_k += 1
        if n <= 0 or k >= n:
            return (self.post_area,)
        return (a0 + (self.post_area - a0) * k / n, a0 + (self.post_area - a0) * (k + 1) / n)


class IPCController(ControllerFrame):
    """Shared frame of the IPC strategies: KOC, prediction, correction and the end of the stroke.

    Actuator-aware (docs/control.md): with a nominal actuator that is not ideal, the estimated state
    is predicted over the dead time through the actual opening the commands already sent give
    (`Actuator`), the strategy plans at that instant, the lag is inverted (`Actuator.invert`) and
    the valve opens ahead of the KOC switch (stage `lead`). With an ideal actuator none of this runs.
    """

    name = "ipc"
    KIND: int | None = None
    """The strategy's correction in the kernel (`_kernel.SPAN_*`, run by `correct` and the one-call step), None for
    a strategy whose `correct` is its own Python (a user's: it runs without kernel work, on the general path)."""
    observer = True
    """Whether the correction sees the one-step observer's state on noisy sensors (`_smooth`)."""
    plans_actuator = False
    """True for a correction whose own model holds the actuator (no lag inversion, no opening lead)."""

    def __init__(self, cfg: ControllerConfig, n_profile: int = 5, freeze_fraction: float = 0.1,
                 stop_fraction: float = 0.002, post_stop: str = "open", post_ramp: int = 0,
                 open_lead: float = 2e-4) -> None:
        super().__init__(cfg, n_profile, stop_fraction, post_stop, post_ramp)
        sk = cfg.sensors
        noisy = self.observer and any(c.noise > 0.0 for c in (sk.pressure, sk.acceleration, sk.displacement))
        self._w_meas = cfg.tuning.observer_gain if noisy else 1.0
        self._w_kin = cfg.tuning.observer_gain_kinematics if noisy else 1.0
        self.freeze_fraction = freeze_fraction
        self.open_lead = open_lead
        self.rearm_fraction = 0.2
        self._hand_on = self._w_meas >= 1.0 and self.act.dead_steps <= 0.0
        """No observer and no dead time: the correction plans on the estimate itself."""
        self._direct = self.act.ideal or self.plans_actuator
        """The clipped plan is the command (no lag inversion, no opening lead)."""
        self._fast: bool | None = None
        """Whether `_fast_step` applies (its kernel correction `KIND`), None until its first step."""
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.a_freeze = math.nan
        self._lead = False
        self._lead_M = math.nan
        """The mass the lead was decided on (mass-blind: re-checked when M_eq has changed since)."""
        self._switched = False
        self._req_prev = math.nan
        self._e_prev = math.nan
        self._area0 = self.cfg.area_min
        self._xs: GasState | None = None
        self._xs_M = math.nan
        self._xp_next: tuple[int, GasState] | None = None
        self._area_prev = ValveCommand.constant(self.cfg.area_min)

    def _predict_delay(self, x: GasState, step: int) -> tuple[GasState, float]:
        """The state when the command sent now starts to act (dead time θ ahead), through the actual
        opening of the commands already sent, with the identified ΔF trend; and the opening then.

        One RK4 step per control step of θ (one RK4 over the whole 0.2 ms is not enough: two_stage
        1.20 instead of 1.02 on `realistic`)."""
        act = self.act
        area = act.area
        if act.dead_steps <= 0.0:
            return x, area
        dt = self.cfg.dt
        D = self.est.D if self.tuning.disturbance_trend else 0.0
        m = self.model
        if act.dead_whole:  # whole dead steps: the windows first, then the RK4 chain in one kernel call
            win = act.step_window if act.whole_windows else act.window
            wins = []
            for j in range(act.dead_int):
                w = win(area, step + j)
                wins.append(w)
                area = w[-1]
            first, last = m.K.delay_chain_k(m.C, m.M, x[:], tuple(wins), dt, 0.5 * D * dt)
            self._xp_next = (step + 1, _new(GasState, first))
            return _new(GasState, last), area
        left = act.dead_steps
        j = 0
        while left > 1e-9:
            f = min(left, 1.0)
            w = act.window(area, step + j, 0.0, f, 1) if f < 1.0 else act.window(area, step + j)
            x = m.integrate(x._replace(dF=x.dF + 0.5 * D * f * dt), _Samples(w).at, f * dt, 1)
            x = x._replace(dF=x.dF + 0.5 * D * f * dt)
            if j == 0 and f == 1.0 and act.dead_steps >= 1.0:
                self._xp_next = (step + 1, x)  # the observer's prediction for the next step (same window)
            area = w[-1]
            left -= f
            j += 1
        return x, area

    def _smooth(self, x: GasState) -> GasState:
        """The state the correction sees with noisy sensors: the model's one-step prediction from the last
        such state through the actual opening, corrected by the estimate with the constant gains
        `observer_gain` (pressures, ΔF) and `observer_gain_kinematics` (u, v) (docs/control.md)."""
        prev, self._xs = self._xs, None
        if self._w_meas >= 1.0:
            return x
        if prev is not None and abs(self._xs_M - self.est.M) <= 0.01 * self.est.M:  # ΔF = M a + F_pneu: same M
            cached, self._xp_next = self._xp_next, None
            if cached is not None and cached[0] == self.est.last_step:
                xp = cached[1]  # computed by the dead-time prediction, ΔF trend included
                F = xp.dF
            else:
                xp = self.model.integrate(prev, self._area_prev.at, self.cfg.dt, 1)
                F = xp.dF + self.est.D * self.cfg.dt
            w = self._w_meas
            p1 = xp.p1 + w * (x.p1 - xp.p1)
            p2 = xp.p2 + w * (x.p2 - xp.p2)
            F += w * (x.dF - F)
            wk = self._w_kin
            u = xp.u + wk * (x.u - xp.u)
            v = xp.v + wk * (x.v - xp.v)
            cfg = self.cfg
            x = self.est.gas_state(u, v, (F - (p2 * cfg.A2 - p1 * cfg.A1)) / self.est.M, p1, p2, F)
        self._xs = x
        self._xs_M = self.est.M
        return x

    def _step(self, sample: SensorSample) -> StepPlan:
        if self._fast is not False:
            plan = self._fast_step(sample)
            if plan is not None:
                return plan
        return self._plan(self.est.update(sample), sample)

    def _own_constants(self) -> dict[str, float]:
        """The strategy's own fields of `Z` (`_strategy_constants`)."""
        return {}

    def _kernel_grid(self) -> tuple[float, ...]:
        """The profile's instants the kernel correction takes: the fractions of the step `grid`."""
        return self.grid

    def _kernel_setup(self) -> None:
        """The kernel correction's constants, instants and output profile (`Z`, `_grid_k`, `_prof`)."""
        plain = self.model.K is _kernel
        self._Z = self._strategy_constants(**self._own_constants())
        g = self._kernel_grid()
        self._grid_k: tuple[float, ...] | np.ndarray = g if plain else np.array(g, dtype=float)
        self._prof: list[float] | np.ndarray = [0.0] * len(g) if plain else np.empty(max(len(g), 3))

    def kernel_work(self) -> bool:
        return self._kernel_kind() is not None

    def _kernel_kind(self) -> int | None:
        """`KIND` when `correct` is the kernel's (a subclass that overrides `correct` plans with its own, in Python)."""
        return self.KIND if type(self).correct in _KERNEL_CORRECTS else None

    def _kernel_correct(self, x: GasState, a_opt: float) -> Plan:
        """The correction `KIND` in one kernel call (`_kernel.correct_k`): the unclipped profile, its stage and the
        predicted end-of-step acceleration."""
        if self._Z is None:
            self._kernel_setup()
        m, prof = self.model, self._prof
        a_pred, stage, n = m.K.correct_k(self.KIND, m.C, m.M, x[:], a_opt, self._Z, self._grid_k, prof)
        return tuple(prof[:n] if isinstance(prof, list) else prof[:n].tolist()), FAST_STAGES[stage], a_pred

    def _fast_step(self, sample: SensorSample) -> StepPlan | None:
        """`_plan(est.update(sample), sample)` in one kernel call (`_kernel.ipc_step_k`: `ipc_prelude_k`, then the
        strategy's correction `KIND` as `correct` calls it), the same numbers, where the configuration allows
        (compiled kernel, ideal sensors' timing: no latency, no saturation; the mass told; no observer, dead time or
        lag to plan through) and the sample is the next one of a moving impact. None: nothing was changed, the
        Python path takes the sample. When the kernel only estimated (a stop, a state that is not physical, numerics
        that raised), the plan is the Python path's from that estimate."""
        est = self.est
        last = est.last_step
        if self.stopped or last is None or sample.step != last + 1 or est.phase != "moving":
            return None
        fast = self._fast
        if fast is None:
            fast = self._fast = self._fast_setup()
            if fast is False:
                return None
        Q = self._fast_q
        if Q is None:
            Q = self._fast_q = self._fast_constants()
        area = est._track_area()
        pp1, pp2 = est.p_prev if area > 0.0 else (0.0, 0.0)  # type: ignore[misc]
        prof = self._fast_prof
        r, a_pred, stage, n = self.model.K.ipc_step_k(
            self.KIND, est.E, est.S, self.model.C, self._fast_M, Q, self._Z, self._grid_k, _readings(sample),
            (area, pp1, pp2, est.valve_closed_so_far), self.a_freeze, prof)
        if r[0] == _kernel.FAST_HANDOFF:
            return None
        est.fused(sample.step, r[4])
        st = _new(GasState, r[1])
        if n < 0 or r[0] != _kernel.FAST_PLANNED:
            return self._plan(est.conclude(st, refine=False), sample)
        est.adopt(st)
        self._planned_on(st, r[2])
        return _new(StepPlan, (tuple(prof[:n].tolist()), FAST_STAGES[stage], r[3], st.dF, a_pred, ""))

    def _fast_setup(self) -> bool:
        """Whether `_fast_step` applies: a kernel correction (`KIND`, `_kernel_kind`) on the kernel's own path."""
        if self._kernel_kind() is None or not self._kernel_ready() or not self._hand_on or not self._direct:
            return False
        if self._Z is None:
            self._kernel_setup()
        self._span_buffers_new()
        return True

    def span_ready(self, step: int) -> bool:
        est = self.est
        return (bool(self._fast) and self._fast_q is not None and self._span_stopped_ok()
                and est.last_step == step - 1 and est.phase == "moving")

    def _span_strategy(self, L: np.ndarray) -> tuple:
        L.view(_kernel.SPAN_DTYPE)[0]["afreeze"] = self.a_freeze
        return self.KIND, self._Z, self._grid_k, _NO_SCHEDULE

    def _span_state(self, L: np.ndarray, st: GasState) -> None:
        self._planned_on(st, float(L.view(_kernel.SPAN_DTYPE)[0]["afreeze"]))

    def _planned_on(self, st: GasState, a_freeze: float) -> None:
        """What `_plan` leaves of a plan on the estimate `st` with the estimate handed on (`_hand_on`)."""
        self._xs = None
        self._area0 = self.act.area
        self.x_last = st
        self.a_freeze = a_freeze

    def _fast_constants(self) -> np.ndarray:
        """The record `_kernel.STEP` for this strategy, fixed from the onset on."""
        return self._kernel_constants(self.stop_fraction, self.open_lead, self.freeze_fraction, self.rearm_fraction)

    def _plan(self, e: Estimate, sample: SensorSample) -> StepPlan:
        """The plan for the estimate `e` of `sample` (KOC, prediction, correction, clipping; the actuator's lead
        and lag inversion)."""
        cfg, est = self.cfg, self.est
        self.model.M = est.M  # M_eq when identified online (controller.mass: unknown)
        st = e.state
        if e.fault or e.phase == "rest" or st is None:
            self._xs = None
            if e.fault:
                return StepPlan((cfg.safe_area,), Stage.SAFE, fault=e.fault)
            return StepPlan((cfg.area_min,), Stage.REST)
        if not est.mass_ready:
            if math.isnan(est.decision_mass()):  # no acceleration sample yet
                return StepPlan((cfg.area_min,), Stage.CLOSED, dF=st.dF)
            if not self.plans_actuator:
                plan = self._pending(st, sample.step)
                if plan is not None:
                    return plan
        xs = self._xs
        if xs is not None and self._xs_M != est.M:  # M_eq refined: the observer's state re-expressed, a kept
            self._xs = xs._replace(dF=xs.dF + (est.M - self._xs_M) * xs.a)
            self._xs_M = est.M
            self._xp_next = None
        if self._hand_on:  # `_smooth` and `_predict_delay` would hand the estimate on
            self._xs = None
            x, area0 = st, self.act.area
        else:
            x, area0 = self._predict_delay(self._smooth(st), sample.step)
        self._area0 = area0
        self.x_last = x
        v_on = est.v_onset
        xv = x.v
        if not self.stopped and _kernel.stops_k(xv, v_on, self.a_freeze, self.stop_fraction, self.open_lead):
            self.stopped = True
        elif self.stopped and _kernel.rearms_k(xv, v_on, self.rearm_fraction):  # hit again: control again
            self.stopped = False
            self.a_freeze = math.nan
            self._post_k = 0
            self._switched = self._lead = False
        if self.stopped:
            return StepPlan(self._post_stop(), Stage.STOPPED, dF=x.dF)
        self.a_freeze, a_opt = _kernel.target_k(x.u, xv, v_on, self.a_freeze, self.freeze_fraction, cfg.stroke)
        profile, stage, a_pred = self.correct(x, a_opt)
        lo, hi = cfg.area_min, cfg.area_max
        # clip; a NaN (the plan asks for a non-physical pressure) takes the extreme opening of Eq. 47
        clipped = list(profile)
        _kernel.clip_k(clipped, len(clipped), lo, hi, lo if x.a > a_opt else hi)
        prof = tuple(clipped)
        if self._direct:
            return _new(StepPlan, (prof, stage, a_opt, x.dF, a_pred, ""))
        if not self._switched:
            if x.a <= a_opt or area0 >= 0.999 * hi or (self._lead and area0 >= idp(self.model, x, (0.0,))[0]):
                self._switched = True
                self._lead = False
            elif self._lead and self._lead_M != self.est.M and not self._lead_needed(x, a_opt, lo):
                self._lead = False  # mass-blind: decided on the lighter pending mass; not needed from closed now
            elif self._lead or self._lead_needed(x, a_opt, area0):
                self._lead = True
                self._lead_M = self.est.M
                return StepPlan((hi,), Stage.LEAD, a_opt, x.dF, math.nan)
        return StepPlan(self._invert(prof, area0), stage, a_opt, x.dF, a_pred)

    def _invert(self, prof: tuple[float, ...], area0: float) -> tuple[float, ...]:
        """The command whose actual opening follows `prof` from `area0` (smoothed lag inversion)."""
        rate = 0.0 if math.isnan(self._req_prev) else (prof[0] - self._req_prev) / self.cfg.dt
        self._req_prev = prof[-1]
        return self.act.invert(prof, area0, self.tuning.lag_gain, rate, clip=True)

    def _pending(self, st: GasState, step: int) -> StepPlan | None:
        """Mass-blind, M_eq not adopted yet: the valve closed or fully open (stage `lead`), no correction
        on a mass not known yet (with an ideal valve: closed until the KOC level, then the fit as it
        stands). The lead is decided on the light-side decision mass, from the state
        predicted over the dead time with it (ΔF constant, as in the fit), and kept unless, on a
        heavier decision mass since, it is not needed even from a closed valve. None (go on with the
        fit as it stands) once the lead has opened the valve fully."""
        cfg = self.cfg
        if self.act.ideal:  # no lead to decide: closed until the light-side state reaches the KOC level
            Md = self.est.decision_mass()
            x = st._replace(dF=st.dF + (Md - self.model.M) * st.a)
            a_opt = koc(x.u, x.v, cfg.stroke)
            if x.a > a_opt:
                return StepPlan((cfg.area_min,), Stage.CLOSED, a_opt, st.dF, math.nan)
            self.est.force_mass()
            self.model.M = self.est.M
            return None
        if self._lead and self.act.area >= 0.999 * cfg.area_max and self.est.force_mass():
            self.model.M = self.est.M
            return None
        M, Md, D = self.model.M, self.est.decision_mass(), self.est.D
        self.model.M = Md
        self.est.D = 0.0  # ΔF held constant over the dead time, as in the fit (its trend is not known yet)
        try:
            x, area0 = self._predict_delay(st._replace(dF=st.dF + (Md - M) * st.a), step)
            a_opt = koc(x.u, x.v, cfg.stroke)
            if not self._lead:
                self._lead = x.a <= a_opt or self._lead_needed(x, a_opt, area0)
                self._lead_M = Md
            elif Md > self._lead_M:
                self._lead = x.a <= a_opt or self._lead_needed(x, a_opt, cfg.area_min)
                self._lead_M = Md
        finally:
            self.model.M, self.est.D = M, D
        self._xp_next = None
        self._area0 = area0
        self.x_last = x
        if self._lead:
            return StepPlan((cfg.area_max,), Stage.LEAD, a_opt, st.dF, math.nan)
        return StepPlan((cfg.area_min,), Stage.CLOSED, a_opt, st.dF, math.nan)

    def _lead_needed(self, x: GasState, a_opt: float, area0: float) -> bool:
        """Opening ahead of the KOC switch: True when the closed-valve prediction reaches the KOC level
        sooner than the actuator, commanded fully open, takes to reach the plateau opening."""
        scale = self.tuning.open_lead
        if scale <= 0.0:
            return False
        cfg, m, dt = self.cfg, self.model, self.cfg.dt
        lo = cfg.area_min
        horizon = scale * self.act.lead_time(area0, 0.9 * cfg.area_max)
        n = int(math.ceil(min(horizon, 0.005) / dt))
        if n <= 0:
            return False
        e = x.a - a_opt
        e_prev, self._e_prev = self._e_prev, e
        if e_prev == e_prev and e < e_prev and e / (e_prev - e) * dt > 2.0 * horizon:
            return False  # the discrepancy closes too slowly for the switch to come within the horizon
        closed = _Samples((lo,)).at
        y = x
        for j in range(n):
            y1 = m.integrate(y, closed, dt, 1)
            a_t = koc(y1.u, y1.v, cfg.stroke)
            if y1.a <= a_t:
                e0, e1 = y.a - koc(y.u, y.v, cfg.stroke), y1.a - a_t
                t_sw = (j + (e0 / (e0 - e1) if e0 != e1 else 1.0)) * dt
                a_plat = idp(m, y1._replace(a=a_t), (0.0,))[0]
                if not math.isfinite(a_plat):
                    return True
                return t_sw <= scale * self.act.lead_time(area0, min(a_plat, cfg.area_max))
            y = y1
        return False

    def correct(self, x: GasState, a_opt: float) -> Plan:
        """The strategy's correction for the state `x` and the KOC target `a_opt`: the profile of openings over the
        step (unclipped), its stage and the predicted end-of-step acceleration. The kernel's (`KIND`); a user's
        strategy overrides it in Python."""
        if self.KIND is None:
            raise NotImplementedError(f"{type(self).__name__} has no `correct` and no kernel correction (`KIND`)")
        return self._kernel_correct(x, a_opt)

    # ------------------------------------------------------------------ helpers
    def _label(self, areas: Sequence[float], default: str) -> str:
        """The stage of a plan at an extreme ("closed", "open"), else `default` (`_kernel.label_k`)."""
        code = _kernel.label_k(areas, len(areas), self.cfg.area_min, self.cfg.area_max, _kernel.ST_NONE)
        return default if code == _kernel.ST_NONE else FAST_STAGES[code]


class AssumedKinematics(IPCController):
    """Strategy 3 (Sect. 6): assumed kinematics over the step + Generalised IDP (Eqs. 59-69).

    `horizon` (in steps, default 1 = the paper): the linear profile reaches b_opt after `horizon`
    steps instead of one, and only the first step is applied (receding horizon). With 1 the
    end-of-step discrepancy is -e0/2 (the approach alternates in sign); 1.5 is dead-beat (zero at
    the end of the step); 2 leaves e0/4 and halves the gain on estimation noise.
    """

    name = "assumed_kinematics"

    def __init__(self, cfg: ControllerConfig, family: str = "linear", n_profile: int | None = None,
                 **kw: object) -> None:
        """`n_profile`: samples of the opening over the step. Linear kinematics: 3 (start, middle, end;
        2, 3 and 5 give the same ratios to 1e-4 on default/elastic/viscous/noisy); the curved families
        need 5 (quadratic on viscous: 1.071 with 3, 1.027 with 5)."""
        n = n_profile if n_profile is not None else (3 if family == "linear" else 5)
        self.horizon = float(kw.pop("horizon", cfg.tuning.horizon))  # type: ignore[arg-type]
        super().__init__(cfg, n_profile=n, **kw)  # type: ignore[arg-type]
        if family not in KINEMATICS:
            raise ValueError(f"`family` {family!r} is not one of {', '.join(KINEMATICS)}")
        self.family = family
        self.kin = KINEMATICS[family]
        if family != "linear":
            self.name = f"assumed_kinematics_{family}"
        lag = cfg.actuator.time_constant / cfg.dt if cfg.actuator.model == "lag" else 0.0
        self.horizon_eff = max(self.horizon, lag)
        """With a lagging valve the assumed kinematics reach b_opt no sooner than its time constant:
        a faster profile is one the valve cannot follow (the lag inversion would saturate)."""

    KIND = _kernel.SPAN_GIDP

    def _own_constants(self) -> dict[str, float]:
        return {"family": KINEMATICS_CODE[self.family], "horizon": self.cfg.dt * self.horizon_eff}

    def _kernel_grid(self) -> tuple[float, ...]:
        return self.taus


class TwoStage(IPCController):
    """Strategy 1 (Sect. 4): SDP with the extreme valve until a = a_opt, then IDP (Eqs. 47-53)."""

    name = "two_stage"
    observer = False  # its extreme-valve stage already keeps the valve still on noisy sensors; the observer costs ratio

    def __init__(self, cfg: ControllerConfig, n_profile: int = 11, sdp_substeps: int = 4, **kw: object) -> None:
        super().__init__(cfg, n_profile=n_profile, **kw)  # type: ignore[arg-type]
        self.sdp_n = sdp_substeps

    KIND = _kernel.SPAN_TWO_STAGE

    def _own_constants(self) -> dict[str, float]:
        return {"nsdp": int(self.sdp_n)}

    def correct(self, x: GasState, a_opt: float) -> Plan:
        if self.act.ideal:  # SDP and IDP in one kernel call
            return self._kernel_correct(x, a_opt)
        # SDP through the actuator: the opening moves towards the extreme with its lag from where it is
        cfg, dt, m = self.cfg, self.cfg.dt, self.model
        grid = self.grid
        if self._Z is None:
            self._kernel_setup()
        prof = self._prof
        act, a0, ext = self.act, self._area0, extreme_area(cfg, x.a, a_opt)

        def toward(s: float) -> float:
            return act.toward(a0, ext, s * dt)

        r = sdp(m, x, a_opt, dt, self.sdp_n, toward)
        if not r.reached:
            return tuple([toward(s) for s in grid]), "closed" if ext <= cfg.area_min else "open", r.state.a
        for j, s in enumerate(grid):
            prof[j] = toward(s)
        sc, xc = r.s, r.state
        # IDP from t_cc: the samples after s_cc follow Eq. 53, those before keep the extreme opening
        m.K.idp_tail_k(m.C, m.M, xc[:], sc, dt, self._grid_k, prof)
        n = len(grid)
        return tuple(prof[:n] if isinstance(prof, list) else prof[:n].tolist()), "idp" if sc < 1e-9 else "sdp", xc.a


class ConstantValve(IPCController):
    """Strategy 2 (Sect. 5): one constant opening per step from SODP (Eqs. 54-58).

    `standard=True` runs SDP first and keeps the extreme opening when a_opt is not reachable in
    the step; `standard=False` is the alternative version (SODP every step, clipped).
    `method`: 'linear' (closed form, Eqs. 57-58) or 'bounded' (minimisation from the IDP guess).
    """

    name = "constant_valve"

    def __init__(self, cfg: ControllerConfig, standard: bool = True, method: str = "linear", **kw: object) -> None:
        super().__init__(cfg, **kw)  # type: ignore[arg-type]
        if method not in ("linear", "bounded"):
            raise ValueError(f"`method` {method!r} is not one of linear, bounded")
        self.standard = standard
        self.method = method
        self.bounded = method == "bounded"
        base = "constant_valve" if standard else "constant_valve_alt"
        self.name = base + ("_bounded" if method == "bounded" else "")

    KIND = _kernel.SPAN_CONSTANT_VALVE

    def _own_constants(self) -> dict[str, float]:
        return {"standard": 1.0 if self.standard else 0.0, "bounded": 1.0 if self.bounded else 0.0}


class AIA(ControllerFrame):
    """Classical Adaptive Impact Absorption (Sect. 2.2): identify, plan once, track open-loop.

    `identify_steps` samples after the onset, v0 is taken from the estimator (M is the nominal
    mass); the classical approach knows no disturbance, so ΔF = 0 unless `identify_force` (then
    the ΔF identified at that instant is frozen for the whole stroke). The feasible path (closed valve to the
    KOC level, then constant force to d; Eqs. 25-26) is
    predicted with the step model and its valve schedule computed by inverse dynamics; the
    schedule is then played back in time without feedback.
    """

    name = "aia"

    def __init__(self, cfg: ControllerConfig, identify_steps: int = 5, identify_force: bool = False,
                 **kw: object) -> None:
        super().__init__(cfg, **kw)  # type: ignore[arg-type]
        self.identify_steps = identify_steps
        self.identify_force = identify_force
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.k_move = 0
        self.schedule: np.ndarray | None = None
        """The valve schedule (steps x grid), planned once (`_plan`)."""
        self.k_plan = 0
        self.a_plat = math.nan
        self._span: tuple | bool | None = None
        """`ipc_span_k`'s strategy arguments for this run's schedule, False where spans do not apply, None until
        the schedule's first span."""

    def span_ready(self, step: int) -> bool:
        est = self.est
        if self.schedule is None or not self._span_stopped_ok() or est.last_step != step - 1:
            return False
        if self._span is None:
            self._span = self._kernel_ready()
            if self._span:
                self._span_buffers_new()
                self._fast_q = self._kernel_constants(self.stop_fraction, 0.0, 0.0, math.inf)  # AIA stays stopped
                self._span = (_kernel.SPAN_AIA, self._strategy_constants(aplat=self.a_plat),
                              np.array(self.grid), self.schedule)
        return self._span is not False

    def kernel_work(self) -> bool:
        return True

    def _span_strategy(self, L: np.ndarray) -> tuple:
        sp = L.view(_kernel.SPAN_DTYPE)[0]
        sp["afreeze"] = math.nan
        sp["kplan"] = self.k_plan
        return self._span  # type: ignore[return-value]

    def _span_state(self, L: np.ndarray, st: GasState) -> None:
        self.k_plan = int(L.view(_kernel.SPAN_DTYPE)[0]["kplan"])

    def _step(self, sample: SensorSample) -> StepPlan:
        cfg = self.cfg
        if self.schedule is None:
            e = self.est.update(sample)
            if e.fault:
                return StepPlan((cfg.safe_area,), Stage.SAFE, fault=e.fault)
            if e.phase == "rest" or e.state is None:
                return StepPlan((cfg.area_min,), Stage.REST)
            self.k_move += 1
            if self.k_move < self.identify_steps:
                return StepPlan((cfg.area_min,), Stage.CLOSED, dF=e.state.dF)
            M = self.model.M = self.est.M
            st = e.state
            x = st if self.identify_force else st._replace(dF=0.0, a=-(st.p2 * cfg.A2 - st.p1 * cfg.A1) / M)
            self.schedule = self._plan(x)
            self.k_plan = 0
        # the estimator keeps running only to tell when the object has stopped
        e = self.est.update(sample)
        if e.state is not None and _kernel.stops_k(e.state.v, self.est.v_onset, math.nan, self.stop_fraction, 0.0):
            self.stopped = True
        k = self.k_plan
        self.k_plan += 1
        if self.stopped:
            return StepPlan(self._post_stop(), Stage.STOPPED)
        rows = self._rows
        prof, stage = rows[min(k, len(rows) - 1)]  # the last one: the opening held past the planned stop
        return _new(StepPlan, (prof, stage, -self.a_plat, math.nan, math.nan, ""))

    def _plan(self, x: GasState) -> np.ndarray:
        cfg, dt, m = self.cfg, self.cfg.dt, self.model
        d = cfg.stroke
        lo, hi = cfg.area_min, cfg.area_max
        # closed valve until the deceleration reaches the KOC level (predicted, ΔF frozen)
        closed = _Samples((lo,)).at
        t_sw = 0.0
        for _ in range(int(0.2 / dt)):
            r = sdp(m, x, koc(x.u, x.v, d), dt, 2)
            if r.reached and r.area <= lo:
                t_sw += r.s * dt
                x = r.state
                break
            x = m.integrate(x, closed, dt, 2)
            t_sw += dt
        a_c = koc(x.u, x.v, d)
        self.a_plat = -a_c
        # plateau: constant deceleration from the switch state to v = 0 (Eqs. 25-26, 48-53)
        # in the kernel (`_kernel.aia_schedule_k`): at t = (k + s) dt the IDP opening at τ = clip(t - t_sw, 0, T),
        # closed before the switch and where the plan asks for less than the minimum
        xc = x._replace(a=a_c)
        T = x.v / -a_c if a_c < 0.0 else 0.0
        out = np.empty((int(math.ceil((t_sw + T) / dt)), len(self.grid)))
        poly = polynomial_kinematics(xc, 0.0).poly  # type: ignore[attr-defined]
        m.K.aia_schedule_k(m.C, m.M, xc[:], poly, t_sw, T, dt, self.grid, lo, hi, out)
        prof = np.empty(len(self.grid))
        self._rows: list[tuple[tuple[float, ...], str]] = []
        """Each step's opening and stage (`_kernel.aia_row_k`), then the one held past the schedule's end."""
        for k in range(out.shape[0] + 1):
            stage, n = m.K.aia_row_k(out, k, lo, prof)
            self._rows.append((tuple(prof[:n].tolist()), FAST_STAGES[stage]))
        return out


_KERNEL_CORRECTS = frozenset({IPCController.correct, TwoStage.correct})
"""The `correct` methods that are the kernel's correction (`IPCController._kernel_kind`)."""


def _factory(cls: type, **kw: object):  # type: ignore[no-untyped-def]
    def make(cfg: ControllerConfig) -> IPCController:
        return cls(cfg, **kw)  # type: ignore[no-any-return]

    return make


register("passive", PassiveController, tags=("baseline",))
register("two_stage", _factory(TwoStage), tags=("paper",))
register("constant_valve", _factory(ConstantValve, standard=True), tags=("paper",))
register("constant_valve_alt", _factory(ConstantValve, standard=False), tags=("paper",))
register("constant_valve_bounded", _factory(ConstantValve, standard=True, method="bounded"))
register("assumed_kinematics", _factory(AssumedKinematics), tags=("paper",))
register("assumed_kinematics_quadratic", _factory(AssumedKinematics, family="quadratic"))
register("assumed_kinematics_exponential", _factory(AssumedKinematics, family="exponential"))
register("aia", _factory(AIA), tags=("baseline",))
