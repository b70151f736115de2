"""The plant's step API: advance one control step under a valve command.

``Plant(scenario).step(state, command, rng) -> StepResult(state, sample, truth)`` integrates the
full model with fixed RK4 sub-steps inside the control step (the command may vary within the
step), applies the actuator model, the end stops, the second impact and the leakage switch, and
produces the sensor sample the controller sees (noise, bias, quantisation, lag, latency, dropout,
all from the one seeded ``np.random.Generator``) together with the ground truth.
Time ``t`` counts from the start of the run; the impact happens at ``impact_time``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from operator import itemgetter
from typing import Any, TypeVar

import numpy as np

from ..errors import CommandError
from ..params import Scenario, SensorParams
from . import _kernel
from .kernel import FINE_RATIO, FINE_SPLIT
from .model import X_M1, X_M2, X_T1, X_T2, X_U, X_V, Forces, FullModel

SENSOR_CHANNELS = ("p1", "p2", "T1", "T2", "a", "u")
_T = TypeVar("_T")
__all__ = ["FINE_RATIO", "FINE_SPLIT", "Plant", "PlantState", "SensorSample", "StepResult", "Truth", "ValveCommand",
           "impact_step", "impact_time"]


def impact_step(s: Scenario) -> int:
    """The control step at which the object hits: the impact happens on a step boundary."""
    return int(round(s.impact.time / s.control.step))


def draws_from_seed(s: Scenario) -> bool:
    """Whether a run of `s` depends on its seed (`control.seed`): only a present sensor's noise or dropout draws
    from the generator, so two seeds of a scenario without either give the same run."""
    sp = s.sensors
    return any(p.enabled and (p.noise > 0.0 or p.dropout > 0.0)
               for p in (sp.pressure, sp.temperature, sp.acceleration, sp.displacement))


def impact_time(s: Scenario) -> float:
    """Time of the impact from the start of the run, s (`Plant(s).impact_time` without a plant)."""
    return impact_step(s) * s.control.step


@dataclass(frozen=True)
class ValveCommand:
    """The valve opening over the coming control step: samples equally spaced from its start to its end.

    One sample is a constant opening; two or more are joined linearly (strategies 1 and 3 shape the
    opening inside the step). ``step`` is the control step index the command answers.
    """

    profile: tuple[float, ...]
    step: int = -1

    def __post_init__(self) -> None:
        if len(self.profile) == 0:
            raise CommandError("`profile` must hold at least one sample")
        plain = True
        for i, a in enumerate(self.profile):
            if not math.isfinite(a):
                raise CommandError(f"`profile[{i}]` = {a!r} is not a finite area (m^2)")
            plain = plain and type(a) is float
        if not plain:  # coerced once here: the kernels take a tuple of floats (ints would not type)
            object.__setattr__(self, "profile", tuple(float(a) for a in self.profile))

    @classmethod
    def constant(cls, area: float, step: int = -1) -> ValveCommand:
        return cls((float(area),), step)

    def at(self, s: float) -> float:
        """Opening at fraction `s` in [0, 1] of the step."""
        return _kernel.command_at(self.profile, s)  # type: ignore[no-any-return]

    def clipped(self, lo: float, hi: float) -> ValveCommand:
        if lo <= min(self.profile) and max(self.profile) <= hi:
            return self
        return ValveCommand(tuple(min(max(a, lo), hi) for a in self.profile), self.step)


@dataclass(frozen=True)
class SensorSample:
    """What the sensors report at time `t` (SI: Pa, K, m/s², m); NaN marks a missing value."""

    t: float
    step: int
    p1: float
    p2: float
    T1: float
    T2: float
    a: float
    u: float


@dataclass(frozen=True)
class Truth:
    """The plant's true state at time `t` (for analysis and metrics; never shown to the controller)."""

    t: float
    step: int
    u: float
    v: float
    a: float
    p1: float
    p2: float
    T1: float
    T2: float
    m1: float
    m2: float
    area: float
    F_pneu: float
    F_dist: float
    F_ext: float
    F_stop: float
    mass: float
    energy: float
    impacted: bool
    bottomed: bool
    x: tuple[float, ...]

    @property
    def F_abs(self) -> float:
        return self.F_pneu + self.F_dist + self.F_stop


