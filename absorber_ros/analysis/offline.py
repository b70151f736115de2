"""Offline replay of a recording through a controller (no ROS): a regression tool for controller changes.

The recorded sensor stream -> `SensorSample` (°C -> K at the boundary, as the controller node
does) -> `controller.step`, step by step in the recorded order; its valve commands and predicted
accelerations are compared with the recorded ones. Open loop: the plant does not react to the new
commands, so the comparison is exact only up to the first differing step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..control import STAGES, make_controller
from ..physics.plant import SensorSample
from ..recording import Recording
from .reconstruct import (
    COMMAND,
    SENSORS,
    SIGNALS,
    _by_step,
    _command_ends,
    _named,
    recording_namespace,
    scenario_of,
    sensor_streams,
    topic,
)

COMMAND_TOL = 1e-12
"""Commands closer than this (m²) count as equal."""


@dataclass
class OfflineResult:
    """How controller `controller` differs from the recorded `recorded_controller` on the recorded samples."""

    controller: str
    recorded_controller: str
    steps: int
    compared: int
    command: dict[str, Any]
    a_pred: dict[str, Any]
    stage_mismatches: int
    first_difference: dict[str, Any] | None
    compute_us: dict[str, float]
    series: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def as_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "recorded_controller": self.recorded_controller,
                "steps": self.steps, "compared_steps": self.compared, "command_diff": self.command,
                "a_pred_diff": self.a_pred, "stage_mismatches": self.stage_mismatches,
                "first_difference": self.first_difference, "controller_step_us": self.compute_us}


def _stats(d: np.ndarray, scale: float, unit: str, tol: float) -> dict[str, Any]:
    d = d[np.isfinite(d)]
    if not d.size:
        return {"max_abs": None, "rms": None, "unit": unit, "steps_differing": 0, "compared": 0}
    return {"max_abs": float(np.max(np.abs(d)) * scale), "rms": float(np.sqrt(np.mean(d * d)) * scale),
            "unit": unit, "steps_differing": int(np.count_nonzero(np.abs(d) > tol)), "compared": int(d.size)}


def samples(rec: Recording, dt: float, ns: str | None = None) -> list[SensorSample]:
    """The recorded sensor stream as the controller node saw it, one sample per step (NaN = not recorded)."""
    streams = sensor_streams(rec, int(round(dt * 1e9)), recording_namespace(rec, ns))
    steps = sorted(set().union(*[set(v) for v in streams.values()]))
    return [SensorSample(k * dt, k, *(streams[c].get(k, math.nan) for c in SENSORS)) for k in steps]


def replay_controller(rec: Recording, name: str, namespace: str | None = None) -> OfflineResult:
    """Feed the recorded samples of the rig in `namespace` (default: `recording_namespace`) to controller `name` and
    compare with what was recorded."""
    ns = recording_namespace(rec, namespace)
    s, recorded_name, _ = scenario_of(rec, None, ns)
    dt = s.control.step
    dt_ns = int(round(dt * 1e9))
    ctrl = make_controller(name, s)
    ctrl.reset()
    smp = samples(rec, dt, ns)
    rec_cmd = {k: v[0] for k, v in _by_step(rec, topic(ns, COMMAND), dt_ns, _command_ends).items()}
    rec_sig = _by_step(rec, topic(ns, SIGNALS), dt_ns, _named)
    n = len(smp)
    new_cmd = np.full(n, math.nan)
    new_pred = np.full(n, math.nan)
    old_cmd = np.full(n, math.nan)
    old_pred = np.full(n, math.nan)
    us = np.full(n, math.nan)
    stage_mis = 0
    first: dict[str, Any] | None = None
    for i, sample in enumerate(smp):
        t0 = time.perf_counter_ns()
        out = ctrl.step(sample)
        us[i] = (time.perf_counter_ns() - t0) * 1e-3
        new_cmd[i] = out.command.profile[0]
        new_pred[i] = out.a_pred
        old_cmd[i] = rec_cmd.get(sample.step, math.nan)
        sig = rec_sig.get(sample.step, {})
        old_pred[i] = sig.get("a_pred", math.nan)
        st = sig.get("stage")
        new_stage = STAGES.index(out.stage) if out.stage in STAGES else -1
        stage_differs = st is not None and math.isfinite(st) and int(st) != new_stage
        stage_mis += int(stage_differs)
        cmd_differs = math.isfinite(old_cmd[i]) and abs(new_cmd[i] - old_cmd[i]) > COMMAND_TOL
        if first is None and (cmd_differs or stage_differs):
            first = {"step": sample.step, "t": sample.t, "recorded_command": old_cmd[i], "command": new_cmd[i],
                     "recorded_stage": STAGES[int(st)] if st is not None and 0 <= st < len(STAGES) else None,
                     "stage": out.stage}
    dc = new_cmd - old_cmd
    both = np.isfinite(new_pred) & np.isfinite(old_pred)
    dp = np.where(both, new_pred - old_pred, math.nan)
    cu = us[np.isfinite(us)]
    return OfflineResult(
        name, recorded_name, n, int(np.isfinite(dc).sum()), _stats(dc, 1e6, "mm^2", COMMAND_TOL),
        _stats(dp, 1.0, "m/s^2", 1e-9), stage_mis, first,
        {"median": float(np.median(cu)), "p99": float(np.percentile(cu, 99)), "max": float(cu.max())} if cu.size
        else {},
        {"t": np.array([x.t for x in smp]), "command": new_cmd, "recorded_command": old_cmd, "a_pred": new_pred,
         "recorded_a_pred": old_pred})
