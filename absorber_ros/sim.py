"""The in-process closed loop: plant ⇄ controller step by step, deterministic for a given seed.

The controller sees only the sensor samples. The ROS 2 nodes run the same `ImpactRun` (impact_run.py)
with the same controllers, one step per message exchange, and score the run with the same `summarize`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .control import Controller, make_controller
from .impact_run import metrics_context, run_closed_loop, summarize
from .oracle import OracleResult, feasible_optimum
from .params import Scenario
from .passive_run import run_passive
from .physics.plant import StepResult
from .summary import RunSummary
from .trace import CONTROL_COLUMNS, SAMPLE_COLUMNS, TRUTH_COLUMNS, Trace


@dataclass
class RunResult:
    """Summary, trace and oracle of one run; `metrics` is the summary as the flat JSON dict."""

    summary: RunSummary
    trace: Trace
    oracle: OracleResult
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def metrics(self) -> dict[str, Any]:
        return self.summary.to_dict()


def run_loop(s: Scenario, controller: Controller, timed: bool = True) -> tuple[Trace, StepResult]:
    """Run one impact: rest, impact, stroke, stop, then `post_stop` more; deterministic per seed."""
    controller.reset()
    run = run_closed_loop(s, controller.step, timed)
    assert run.res is not None
    return run.trace(), run.res


def simulate(s: Scenario, controller: str | Controller = "passive") -> RunResult:
    """One closed-loop impact in-process; returns the summary and the trace. A passive valve under ideal
    sensors takes the whole-run kernel where that is the same run (`passive_run.run_passive`)."""
    ctrl = make_controller(controller, s) if isinstance(controller, str) else controller
    ctrl.reset()
    run = run_passive(s, ctrl) or run_closed_loop(s, ctrl.step, controller=ctrl)
    oracle = feasible_optimum(s)
    trace, summary = run.finish(ctrl.name, oracle)
    return RunResult(summary, trace, oracle)


__all__ = ["CONTROL_COLUMNS", "SAMPLE_COLUMNS", "TRUTH_COLUMNS", "RunResult", "Trace", "metrics_context",
           "run_loop", "simulate", "summarize"]