@dataclass(frozen=True)
class SensorState:
    """Internal state of the sensor models: lag filter outputs and latency buffers."""

    lag: tuple[float, ...]
    buffer: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class PlantState:
    """Everything needed to continue the simulation from time `t`."""

    t: float
    step: int
    x: tuple[float, ...]
    mass: float
    area: float
    impacted: bool
    second_done: bool
    bottomed: bool
    history: tuple[tuple[int, ValveCommand], ...]
    sensor: SensorState


@dataclass(frozen=True)
class StepResult:
    """The outcome of one control step."""

    state: PlantState
    sample: SensorSample
    truth: Truth


def unchecked_constructor(cls: type[_T]) -> Callable[..., _T]:
    """A keyword constructor for the frozen dataclass `cls` that hands the call's keywords to the new instance as
    its ``__dict__``, skipping the generated ``__init__`` (one ``object.__setattr__`` per field) and any
    ``__post_init__``: for the per-step objects of the hot paths (plant, loop, controllers), built from values
    already known valid (the caller vouches for what ``__post_init__`` would check). Every call names every field
    once, which `tests/test_records.py` checks on the sources (nothing checks it at run time). Measured: 332 ns on
    ten fields and 820 ns on `Truth`'s 21, against 895 and 1822 ns for the dataclass's ``__init__`` and 256 and
    372 ns for the positional constructor generated with `exec` that this replaced (a plant step after the
    impact, 9 µs, builds five: +0.7 µs)."""
    new, set_dict = object.__new__, object.__setattr__

    def make(**values: Any) -> _T:
        obj = new(cls)
        set_dict(obj, "__dict__", values)
        return obj

    make.__qualname__ = make.__name__ = f"unchecked_{cls.__name__}"
    return make


_truth, _state = unchecked_constructor(Truth), unchecked_constructor(PlantState)
new_sample = unchecked_constructor(SensorSample)
"""`SensorSample(t=..., ...)` without the frozen dataclass's per-field `__init__` (the loops' per-step sample)."""
_sensor_state, _result = unchecked_constructor(SensorState), unchecked_constructor(StepResult)
_sensed = itemgetter(*_kernel.SENSED)
"""The sensors' quantities of a truth row (`_kernel.SENSED`), as a tuple in `SENSOR_CHANNELS` order."""
_NO_PROFILE = np.empty(0)


def _sample(t: float, step: int, y: tuple[float, ...]) -> SensorSample:
    """The sample of the values `y` in `SENSOR_CHANNELS` order (p1, p2, T1, T2, a, u)."""
    return new_sample(t=t, step=step, p1=y[0], p2=y[1], T1=y[2], T2=y[3], a=y[4], u=y[5])


