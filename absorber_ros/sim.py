"""The in-process closed loop: plant ⇄ controller step by step, deterministic for a given seed.

The controller sees only the sensor samples. The ROS 2 nodes run the same `Plant` and the same
controllers, one step per message exchange, and score the run with the same `summarize`.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .control import STAGES, Controller, StepCommand, make_controller
from .metrics import STOP_VELOCITY_FRACTION, MetricsContext, compute_metrics, koc_acceleration
from .oracle import OracleResult, feasible_optimum
from .params import Scenario
from .physics.plant import Plant, SensorSample, StepResult, Truth
from .topics import as_received

TRUTH_COLUMNS = ("t", "u", "v", "a", "p1", "p2", "T1", "T2", "m1", "m2", "Av", "F_pneu", "F_dist", "F_ext",
                 "F_abs")
SAMPLE_COLUMNS = ("s_p1", "s_p2", "s_T1", "s_T2", "s_a", "s_u")
CONTROL_COLUMNS = ("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage", "cmd_start", "cmd_end", "compute_us")


@dataclass
class Trace:
    """Per-step time series of one run (columns as NumPy arrays; ``t`` from the run's start)."""

    columns: dict[str, np.ndarray]
    impact_time: float
    dt: float
    bottomed: bool

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    @property
    def t_rel(self) -> np.ndarray:
        return self.columns["t"] - self.impact_time

    def write_csv(self, path: str | Path) -> None:
        """t (from the impact), u, v, a, p1, p2, T1, T2, Av, F_abs, a_opt, then the rest; SI units."""
        first = ["t", "u", "v", "a", "p1", "p2", "T1", "T2", "Av", "F_abs", "a_opt"]
        cols = first + [c for c in self.columns if c not in first]
        data = dict(self.columns)
        data["t"] = self.t_rel
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for i in range(len(data["t"])):
                w.writerow([f"{data[c][i]:.10g}" for c in cols])


@dataclass
class RunResult:
    """Metrics and trace of one run."""

    metrics: dict[str, Any]
    trace: Trace
    oracle: OracleResult
    info: dict[str, Any] = field(default_factory=dict)


class TraceBuilder:
    """Collects truth, samples and controller outputs step by step into a `Trace`."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def add(self, truth: Truth, sample: SensorSample, out: StepCommand | None, compute_us: float) -> None:
        tr = truth
        ctrl = (
            (out.a_opt, out.dF, out.a_pred, float(STAGES.index(out.stage)) if out.stage in STAGES else -1.0,
             out.command.profile[0], out.command.profile[-1], compute_us)
            if out is not None
            else (math.nan,) * 7
        )
        self.rows.append(
            (tr.t, tr.u, tr.v, tr.a, tr.p1, tr.p2, tr.T1, tr.T2, tr.m1, tr.m2, tr.area, tr.F_pneu, tr.F_dist,
             tr.F_ext, tr.F_abs, sample.p1, sample.p2, sample.T1, sample.T2, sample.a, sample.u, *ctrl)
        )

    def build(self, impact_time: float, dt: float, bottomed: bool, stroke: float) -> Trace:
        arr = np.array(self.rows, dtype=float).reshape(-1, len(TRUTH_COLUMNS) + len(SAMPLE_COLUMNS) + 7)
        names = TRUTH_COLUMNS + SAMPLE_COLUMNS + CONTROL_COLUMNS
        cols = {n: arr[:, i].copy() for i, n in enumerate(names)}
        koc = koc_acceleration(cols["u"], cols["v"], stroke)
        koc[cols["t"] < impact_time] = np.nan
        cols["a_opt"] = koc
        return Trace(cols, impact_time, dt, bottomed)


def metrics_context(s: Scenario, oracle: OracleResult | None = None) -> MetricsContext:
    return MetricsContext(s.rig.stroke, s.impact.mass, s.impact.velocity, s.valve.area_min, s.valve.area_max,
                          oracle if oracle is not None else feasible_optimum(s))


def summarize(s: Scenario, trace: Trace, controller: str, oracle: OracleResult | None = None) -> dict[str, Any]:
    """The run's summary: metrics.md's numbers plus what was run."""
    ctx = metrics_context(s, oracle)
    c = trace.columns
    m = compute_metrics(ctx, trace.t_rel, c["u"], c["v"], c["a"], c["F_abs"], c["F_ext"], c["Av"], trace.bottomed)
    us = c["compute_us"]
    us = us[np.isfinite(us) & (trace.t_rel >= 0.0)]
    m["controller_step_us"] = (
        {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)), "max": float(np.max(us))}
        if us.size else {"median": None, "p99": None, "max": None}
    )
    m["scenario"] = s.name
    m["controller"] = controller
    m["seed"] = s.control.seed
    m["steps"] = int(c["t"].size)
    m["version"] = __version__
    return m


def run_loop(s: Scenario, controller: Controller, timed: bool = True) -> tuple[Trace, StepResult]:
    """Run one impact: rest, impact, stroke, stop, then `post_stop` more; deterministic per seed."""
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    controller.reset()
    res = plant.initial(rng)
    tb = TraceBuilder()
    dt = s.control.step
    t_imp = plant.impact_time
    n_max = plant.impact_step + int(math.ceil(s.control.duration_max / dt))
    n_post = int(round(s.control.post_stop / dt))
    v_stop = STOP_VELOCITY_FRACTION * s.impact.velocity
    stop_at: int | None = None
    clock = time.perf_counter_ns
    for k in range(n_max):
        t0 = clock()
        out = controller.step(as_received(res.sample))  # the ROS boundary's unit round trip
        us = (clock() - t0) * 1e-3 if timed else out.compute_s * 1e6
        tb.add(res.truth, res.sample, out, us)
        res = plant.step(res.state, out.command.clipped(s.valve.area_min, s.valve.area_max), rng)
        tr = res.truth
        if stop_at is None and tr.t > t_imp and tr.v <= v_stop:
            stop_at = k
        if stop_at is not None and k - stop_at >= n_post:
            break
    tb.add(res.truth, res.sample, None, math.nan)
    return tb.build(t_imp, dt, res.state.bottomed, s.rig.stroke), res


def simulate(s: Scenario, controller: str | Controller = "passive") -> RunResult:
    """One closed-loop impact in-process; returns metrics (the summary) and the trace."""
    ctrl = make_controller(controller, s) if isinstance(controller, str) else controller
    trace, _ = run_loop(s, ctrl)
    oracle = feasible_optimum(s)
    metrics = summarize(s, trace, ctrl.name, oracle)
    return RunResult(metrics, trace, oracle)
