"""One impact run, ROS-free: start, step, stop rule, finish, abort (not a ROS 2 lifecycle: that is the nodes').

`ImpactRun` is driven by the in-process loop (`absorber_ros.sim`) and by plant_node alike, so both
paths step the same plant, stop by the same rule and score with the same `summarize`. The trace is
kept packed as C doubles (0.22 kB per step), so a long run's memory stays flat; the controller's
signals may be filed after the step that produced them (over ROS they arrive on their own topic).
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from . import __version__
from .control import STAGES, StepCommand
from .metrics import STOP_VELOCITY_FRACTION, MetricsContext, compute_metrics, koc_acceleration
from .oracle import OracleResult, feasible_optimum
from .params import Scenario
from .physics._kernel import ROW, stop_rule_k
from .physics.plant import Plant, SensorSample, Stepper, StepResult, Truth, ValveCommand
from .summary import Faults, RunInfo, RunSummary, Stats, Timing
from .trace import CONTROL_COLUMNS, ROW_COLUMNS, TRUTH_COLUMNS, Trace

CLAMP_TOLERANCE = 1e-9
"""A command counts as clamped when it leaves [area_min, area_max] by more than this share of the span."""


_STAGE_INDEX: dict[str, float] = {stage: float(i) for i, stage in enumerate(STAGES)}


def stage_index(stage: str) -> float:
    """The stage's index in `STAGES` as the trace stores it; NaN for none (a held or safe command)."""
    return _STAGE_INDEX.get(stage, math.nan)


_AT = ROW.offsets
A_OPT, DF, A_PRED, STAGE, US = (_AT[c] for c in ("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage", "compute_us"))
"""The controller's signals in a trace row (`trace.ROW_COLUMNS`, whose record `physics._kernel.ROW` names them):
what `TraceStore.annotate` files after the step."""


class TraceStore:
    """Per-step rows, packed as C doubles in one growing buffer; `build` turns them into a `Trace`. A row's columns
    are `trace.ROW_COLUMNS` (truth, sample, then `CONTROL_COLUMNS`), the layout the compiled spans write too
    (`physics._kernel.row_k`)."""

    N_TRUTH = len(TRUTH_COLUMNS)
    NCOL = len(ROW_COLUMNS)
    C0 = _AT[CONTROL_COLUMNS[0]]
    _NAN_CONTROL = (math.nan,) * (NCOL - C0)

    def __init__(self) -> None:
        self.rows = array("d")
        self.n = 0

    @staticmethod
    def truth_row(tr: Truth) -> tuple[float, ...]:
        """The truth's columns of a row (`TRUTH_COLUMNS`)."""
        return (tr.t, tr.u, tr.v, tr.a, tr.p1, tr.p2, tr.T1, tr.T2, tr.m1, tr.m2, tr.area, tr.F_pneu, tr.F_dist,
                tr.F_ext, tr.F_abs)

    @staticmethod
    def sample_row(sa: SensorSample) -> tuple[float, ...]:
        """The sample's columns of a row (`SAMPLE_COLUMNS`)."""
        return (sa.p1, sa.p2, sa.T1, sa.T2, sa.a, sa.u)

    def add(self, truth: Truth, sample: SensorSample, command: ValveCommand | None) -> int:
        """File one step's truth, sample and applied command; returns its row index."""
        self.rows.extend(self.truth_row(truth))
        self.rows.extend(self.sample_row(sample))
        if command is None:
            self.rows.extend(self._NAN_CONTROL)
        else:
            nan = math.nan
            self.rows.extend((nan, nan, nan, nan, command.profile[0], command.profile[-1], nan))
        self.n += 1
        return self.n - 1

    def annotate(self, k: int, a_opt: float, dF: float, a_pred: float, stage: float, compute_us: float) -> None:
        """The controller's signals for row `k` (a_opt, dF, a_pred, stage index, compute time in µs)."""
        if not 0 <= k < self.n:
            return
        i = k * self.NCOL
        rows = self.rows
        rows[i + A_OPT], rows[i + DF], rows[i + A_PRED], rows[i + STAGE], rows[i + US] = (a_opt, dF, a_pred, stage,
                                                                                         compute_us)

    def row(self, k: int) -> np.ndarray:
        """Row `k` as filed (columns in `ROW_COLUMNS` order)."""
        return np.array(self.rows[k * self.NCOL:(k + 1) * self.NCOL])

    def annotated(self, k: int) -> bool:
        return 0 <= k < self.n and not math.isnan(self.rows[k * self.NCOL + US])

    def drop_last(self) -> None:
        """Forget the last row (a closing row filed only to build a trace so far)."""
        if self.n:
            self.n -= 1
            del self.rows[self.n * self.NCOL:]

    def build(self, impact_time: float, dt: float, bottomed: bool, stroke: float, consume: bool = False) -> Trace:
        """The `Trace` of the rows so far: one column-major copy; with `consume` the buffer is freed once
        copied (the run is over), so the peak is one trace, not two."""
        n = self.n
        arr = np.frombuffer(self.rows, dtype=np.float64, count=n * self.NCOL).reshape(n, self.NCOL).T.copy()
        if consume:
            self.rows, self.n = array("d"), 0
        return trace_of(arr, impact_time, dt, bottomed, stroke)