class Plant:
    """Simulates the rig for one scenario; stateless apart from constants (state is passed in)."""

    def __init__(self, scenario: Scenario) -> None:
        self.s = scenario
        self.model = FullModel(scenario)
        self.K = self.model.K
        self.P = self.model.P
        c = scenario.control
        self.dt = c.step
        self.n_sub = c.substeps
        self.h = c.step / c.substeps
        self.impact_step = impact_step(scenario)
        self.impact_time = impact_time(scenario)
        act = scenario.valve.actuator
        self.dead_steps = act.dead_time / c.step
        self.lo, self.hi = scenario.valve.area_min, scenario.valve.area_max
        self.advance_constants = np.array([self.dt, self.impact_time, self.h, self.lo, self.hi, float(self.n_sub)])
        """`_kernel.advance_k`'s `C` (layout `_kernel.A_*`)."""
        sp = scenario.sensors
        self.sensor_params: tuple[SensorParams, ...] = (
            sp.pressure, sp.pressure, sp.temperature, sp.temperature, sp.acceleration, sp.displacement,
        )
        self.lag_alpha = tuple(
            1.0 - math.exp(-c.step / p.lag) if p.lag > 0.0 else 1.0 for p in self.sensor_params
        )
        self.max_latency = max(p.latency for p in self.sensor_params)
        self.noisy = any(p.noise > 0.0 for p in self.sensor_params)
        self.dropping = any(p.dropout > 0.0 for p in self.sensor_params)
        self.ideal = all(p.enabled and p.noise == 0.0 and p.bias == 0.0 and not p.bits and p.lag <= 0.0
                         and p.latency == 0 and p.dropout == 0.0 for p in self.sensor_params)
        """Every channel reports the truth as it is: `_measure` is skipped (it would return the values)."""

    def warm_up(self) -> float:
        """Take a step at rest, the impact step's truth and a moving step now and discard them; the wall seconds
        it took.

        Each compiled kernel function is built (or loaded from numba's cache) on its first call: measured
        0.12 s from the cache, seconds cold. A node calls this before a run so that the cost does not land
        on the impact or the first steps after it, where in realtime mode it would stall the plant (the
        impact step's truth alone, `forces_k`, took 5 ms when left out)."""
        t = time.perf_counter()
        rng = np.random.default_rng(0)
        rest, cmd = self.initial(rng).state, ValveCommand.constant(self.lo)
        self.step(rest, cmd, rng)
        st = self._apply_impact(rest)
        self._finish(st, rng)
        self.step(st, cmd, rng)
        return time.perf_counter() - t

    # ------------------------------------------------------------------ initial state
    def initial(self, rng: np.random.Generator, area: float | None = None) -> StepResult:
        """The rig at rest at t = 0 (valve at `area`, default its minimum) and its first sample."""
        x = tuple(self.model.initial_state().tolist())
        a0 = self.lo if area is None else min(max(area, self.lo), self.hi)
        truth_vals = self._truth_values(0.0, x, self.s.impact.mass, a0, impacted=False)
        lag = truth_vals
        buf = tuple(truth_vals for _ in range(self.max_latency + 1))
        hist = ((-(10**9), ValveCommand.constant(a0)),) if self.dead_steps > 0.0 else ()
        state = PlantState(0.0, 0, x, self.s.impact.mass, a0, False, False, False, hist, SensorState(lag, buf))
        if self.impact_step == 0:
            state = self._apply_impact(state)
        return self._finish(state, rng)

    def _impact_state(self, x: tuple[float, ...]) -> tuple[float, ...]:
        """`x` with the object's velocity set to the impact velocity."""
        y = list(x)
        y[X_V] = self.s.impact.velocity
        return tuple(y)

    def _apply_impact(self, st: PlantState) -> PlantState:
        return replace(st, x=self._impact_state(st.x), impacted=True)

    # ------------------------------------------------------------------ stepping
    def step(self, st: PlantState, command: ValveCommand, rng: np.random.Generator) -> StepResult:
        """Advance one control step from `st` under `command` (clipped to the valve limits).

        At rest (before the impact) nothing moves and the valve settles at its commanded opening.
        """
        if st.impacted:
            stepper = Stepper(self, st, rng)
            stepper.advance(command)
            return stepper.result()
        if not isinstance(command, ValveCommand):
            raise CommandError(f"`command` must be a ValveCommand, got {type(command).__name__}")
        k = st.step
        history = st.history
        if self.dead_steps > 0.0:
            history = (*history[-(int(math.ceil(self.dead_steps)) + 2):], (k, command))
        targets = self._targets(k, history, command)
        impacted = k + 1 >= self.impact_step
        x = st.x
        if impacted:
            x = self._impact_state(x)
        return self._finish(_state(t=(k + 1) * self.dt, step=k + 1, x=x, mass=st.mass, area=float(targets[-1]),
                                   impacted=impacted, second_done=st.second_done, bottomed=st.bottomed,
                                   history=history, sensor=st.sensor), rng)

    def _targets(self, k: int, history: tuple[tuple[int, ValveCommand], ...], cmd: ValveCommand) -> np.ndarray:
        """The commanded area at every half sub-step of step `k` (dead time and limits applied)."""
        n = 2 * self.n_sub + 1
        if self.dead_steps <= 0.0:
            targets = np.empty(n)
            self.K.targets_k(k, self.dt, self.h, self.n_sub, self.lo, self.hi, np.array(cmd.profile), targets)
            return targets
        t0, half = k * self.dt, 0.5 * self.h
        return np.array([self._target(t0 + j * half, history) for j in range(n)])

    def _target(self, t: float, history: tuple[tuple[int, ValveCommand], ...]) -> float:
        """Commanded area at time `t` after the actuator's dead time."""
        td = t / self.dt - self.dead_steps
        k = math.floor(td)
        for k_step, c in reversed(history):
            if k_step <= k:
                return min(max(c.at(td - k_step), self.lo), self.hi)
        return min(max(history[0][1].at(0.0), self.lo), self.hi)

    def run_open_loop(self, schedule: np.ndarray) -> tuple[np.ndarray, bool]:
        """Whole open-loop stroke in one kernel call: `schedule[k]` is the area commanded over the k-th
        step after the impact (e.g. a passive valve). Returns rows (u, v, a, p1, p2, T1, T2, Av, F_abs,
        F_ext) at the end of every step, and whether an end stop was touched. Ideal sensors, no dead
        time; the same arithmetic as stepping with `step` (tested)."""
        if self.dead_steps > 0.0:
            raise ValueError("`run_open_loop` needs valve.actuator.dead_time = 0")
        sched = np.clip(np.asarray(schedule, dtype=float), self.lo, self.hi)
        x = self.model.initial_state()
        x[X_V] = self.s.impact.velocity
        out = np.empty((sched.size, 10))
        hit = self.K.run_schedule_k(x, float(sched[0]) if sched.size else self.lo, sched, self.n_sub, self.h,
                                    self.s.impact.mass, 0.0, self.dt, self.P, self.model.custom, out)
        return out, bool(hit)

    # ------------------------------------------------------------------ sensors and truth
    def _truth_values(self, t: float, x: tuple[float, ...], mass: float, area: float,
                      impacted: bool) -> tuple[float, ...]:
        if not impacted:
            p1, p2 = self.model.pressures(x)
            return (p1, p2, x[X_T1], x[X_T2], 0.0, x[X_U])
        fr = self.model.forces(t - self.impact_time, x, area, mass, self._leak(t))
        return (fr.p1, fr.p2, x[X_T1], x[X_T2], fr.a, x[X_U])

    def _leak(self, t: float) -> bool:
        lk = self.s.leakage
        return (lk.area_between > 0.0 or lk.area_atmosphere > 0.0) and t - self.impact_time >= lk.time

    def truth(self, st: PlantState) -> Truth:
        """The true state of `st` (`step` builds it from the kernel's output on the same arithmetic)."""
        x = st.x
        if st.impacted:
            fr = self.model.forces(st.t - self.impact_time, x, st.area, st.mass, self._leak(st.t))
        else:
            p1, p2 = self.model.pressures(x)
            fr = Forces(p2 * self.model.A2 - p1 * self.model.A1, 0.0, 0.0, 0.0, p1, p2, 0.0)
        return _truth(
            t=st.t, step=st.step, u=x[X_U], v=x[X_V], a=fr.a, p1=fr.p1, p2=fr.p2, T1=x[X_T1], T2=x[X_T2],
            m1=x[X_M1], m2=x[X_M2], area=st.area, F_pneu=fr.F_pneu, F_dist=fr.F_dist, F_ext=fr.F_ext,
            F_stop=fr.F_stop, mass=st.mass, energy=self.model.energy(x, st.mass), impacted=st.impacted,
            bottomed=st.bottomed, x=x,
        )

    def _finish(self, st: PlantState, rng: np.random.Generator) -> StepResult:
        """`st` (carrying the previous step's sensor state) with its sensors updated; its truth and sample."""
        truth = self.truth(st)
        vals: tuple[float, ...] = (truth.p1, truth.p2, truth.T1, truth.T2, truth.a, truth.u)
        if self.ideal:
            sensor, measured = _sensor_state(lag=vals, buffer=(vals,)), vals
        else:
            sensor, measured = self._measure(st.sensor, vals, rng)
        st = _state(t=st.t, step=st.step, x=st.x, mass=st.mass, area=st.area, impacted=st.impacted,
                    second_done=st.second_done, bottomed=st.bottomed, history=st.history, sensor=sensor)
        return _result(state=st, sample=_sample(st.t, st.step, measured), truth=truth)

    def _measure(self, ss: SensorState, vals: tuple[float, ...],
                 rng: np.random.Generator) -> tuple[SensorState, tuple[float, ...]]:
        """Lag -> latency buffer; then noise, bias, quantisation and dropout on the delayed value."""
        lag = tuple(v if al == 1.0 else y + al * (v - y) for y, v, al in zip(ss.lag, vals, self.lag_alpha, strict=True))
        buf = (*ss.buffer[1:], lag) if self.max_latency > 0 else (lag,)
        noise = rng.standard_normal(6) if self.noisy else None
        drop = rng.random(6) if self.dropping else None
        out = []
        n_buf = len(buf)
        for i, p in enumerate(self.sensor_params):
            if not p.enabled:
                out.append(math.nan)
                continue
            y = buf[n_buf - 1 - p.latency][i]
            if noise is not None and p.noise > 0.0:
                y += p.noise * float(noise[i])
            y += p.bias
            if p.bits:
                lsb = (p.range_max - p.range_min) / (2**p.bits - 1)
                y = p.range_min + round((min(max(y, p.range_min), p.range_max) - p.range_min) / lsb) * lsb
            if drop is not None and drop[i] < p.dropout:
                y = math.nan
            out.append(y)
        return SensorState(lag, buf), tuple(out)


