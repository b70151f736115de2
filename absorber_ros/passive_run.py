"""The passive baseline's run in one kernel call, where that is the stepped loop's run bit for bit.

A constant valve area under ideal sensors is a run that no sample steers: `run_passive` steps the
plant up to the impact as `run_closed_loop` does, then integrates the rest of the run in compiled
spans (`whole_run`: `_kernel.run_passive_span_k`, the same `step_k`/`forces_k` arithmetic and the closed
loop's stop rule) and files its rows as the loop would. Whole runs are kept per exact kernel input,
so passive tuning's last admissible verdict is the scored run of the tuned area.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from types import ModuleType
from typing import Any

import numpy as np

from .control import Controller, PassiveController
from .impact_run import StopRule, TraceStore, stage_index, summarize, trace_of
from .oracle import OracleResult
from .params import Scenario
from .physics import _kernel
from .physics.model import X_V
from .physics.plant import SENSOR_CHANNELS, Plant, impact_time
from .summary import Faults, RunSummary
from .topics import as_received
from .trace import Trace

RUN_CACHE = 8
_runs: OrderedDict[Any, np.ndarray] = OrderedDict()

_COL = _kernel.ROW.offsets
"""The trace row's columns by name (`trace.ROW_COLUMNS`)."""
U, V, F_STOP, HIT = (_kernel.PASSIVE_COLUMNS.index(c) for c in ("u", "v", "F_stop", "hit"))
"""Columns of `kernel_run`'s rows."""


def time_invariant(s: Scenario) -> bool:
    """No pulses, second impact, leakage or user force law: nothing in the truth reads the clock, so a
    kernel that counts time from the impact (k dt) integrates what the stepped plant does (k dt - t_impact)."""
    lk = s.leakage
    return (not s.impact.pulses and s.impact.second is None and lk.area_between == 0.0
            and lk.area_atmosphere == 0.0 and not s.disturbance.custom)


SPAN_SUBSTEPS = 2048
"""The most sub-steps one `_kernel.run_passive_span_k` call integrates (32 times as many RK4 steps where they are
refined): a run's time limit (`campaign.worker.deadline`, raised in Python) acts between two calls, which are at
most ~50 ms apart (a run with 10 000 sub-steps a step overran a 2 s limit by 8 s as one call)."""


def run_constants(plant: Plant, command: float, n_max: int, n_post: int, v_stop: float, u_max: float,
                  decide: bool) -> np.ndarray:
    """The record `_kernel.PASSIVE_RUN` of a whole run on `plant` under the constant commanded area `command`: the
    closed loop's length rule (`n_max`, `n_post`, `v_stop`), passive tuning's early verdict (`decide`, `u_max`) and
    the plant's integration (its sub-steps, their length, the object's mass, the step)."""
    return _kernel.PASSIVE_RUN.new(  # type: ignore[no-any-return]
        False, command=command, nmax=n_max, npost=n_post, vstop=v_stop, umax=u_max, decide=1.0 if decide else 0.0,
        nsub=plant.n_sub, h=plant.h, mass=plant.s.impact.mass, dt=plant.dt)