def trace_of(columns: np.ndarray, impact_time: float, dt: float, bottomed: bool, stroke: float) -> Trace:
    """The `Trace` whose columns are the rows of `columns` (`TraceStore.NCOL` x steps, in `ROW_COLUMNS` order:
    views, no copy), with the KOC deceleration (Eq. 30) after the impact."""
    cols = {name: columns[i] for i, name in enumerate(ROW_COLUMNS)}
    koc = koc_acceleration(cols["u"], cols["v"], stroke)
    koc[cols["t"] < impact_time] = np.nan
    cols["a_opt"] = koc
    return Trace(cols, impact_time, dt, bottomed)


class StopRule(NamedTuple):
    """Stop `post_stop` after v <= 0.5 % of v0 following the impact, or at `duration_max` (metrics.md): the numbers of
    `physics._kernel.stop_rule_k`, its `rule` (a tuple in its order), which applies them."""

    impact_time: float
    v_stop: float
    n_post: int
    n_max: int

    def after(self, k: int, t: float, v: float, stop_at: int) -> tuple[int, bool]:
        """Step `k` ended at time `t` with velocity `v`: the step the stop was first seen at (-1: not yet) and
        whether the run ends with it (`stop_rule_k`'s plain-Python copy: no dispatch; the compiled spans call the
        compiled one)."""
        return stop_rule_k(k, t, v, stop_at, self)  # type: ignore[no-any-return]

    @classmethod
    def of(cls, s: Scenario, plant: Plant) -> StopRule:
        return cls(plant.impact_time, STOP_VELOCITY_FRACTION * s.impact.velocity,
                   int(round(s.control.post_stop / s.control.step)),
                   plant.impact_step + int(math.ceil(s.control.duration_max / s.control.step)))


def metrics_context(s: Scenario, oracle: OracleResult | None = None) -> MetricsContext:
    return MetricsContext(s.rig.stroke, s.impact.mass, s.impact.velocity, s.valve.area_min, s.valve.area_max,
                          oracle if oracle is not None else feasible_optimum(s), s.rig.stop_high)


def summarize(s: Scenario, trace: Trace, controller: str, oracle: OracleResult | None = None,
              timing: Timing | None = None, faults: Faults | None = None, aborted: str | None = None) -> RunSummary:
    """The run's summary: metrics.md's numbers plus what was run (and, over ROS, how it was timed)."""
    ctx = metrics_context(s, oracle)
    c = trace.columns
    m = compute_metrics(ctx, trace.t_rel, c["u"], c["v"], c["a"], c["F_abs"], c["F_ext"], c["Av"], trace.bottomed)
    us = c["compute_us"]
    info = RunInfo(scenario=s.name, controller=controller, seed=s.control.seed, steps=int(c["t"].size),
                   version=__version__, controller_step_us=Stats.of(us[np.isfinite(us) & (trace.t_rel >= 0.0)]),
                   complete=aborted is None, aborted=aborted)
    return RunSummary(m, info, timing, faults or Faults())