class Stepper:
    """`Plant.step` after the impact on one mutable state: the in-process loop's way (no per-step state, truth
    or result objects). `advance` takes step `k`'s command and returns `advance_k`'s output (the truth row at
    the step's end); `measured` is that instant's sensor values; `result` builds the `StepResult` of now."""

    def __init__(self, plant: Plant, st: PlantState, rng: np.random.Generator) -> None:
        if not st.impacted:
            raise ValueError("Stepper starts after the impact")
        self.plant, self.rng = plant, rng
        self.k, self.x = st.step, np.array(st.x)
        self.second = plant.s.impact.second is not None
        self.st = np.array([st.area, st.mass, 1.0 if self.second and not st.second_done else 0.0])
        """Valve area, mass, second impact pending: `_kernel.advance_k`'s `st`, advanced in place."""
        self.prof1 = np.empty(1)
        self.targets = np.empty(2 * plant.n_sub + 1)
        """`advance_k`'s work buffer for the step's commanded areas (without dead time)."""
        self.buf = np.empty(_kernel.N_ADVANCE)
        """`advance_k`'s output: the truth row at the end of the step (`out`, as a list)."""
        self.bottomed, self.history, self.sensor = st.bottomed, st.history, st.sensor
        self.out: list[float] = []
        self.measured: tuple[float, ...] = ()

    def advance(self, command: ValveCommand) -> list[float]:
        """Step `k` under `command` (already within the valve's range: `Plant.step` takes it as given)."""
        if not isinstance(command, ValveCommand):
            raise CommandError(f"`command` must be a ValveCommand, got {type(command).__name__}")
        p, k = self.plant, self.k
        if p.dead_steps > 0.0:
            self.history = (*self.history[-(int(math.ceil(p.dead_steps)) + 2):], (k, command))
            prof, targets = _NO_PROFILE, p._targets(k, self.history, command)
        else:
            c = command.profile
            if len(c) == 1:
                prof = self.prof1
                prof[0] = c[0]
            else:
                prof = np.array(c)
            targets = self.targets
        buf = self.buf
        p.K.advance_k(k, self.x, self.st, prof, targets, p.advance_constants, p.P, p.model.custom, buf)
        out = buf.tolist()
        self.out, self.k = out, k + 1
        if out[18] > 0.0:
            self.bottomed = True
        vals = _sensed(out)
        if p.ideal:
            self.measured = vals
        else:
            self.sensor, self.measured = p._measure(self.sensor, vals, self.rng)
        return out

    def result(self) -> StepResult:
        """The state, sample and truth after the last `advance` (what `Plant.step` returns)."""
        out, k = self.out, self.k
        x = tuple(self.x.tolist())
        truth = _truth(t=out[0], step=k, u=out[1], v=out[2], a=out[3], p1=out[4], p2=out[5], T1=out[6], T2=out[7],
                       m1=out[8], m2=out[9], area=out[10], F_pneu=out[11], F_dist=out[12], F_ext=out[13],
                       F_stop=out[15], mass=out[16], energy=self.plant.model.energy(x, out[16]), impacted=True,
                       bottomed=self.bottomed, x=x)
        y = self.measured
        sensor = _sensor_state(lag=y, buffer=(y,)) if self.plant.ideal else self.sensor
        st = _state(t=out[0], step=k, x=x, mass=out[16], area=out[10], impacted=True,
                    second_done=self.second and not out[17] > 0.0, bottomed=self.bottomed, history=self.history,
                    sensor=sensor)
        return _result(state=st, sample=_sample(out[0], k, y), truth=truth)