def whole_run(K: ModuleType, x: np.ndarray, area: float, R: np.ndarray, P: np.ndarray, law: Any,
              out: np.ndarray) -> tuple[int, bool]:
    """A whole constant-area run from the impact state `x` (advanced in place, the valve at `area`) into `out`, by
    `run_passive_span_k` span after span, its constants `R` (`run_constants`): the steps it took and whether it
    ended early (`R`'s decide)."""
    st = np.array([area, -1.0])
    r = _kernel.PASSIVE_RUN.fields_of(R)
    n_max = int(r["nmax"])
    span = max(1, SPAN_SUBSTEPS // int(r["nsub"]))
    k = 0
    while True:
        k, status = K.run_passive_span_k(x, st, R, k, min(k + span, n_max), P, law, out)
        if status:
            return int(k), status == 1


def kernel_run(plant: Plant, x: np.ndarray, area: float, command: float,
               decide: bool = False) -> tuple[np.ndarray, bool]:
    """`whole_run` from the impact state `x` (valve at `area`, `command` held) by the closed loop's
    stop rule: its rows (`_kernel.PASSIVE_COLUMNS`) and whether it ended early (`decide`: once passive
    tuning's verdict is "no"). Runs that end by the stop rule are kept per exact input (bit patterns, so
    -0.0 is not 0.0), `RUN_CACHE` of them."""
    s = plant.s
    rule = StopRule.of(s, plant)
    n_max = rule.n_max - plant.impact_step
    floats = np.array([area, command, rule.v_stop, plant.h, s.impact.mass, plant.dt])
    key = (plant.K.__name__, plant.P.tobytes(), x.tobytes(), floats.tobytes(), n_max, rule.n_post, plant.n_sub)
    rows = _runs.pop(key, None)
    if rows is not None:
        _runs[key] = rows
        return rows, False
    out = np.empty((n_max, len(_kernel.PASSIVE_COLUMNS)))
    R = run_constants(plant, command, n_max, rule.n_post, rule.v_stop, s.rig.stroke, decide)
    n, early = whole_run(plant.K, x.copy(), area, R, plant.P, None, out)
    rows = out[:n] if 2 * n > n_max else out[:n].copy()  # a view where it keeps little unused (memory: one copy)
    if not early:
        _runs[key] = rows
        if len(_runs) > RUN_CACHE:
            _runs.popitem(last=False)
    return rows, bool(early)


def forget_kept_runs() -> None:
    """Drop the kept whole runs (a benchmark that times a run twice would otherwise time the lookup)."""
    _runs.clear()


def impact_state(plant: Plant) -> np.ndarray:
    """The state the object hits with (at rest, at the impact velocity), as the plant's step makes it."""
    x = plant.model.initial_state()
    x[X_V] = plant.s.impact.velocity
    return x


class PassiveRun:
    """The rows of one passive run (`run_passive`), column-major as the trace keeps them (`TraceStore.NCOL` rows of
    one array: no second copy); `finish` gives what `ImpactRun.finish` does."""

    def __init__(self, s: Scenario, columns: np.ndarray, bottomed: bool) -> None:
        self.s = s
        self.columns = columns
        self.bottomed = bottomed

    def finish(self, controller: str, oracle: OracleResult | None = None) -> tuple[Trace, RunSummary]:
        """Trace and summary. No controller call is timed (compute_us is NaN), so controller_step_us is
        empty; no command is clamped (`run_passive` takes only commands within the valve's range)."""
        s = self.s
        trace = trace_of(self.columns, impact_time(s), s.control.step, self.bottomed, s.rig.stroke)
        return trace, summarize(s, trace, controller, oracle, None, Faults(clamped_commands=0))


def run_passive(s: Scenario, controller: Controller) -> PassiveRun | None:
    """The run of `controller` on `s` through the whole-run kernel, or None where that is not the stepped
    loop bit for bit: a controller other than `PassiveController`, a clock-reading truth (`time_invariant`),
    actuator dead time, sensors other than ideal, a command outside the valve's range."""
    if type(controller) is not PassiveController or not time_invariant(s):
        return None
    plant = Plant(s)
    if plant.dead_steps > 0.0 or not plant.ideal:
        return None
    store = TraceStore()
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng)
    while True:
        out = controller.step(as_received(res.sample))
        cmd = out.command
        if len(cmd.profile) != 1 or cmd.clipped(plant.lo, plant.hi) is not cmd:
            return None
        k = store.add(res.truth, res.sample, cmd)
        store.annotate(k, out.a_opt, out.dF, out.a_pred, stage_index(out.stage), math.nan)
        if res.state.impacted:
            break
        res = plant.step(res.state, cmd, rng)
    st = res.state
    rows, _ = kernel_run(plant, np.array(st.x), st.area, cmd.profile[0])
    n, pre = rows.shape[0], store.n
    columns = np.full((TraceStore.NCOL, pre + n), math.nan)
    columns[:, :pre] = np.frombuffer(store.rows, dtype=np.float64).reshape(pre, TraceStore.NCOL).T
    block = columns[:, pre:]
    block[_COL["t"]] = (np.arange(n) + (k + 1)) * plant.dt
    for j, name in enumerate(_kernel.PASSIVE_COLUMNS):
        if name in _COL:
            block[_COL[name]] = rows[:, j]
    block[_COL["F_abs"]] = block[_COL["F_pneu"]] + block[_COL["F_dist"]] + rows[:, F_STOP]
    for name in SENSOR_CHANNELS:
        block[_COL["s_" + name]] = block[_COL[name]]
    control = slice(TraceStore.C0, TraceStore.NCOL)
    block[control, :-1] = store.row(k)[control][:, None]
    return PassiveRun(s, columns, st.bottomed or bool(rows[:, HIT].any()))
