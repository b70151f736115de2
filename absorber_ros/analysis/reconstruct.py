"""Rebuild a run from its recording alone: scenario from the ``absorber_run`` record, truth -> `Trace`.

The summary is `sim.summarize` on the reconstructed trace, so `absorber analyze` prints what the
live run printed (same keys, same values: the step index is recovered from the stamp, t = k·dt as
in the plant). Keys only the live run can know (missed deadlines, latencies, published counts) are
taken from the ``absorber_result`` record when the recorder stored them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..metrics import json_clean, koc_acceleration
from ..oracle import OracleResult, feasible_optimum
from ..params import Scenario, scenario_from_dict
from ..physics.plant import impact_time as impact_time_of
from ..recording import ForeignMcapError, McapError, Recording, open_recording
from ..recording.recover import RECOVERED_METADATA
from ..sim import CONTROL_COLUMNS, SAMPLE_COLUMNS, TRUTH_COLUMNS, Trace, summarize
from ..topics import NS, SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS

ZERO_CELSIUS = 273.15
TRUTH = f"{NS}/truth"
SIGNALS = f"{NS}/controller/signals"
COMMAND = f"{NS}/valve/command"
ACTUAL = f"{NS}/valve/actual"
SENSORS = {"s_p1": (f"{NS}/sensors/p1", "fluid_pressure", 0.0), "s_p2": (f"{NS}/sensors/p2", "fluid_pressure", 0.0),
           "s_T1": (f"{NS}/sensors/T1", "temperature", ZERO_CELSIUS),
           "s_T2": (f"{NS}/sensors/T2", "temperature", ZERO_CELSIUS),
           "s_a": (f"{NS}/sensors/acceleration", "accel", 0.0), "s_u": (f"{NS}/sensors/displacement", "position", 0.0)}


@dataclass
class Reconstruction:
    """What a recording says about its run. `summary` is None when the truth stream is missing."""

    recording: Recording
    scenario: Scenario
    controller: str
    trace: Trace | None
    summary: dict[str, Any] | None
    oracle: OracleResult
    missing: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    live_summary: dict[str, Any] | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def partial(self) -> bool:
        return bool(self.missing) or not self.recording.complete

    def recording_info(self) -> dict[str, Any]:
        r = self.recording
        return {"file": r.path, "complete": r.complete, "problem": r.problem, "size_bytes": r.size_bytes,
                "recorded_counts": r.counts(), "missing": list(self.missing), "notes": list(self.notes)}


def oracle_of(run: dict[str, Any], s: Scenario) -> OracleResult:
    """The feasible optimum stored with the run (``absorber_run.oracle``), else computed (~0.2-0.5 s)."""
    d = run.get("oracle")
    if isinstance(d, dict):
        try:
            return OracleResult(**d)
        except TypeError:
            pass  # another version's fields: recompute
    return feasible_optimum(s)




def _stamp(msg: Any) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def _by_step(rec: Recording, topic: str, dt_ns: int, value: Any) -> dict[int, Any]:
    """{step index: value(msg)} for a stamped topic (last message wins for a repeated stamp)."""
    out: dict[int, Any] = {}
    if not rec.messages.get(topic):
        return out
    for _lt, msg in rec.decoded(topic):
        out[int(round(_stamp(msg) / dt_ns))] = value(msg)
    return out


def _named(msg: Any) -> dict[str, float]:
    return dict(zip(msg.name, msg.position.tolist(), strict=False))


def scenario_of(rec: Recording, fallback: Scenario | None = None) -> tuple[Scenario, str, dict[str, Any]]:
    """Scenario, controller name and the whole ``absorber_run`` record; `ForeignMcapError` if absent.

    `fallback` (``absorber analyze --scenario``) is used when the recording stores no scenario.
    """
    if rec.profile != "ros2":
        raise ForeignMcapError(rec.path, f"MCAP profile is {rec.profile!r}, not 'ros2' (library {rec.library!r})")
    run = rec.run_metadata()
    ours = [t for t in rec.topics if t.startswith(NS + "/")]
    if not ours and not rec.complete:
        raise McapError(f"{rec.problem}; no chunk was complete before the damage, so the file holds no "
                        f"messages (a recorder killed within its first {rec.size_bytes} bytes / first chunk)")
    if not ours:
        raise ForeignMcapError(rec.path, f"no {NS}/ topics (found: {', '.join(list(rec.topics)[:6]) or 'none'})")
    if not isinstance(run.get("scenario"), dict):
        if fallback is not None:
            return fallback, str(run.get("controller", "unknown")), run
        what = ("the `absorber_run` record stores no scenario (recorded without --metadata-json?); "
                "pass `--scenario NAME [--set K=V]` to analyse it" if run else
                "no `absorber_run` metadata record; pass `--scenario NAME` if this is an absorber run")
        raise ForeignMcapError(rec.path, what)
    try:
        s = scenario_from_dict(run["scenario"])
    except ScenarioError as exc:
        raise ForeignMcapError(rec.path, f"the stored scenario is invalid here ({exc})") from None
    return s, str(run.get("controller", "unknown")), run


def reconstruct(rec: Recording, fallback: Scenario | None = None) -> Reconstruction:
    """The run of `rec`: trace, summary, and what is missing."""
    s, controller, _run = scenario_of(rec, fallback)
    dt = s.control.step
    dt_ns = int(round(dt * 1e9))
    result = rec.result_metadata()
    live = result.get("summary") if isinstance(result.get("summary"), dict) else None
    missing: list[str] = []
    notes: list[str] = []
    for t in TOPICS:
        if t.name not in rec.topics:
            missing.append(f"topic {t.name} (not recorded)")
        elif not rec.messages[t.name]:
            missing.append(f"topic {t.name} (no messages)")
    published = (result.get("published_counts") or (live or {}).get("published_counts")
                 or result.get("published_counts_seen"))
    if isinstance(published, dict):
        for topic, n in published.items():
            got = len(rec.messages.get(topic, []))
            if n is not None and got < int(n):
                missing.append(f"{int(n) - got} of {int(n)} messages of {topic}")
    recovered = rec.metadata.get(RECOVERED_METADATA)
    if recovered:
        missing.append(f"whatever followed the damage in {recovered.get('source')} (recovered file; "
                       f"{recovered.get('problem')})")
    if not rec.complete:
        notes.append(f"incomplete file: {rec.problem}")
        if not result:
            missing.append("the `absorber_result` record (live summary, counts): written at finish")

    truth = _by_step(rec, TRUTH, dt_ns, _named)
    oracle = oracle_of(_run, s)
    if not truth:
        notes.append("no ground truth: the summary metrics need /absorber/truth; figures use the sensors")
        steps = sorted(set(_by_step(rec, SENSORS["s_p1"][0], dt_ns, lambda m: 0)))
        return Reconstruction(rec, s, controller, None, None, oracle, missing, notes, live,
                              _sensor_only(rec, dt, dt_ns, steps))
    ks = sorted(truth)
    n = len(ks)
    cols: dict[str, np.ndarray] = {"t": np.array([k * dt for k in ks])}
    for c in TRUTH_COLUMNS[1:]:
        cols[c] = np.array([truth[k].get(c, math.nan) for k in ks], dtype=float)
    for c, (topic, fieldname, offset) in SENSORS.items():
        if fieldname == "accel":
            vals = _by_step(rec, topic, dt_ns, lambda m: m.accel.linear.x)
        elif fieldname == "position":
            vals = _by_step(rec, topic, dt_ns, lambda m: m.position[0] if len(m.position) else math.nan)
        else:
            vals = _by_step(rec, topic, dt_ns, lambda m, f=fieldname: getattr(m, f))
        cols[c] = np.array([vals.get(k, math.nan) + offset for k in ks], dtype=float)
    sig = _by_step(rec, SIGNALS, dt_ns, _named)
    for c, key in zip(("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage", "compute_us"),
                      ("a_opt", "dF", "a_pred", "stage", "compute_us"), strict=True):
        cols[c] = np.array([sig.get(k, {}).get(key, math.nan) for k in ks], dtype=float)
    cmd = _by_step(rec, COMMAND, dt_ns, lambda m: (m.points[0].positions[0], m.points[-1].positions[0])
                   if m.points and m.points[0].positions else (math.nan, math.nan))
    cols["cmd_start"] = np.array([cmd.get(k, (math.nan, math.nan))[0] for k in ks], dtype=float)
    cols["cmd_end"] = np.array([cmd.get(k, (math.nan, math.nan))[1] for k in ks], dtype=float)
    assert set(cols) == set(TRUTH_COLUMNS + SAMPLE_COLUMNS + CONTROL_COLUMNS)
    impact_time = impact_time_of(s)
    koc = koc_acceleration(cols["u"], cols["v"], s.rig.stroke)
    koc[cols["t"] < impact_time] = np.nan
    cols["a_opt"] = koc
    bottomed = bool(truth[ks[-1]].get("bottomed", 0.0) > 0.5)
    trace = Trace(cols, impact_time, dt, bottomed)
    gaps = int(ks[-1] - ks[0] + 1 - n)
    if ks[0] != 0 or gaps:
        notes.append(f"truth steps {ks[0]}..{ks[-1]} with {gaps} gaps")
    summary = summarize(s, trace, controller, oracle)
    if live:  # what only the live run can know (deadlines, latency, wall time...): as it reported it
        differs = [k for k, v in summary.items() if k in live and json_clean(v) != json_clean(live[k])]
        if differs:
            notes.append("recomputed from the recording, differs from the live summary: " + ", ".join(differs))
        for k, v in live.items():
            if k not in summary:
                summary[k] = v
        if "controller_step_us" in live and all(math.isnan(x) for x in cols["compute_us"]):
            summary["controller_step_us"] = live["controller_step_us"]
    if isinstance(published, dict) and "published_counts" not in summary:
        summary["published_counts"] = published
    summary.setdefault("recorded_counts", rec.counts())
    return Reconstruction(rec, s, controller, trace, summary, oracle, missing, notes, live)


def _sensor_only(rec: Recording, dt: float, dt_ns: int, ks: list[int]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {"t": np.array([k * dt for k in ks])}
    for c, (topic, fieldname, offset) in SENSORS.items():
        if fieldname in ("fluid_pressure", "temperature"):
            vals = _by_step(rec, topic, dt_ns, lambda m, f=fieldname: getattr(m, f))
            out[c] = np.array([vals.get(k, math.nan) + offset for k in ks], dtype=float)
    act = _by_step(rec, ACTUAL, dt_ns, lambda m: m.position[0] if len(m.position) else math.nan)
    out["Av"] = np.array([act.get(k, math.nan) for k in ks], dtype=float)
    return out


def analyze_file(path: str) -> Reconstruction:
    """`open_recording` + `reconstruct`."""
    return reconstruct(open_recording(path))


__all__ = ["Reconstruction", "analyze_file", "reconstruct", "scenario_of", "SIGNAL_FIELDS", "TRUTH_FIELDS"]