class ImpactRun:
    """One impact: `start`, then `step` until `done`, then `finish` (or `abort`); deterministic per seed."""

    def __init__(self, s: Scenario, plant: Plant | None = None) -> None:
        self.s = s
        self.plant = plant if plant is not None else Plant(s)
        self.rule = StopRule.of(s, self.plant)
        self.lo, self.hi = s.valve.area_min, s.valve.area_max
        self._tol = CLAMP_TOLERANCE * (self.hi - self.lo)
        self.store = TraceStore()
        self.res: StepResult | None = None
        self.k = 0
        self.stop_at = -1
        """The step the stop was first seen at (`StopRule.after`), -1 until then."""
        self.done = False
        self.clamped = 0

    def start(self, initial_area: float | None = None) -> StepResult:
        """Rest state and sample 0, the generator seeded from the scenario."""
        self.rng = np.random.default_rng(self.s.control.seed)
        self.res = self.plant.initial(self.rng) if initial_area is None else self.plant.initial(self.rng, initial_area)
        return self.res

    def step(self, command: ValveCommand) -> StepResult:
        """Apply `command` (clamped to the valve's range, counted) over step k; file the row; advance."""
        res = self.res
        if res is None or self.done:
            raise RuntimeError("ImpactRun.step before start or after the stop")
        k = self.k
        self.store.add(res.truth, res.sample, command)
        prof = command.profile
        if min(prof) < self.lo - self._tol or max(prof) > self.hi + self._tol:
            self.clamped += 1
        nxt = self.plant.step(res.state, command.clipped(self.lo, self.hi), self.rng)
        self.stop_at, self.done = self.rule.after(k, nxt.truth.t, nxt.truth.v, self.stop_at)
        self.res = nxt
        self.k = k + 1
        return nxt

    def annotate(self, k: int, out: StepCommand, compute_us: float) -> None:
        self.store.annotate(k, out.a_opt, out.dF, out.a_pred, stage_index(out.stage), compute_us)

    def drive(self, controller_step: Callable[[SensorSample], StepCommand], timed: bool = True,
              controller: object | None = None) -> None:
        """Run to the stop rule in-process, the controller answering every sample as received over ROS 2
        (`topics.as_received`); `timed`: file each call's wall time, else the controller's own `compute_s`.

        The same steps as `step` + `annotate` per sample (tested bit for bit); after the impact on the plant's
        `Stepper`, filing whole rows, without the per-step state, truth and result objects. `controller`: the
        object whose `step` `controller_step` is; where it offers spans (`IPCController.span_ready`) and the
        plant allows them (`spans_allowed`), the steps it would take in one kernel call each run in one kernel
        call together (`control._kernel.ipc_span_k`), their controller time read in it."""
        from .topics import ZERO_CELSIUS, as_received, received

        res = self.res
        if res is None or self.done:
            raise RuntimeError("ImpactRun.drive before start or after the stop")
        clock = time.perf_counter_ns
        while not self.done and not res.state.impacted:
            t0 = clock()
            out = controller_step(as_received(res.sample))
            us = (clock() - t0) * 1e-3 if timed else out.compute_s * 1e6
            k = self.k
            res = self.step(out.command)
            self.annotate(k, out, us)
        if self.done:
            return
        row: Sequence[float] = TraceStore.truth_row(res.truth)
        m = TraceStore.sample_row(res.sample)
        t, k = res.sample.t, self.k
        stepper = Stepper(self.plant, res.state, self.rng)
        rows, extend = self.store.rows, self.store.rows.extend
        lo, hi, lo_t, hi_t = self.lo, self.hi, self.lo - self._tol, self.hi + self._tol
        rule, stop_rule = self.rule, stop_rule_k
        stop_at, clamped, n = self.stop_at, self.clamped, self.store.n
        stages = _STAGE_INDEX
        nan, n_truth = math.nan, TraceStore.N_TRUTH
        span = controller if controller is not None and self.spans_allowed(controller) else None
        if span is not None:
            from .control import _kernel as ck
            from .control.strategies import FAST_STAGES

            plant = self.plant
            L = np.empty(ck.L_SIZE)
            block = np.empty((rule.n_max - k + 1, TraceStore.NCOL))
            tail: tuple | None = None
        try:
            while True:
                if span is not None and span.span_ready(k):  # type: ignore[attr-defined]
                    if tail is None:  # the controller's buffers exist from its first one-call step on
                        D = ck.LOOP.new(False, lo=lo, hi=hi, lot=lo_t, hit=hi_t, impact=rule.impact_time,
                                        vstop=rule.v_stop, npost=rule.n_post, nmax=rule.n_max, zero=ZERO_CELSIUS)
                        codes = np.array([stages.get(name, nan) for name in FAST_STAGES])
                        span_k = span.model.K.ipc_span_k  # type: ignore[attr-defined]
                        on_plant = (stepper.x, stepper.st, stepper.targets, plant.advance_constants, plant.P,
                                    stepper.buf)
                        tail = (D, L, block, codes, on_plant, *span.span_buffers())  # type: ignore[attr-defined]
                    L[ck.L_K], L[ck.L_T] = k, t
                    L[ck.L_M:ck.L_M + 6] = m
                    L[ck.L_ROW:ck.L_ROW + n_truth] = row[:n_truth]
                    L[ck.L_STOPAT] = stop_at
                    L[ck.L_CLAMPED], L[ck.L_N], L[ck.L_DONE], L[ck.L_BOTTOMED] = clamped, 0.0, 0.0, 0.0
                    span_k(span.span_args(L), *tail)  # type: ignore[attr-defined]
                    got = int(L[ck.L_N])
                    if got:
                        rows.frombytes(block[:got].tobytes())
                        n += got
                        k_next = int(L[ck.L_K])
                        span.span_done(L, k_next - 1)  # type: ignore[attr-defined]
                        row = stepper.out = stepper.buf.tolist()
                        m = stepper.measured = tuple(L[ck.L_M:ck.L_M + 6].tolist())
                        stepper.k, t = k_next, row[0]
                        stepper.bottomed = stepper.bottomed or bool(L[ck.L_BOTTOMED] > 0.0)
                        stop_at = int(L[ck.L_STOPAT])
                        clamped = int(L[ck.L_CLAMPED])
                        if L[ck.L_DONE] > 0.0:
                            break
                        k = k_next
                t0 = clock()
                out = controller_step(received(t, k, *m))
                us = (clock() - t0) * 1e-3 if timed else out.compute_s * 1e6
                cmd = out.command
                prof = cmd.profile
                extend(row[:n_truth])
                extend(m)
                extend((out.a_opt, out.dF, out.a_pred, stages.get(out.stage, nan), prof[0], prof[-1], us))
                n += 1
                if min(prof) < lo_t or max(prof) > hi_t:
                    clamped += 1
                row = stepper.advance(cmd.clipped(lo, hi))
                m = stepper.measured
                t = row[0]
                stop_at, end = stop_rule(k, t, row[2], stop_at, rule)
                if end:
                    break
                k += 1
            self.done = True
        finally:  # a controller that raised leaves the run as `step` would: its rows so far, its state now
            self.store.n, self.stop_at, self.clamped = n, stop_at, clamped
            if stepper.out:
                self.k, self.res = stepper.k, stepper.result()
        assert len(rows) == n * TraceStore.NCOL

    def spans_allowed(self, controller: object) -> bool:
        """Whether the plant's steps may run inside a controller's span (`drive`): the controller offers them,
        and the plant is the compiled kernel's with ideal sensors, no dead time and no user force law."""
        from .physics import kernel as pk

        p = self.plant
        return (hasattr(controller, "span_ready") and p.K is pk.compiled() and p.model.custom is None and p.ideal
                and p.dead_steps <= 0.0)

    def trace(self, final: bool = False) -> Trace:
        """The trace so far, closed by the current state (its truth, no command); `final` hands the rows over
        (the store is emptied: what `finish` does)."""
        res = self.res
        if res is None:
            raise RuntimeError("ImpactRun.trace before start")
        store = self.store
        store.add(res.truth, res.sample, None)
        try:
            return store.build(self.rule.impact_time, self.s.control.step, res.state.bottomed, self.s.rig.stroke,
                               consume=final)
        finally:
            if not final:
                store.drop_last()

    def finish(self, controller: str, oracle: OracleResult | None = None, timing: Timing | None = None,
               faults: Faults | None = None, aborted: str | None = None) -> tuple[Trace, RunSummary]:
        """Trace and summary; `aborted` (the reason) marks a run that did not reach its stop rule."""
        trace = self.trace(final=True)
        f = faults if faults is not None else Faults(clamped_commands=self.clamped)
        return trace, summarize(self.s, trace, controller, oracle, timing, f, aborted)


def run_closed_loop(s: Scenario, controller_step: Callable[[SensorSample], StepCommand],
                    timed: bool = True, controller: object | None = None) -> ImpactRun:
    """The in-process loop: the controller sees each sample through the ROS boundary's unit round trip
    (`controller`: the object `controller_step` belongs to, for `ImpactRun.drive`'s spans)."""
    run = ImpactRun(s)
    run.start()
    run.drive(controller_step, timed, controller)
    return run
