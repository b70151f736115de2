"""Rebuild a run from its recording alone: scenario from the ``absorber_run`` record, truth -> `Trace`.

The summary is `sim.summarize` on the reconstructed trace, so `absorber analyze` prints what the
live run printed (same keys, same values: the step index is recovered from the stamp, t = k·dt as
in the plant). Keys only the live run can know (missed deadlines, latencies, published counts) are
taken from the ``absorber_result`` record when the recorder stored them.

Messages that do not decode or lack the contract's fields are skipped and counted per topic
(``Recording.malformed``). `run_incomplete_reason` says why a recorded run did not complete (no
result record, an aborted summary, a truth stream that ends mid-stroke); `absorber analyze` exits 3 then.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..metrics import STOP_VELOCITY_FRACTION, json_clean, koc_acceleration
from ..oracle import OracleResult, feasible_optimum
from ..params import Scenario, scenario_from_dict
from ..physics.plant import impact_time as impact_time_of
from ..recording import ForeignMcapError, McapError, Recording, open_recording
from ..recording.errors import DecodeError
from ..recording.recover import RECOVERED_METADATA
from ..sim import CONTROL_COLUMNS, SAMPLE_COLUMNS, TRUTH_COLUMNS, Trace, summarize
from ..summary import RunSummary
from ..topics import NS, SIGNAL_FIELDS, TRUTH_FIELDS, celsius_to_kelvin, check_namespace, contract

TRUTH = f"{NS}/truth"
SIGNALS = f"{NS}/controller/signals"
COMMAND = f"{NS}/valve/command"
ACTUAL = f"{NS}/valve/actual"
"""The rig's topics in the default namespace; `topic(ns, TRUTH)` is one in namespace `ns` (`topics.contract`)."""


def topic(ns: str, name: str) -> str:
    """The contract topic `name` (as in the default ``/absorber``) for a rig in namespace `ns`."""
    if ns == NS:
        return name
    i = [t.name for t in contract(NS)].index(name)
    return contract(ns)[i].name


_MARKERS = ("/truth", "/sensors/p1", "/valve/command", "/controller/signals")
"""Topic suffixes that only a rig has: a recording's namespaces are the prefixes it records them under."""


def namespaces(rec: Recording) -> list[str]:
    """The rig namespaces a recording holds topics of (``/absorber``, ``/rig_a``, ...), sorted."""
    out = set()
    for name in rec.topics:
        for m in _MARKERS:
            if name.endswith(m) and len(name) > len(m):
                try:
                    out.add(check_namespace(name[: -len(m)]))
                except ValueError:
                    pass
    return sorted(out)


def recording_namespace(rec: Recording, requested: str | None = None) -> str:
    """The namespace of the rig to read: `requested` (``--namespace``), else the one the ``absorber_run`` record
    names (`absorber run --namespace` stores it), else the only one the topics show; a file holding several rigs
    needs `requested` (`McapError` listing them)."""
    found = namespaces(rec)
    if requested is not None:
        try:
            ns = check_namespace(requested)
        except ValueError as exc:
            raise McapError(f"`--namespace`: {exc}") from None
        if found and ns not in found:
            raise McapError(f"`--namespace`: {rec.path} holds no rig in {ns} (it holds {', '.join(found)})")
        return ns
    stored = rec.run_metadata().get("namespace")
    if isinstance(stored, str):
        try:
            ns = check_namespace(stored)
        except ValueError:
            ns = ""
        if ns and (ns in found or not found):
            return ns
    if len(found) > 1:
        raise McapError(f"{rec.path} holds rigs in several namespaces ({', '.join(found)}); pick one with "
                        "`--namespace NS`")
    return found[0] if found else NS


ADVICE = re.compile(r";[^;]*`absorber analyze [^`]*--recover[^`]*`[^;)]*")
"""The clause of a damage message that suggests `--recover`: said of the damaged file, not of its recovered copy."""


def without_advice(problem: str) -> str:
    """A recorded damage message without its `--recover` advice (the file it describes has been recovered)."""
    return ADVICE.sub("", problem)


def _first_position(m: Any) -> float:
    return float(m.position[0]) if len(m.position) else math.nan


SENSORS: dict[str, tuple[str, Callable[[Any], float]]] = {
    "s_p1": (f"{NS}/sensors/p1", lambda m: float(m.fluid_pressure)),
    "s_p2": (f"{NS}/sensors/p2", lambda m: float(m.fluid_pressure)),
    "s_T1": (f"{NS}/sensors/T1", lambda m: celsius_to_kelvin(float(m.temperature))),
    "s_T2": (f"{NS}/sensors/T2", lambda m: celsius_to_kelvin(float(m.temperature))),
    "s_a": (f"{NS}/sensors/acceleration", lambda m: float(m.accel.linear.x)),
    "s_u": (f"{NS}/sensors/displacement", _first_position),
}
"""Sample column -> (topic, its value in SI units, K for temperatures): the one place sensor messages are read."""

MALFORMED = (McapError, AttributeError, IndexError, KeyError, TypeError, ValueError, OverflowError)
"""What reading one message may raise when it does not have the contract's shape: skipped and counted."""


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
    namespace: str = NS
    """The namespace of the rig read (`recording_namespace`)."""

    @property
    def run_summary(self) -> RunSummary | None:
        """The summary as the same type every run ends in (`absorber_ros.summary.RunSummary`)."""
        return RunSummary.from_dict(self.summary) if self.summary is not None else None

    @property
    def partial(self) -> bool:
        return (bool(self.missing) or not self.recording.complete or bool(self.recording.malformed)
                or self.incomplete_reason is not None)

    @property
    def incomplete_reason(self) -> str | None:
        """Why the recorded run did not complete (killed, aborted, reset, no result record), or None."""
        return run_incomplete_reason(self.recording, self.live_summary, self.trace, self.scenario)

    def recording_info(self) -> dict[str, Any]:
        r = self.recording
        return {"file": r.path, "complete": r.complete, "problem": r.problem, "size_bytes": r.size_bytes,
                "damaged_chunks": r.damaged_chunks, "lost_messages": r.lost_messages,
                "malformed_messages": dict(r.malformed), "recorded_counts": r.counts(),
                "missing": list(self.missing), "notes": list(self.notes), "namespace": self.namespace}


def run_incomplete_reason(rec: Recording, live: dict[str, Any] | None, trace: Trace | None,
                          s: Scenario) -> str | None:
    """Why the run in `rec` did not complete, or None: the plant's word, the recorder's, then the truth.

    A result record without a live summary (a standalone `absorber record`) is judged by the truth
    stream alone: the run completed if it stopped, bottomed or ran for ``control.duration_max``.
    """
    if live is not None and (live.get("complete") is False or live.get("aborted")):
        return f"the run was aborted: {live.get('aborted') or 'complete: false in its summary'}"
    if not rec.result_metadata():
        return ("no final result record (`absorber_result`): the run or its recorder did not finish "
                "(killed, aborted or reset)")
    if trace is None:
        return None if live is not None else "no live summary and no truth stream: cannot tell that the run finished"
    v, t = trace["v"], trace["t"]
    stopped = bool(np.any((t > trace.impact_time) & (v <= STOP_VELOCITY_FRACTION * s.impact.velocity)))
    ran_out = t[-1] >= trace.impact_time + s.control.duration_max - 1.5 * trace.dt
    if not (stopped or trace.bottomed or ran_out):
        return (f"the truth stream ends mid-stroke (t = {t[-1] * 1e3:.3f} ms, v = {v[-1]:.3g} m/s): "
                "the run was cut short")
    return None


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


def _by_step(rec: Recording, topic: str, dt_ns: int, value: Callable[[Any], Any]) -> dict[int, Any]:
    """{step index: value(msg)} for a stamped topic (last message wins for a repeated stamp).

    A message that does not decode or lacks the fields `value` reads is skipped and counted in
    ``rec.malformed[topic]`` (once per message, however often the topic is read).
    """
    out: dict[int, Any] = {}
    msgs = rec.messages.get(topic)
    if not msgs:
        return out
    try:
        dec = rec.decoder(topic)
    except DecodeError as exc:  # a damaged schema: the topic's messages cannot be read at all
        rec.malformed[topic] = len(msgs)
        rec.malformed_example.setdefault(topic, str(exc))
        return out
    bad = 0
    first: str | None = None
    for m in msgs:
        try:
            msg = dec(m.data)
            out[int(round(_stamp(msg) / dt_ns))] = value(msg)
        except MALFORMED as exc:
            bad += 1
            first = first or f"{type(exc).__name__}: {exc}"
    if bad:
        rec.malformed[topic] = max(rec.malformed.get(topic, 0), bad)
        rec.malformed_example.setdefault(topic, first or "")
    return out


def _named(msg: Any) -> dict[str, float]:
    if len(msg.name) != len(msg.position):
        raise ValueError(f"{len(msg.name)} names but {len(msg.position)} positions")
    return dict(zip(msg.name, map(float, msg.position), strict=True))


def _command_ends(m: Any) -> tuple[float, float]:
    """(first, last) area of a valve command, m²; NaN for a command without points."""
    if not m.points:
        return math.nan, math.nan
    return float(m.points[0].positions[0]), float(m.points[-1].positions[0])


def sensor_streams(rec: Recording, dt_ns: int, ns: str = NS) -> dict[str, dict[int, float]]:
    """Every sensor column (`SENSORS`) of the rig in namespace `ns` as {step: SI value}."""
    return {c: _by_step(rec, topic(ns, name), dt_ns, value) for c, (name, value) in SENSORS.items()}


def scenario_of(rec: Recording, fallback: Scenario | None = None, ns: str = NS
                ) -> tuple[Scenario, str, dict[str, Any]]:
    """Scenario, controller name and the whole ``absorber_run`` record; `ForeignMcapError` if absent.

    `fallback` (``absorber analyze --scenario``) is used when the recording stores no scenario. `ns`: the rig's
    namespace (`recording_namespace`).
    """
    if rec.profile != "ros2":
        raise ForeignMcapError(rec.path, f"MCAP profile is {rec.profile!r}, not 'ros2' (library {rec.library!r})")
    run = rec.run_metadata()
    ours = [t for t in rec.topics if t.startswith(ns + "/")]
    if not ours and not rec.complete:
        raise McapError(f"{rec.problem}; no chunk was complete before the damage, so the file holds no "
                        f"messages (a recorder killed within its first {rec.size_bytes} bytes / first chunk)")
    if not ours:
        raise ForeignMcapError(rec.path, f"no {ns}/ topics (found: {', '.join(list(rec.topics)[:6]) or 'none'})")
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


def _gaps(rec: Recording, result: dict[str, Any], live: dict[str, Any] | None, ns: str = NS
          ) -> tuple[list[str], list[str], Any]:
    """(missing, notes, published counts): what the recording lacks against the contract and its own counts."""
    missing: list[str] = []
    notes: list[str] = []
    for t in contract(ns):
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
        missing.append(f"what the damage cost in {recovered.get('source')} (recovered file; "
                       f"{without_advice(str(recovered.get('problem') or ''))})")
    if not rec.complete:
        notes.append(f"incomplete file: {rec.problem}")
        if not result:
            missing.append("the `absorber_result` record (live summary, counts): written at finish")
    return missing, notes, published


def _columns(rec: Recording, truth: dict[int, dict[str, float]], ks: list[int], dt: float,
             dt_ns: int, ns: str = NS) -> dict[str, np.ndarray]:
    """The trace columns on the truth's steps `ks` (NaN where a topic has no message for a step)."""
    cols: dict[str, np.ndarray] = {"t": np.array([k * dt for k in ks])}
    for c in TRUTH_COLUMNS[1:]:
        cols[c] = np.array([truth[k].get(c, math.nan) for k in ks], dtype=float)
    for c, vals in sensor_streams(rec, dt_ns, ns).items():
        cols[c] = np.array([vals.get(k, math.nan) for k in ks], dtype=float)
    sig = _by_step(rec, topic(ns, SIGNALS), dt_ns, _named)
    for c, key in zip(("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage", "compute_us"),
                      ("a_opt", "dF", "a_pred", "stage", "compute_us"), strict=True):
        cols[c] = np.array([sig.get(k, {}).get(key, math.nan) for k in ks], dtype=float)
    cmd = _by_step(rec, topic(ns, COMMAND), dt_ns, _command_ends)
    cols["cmd_start"] = np.array([cmd.get(k, (math.nan, math.nan))[0] for k in ks], dtype=float)
    cols["cmd_end"] = np.array([cmd.get(k, (math.nan, math.nan))[1] for k in ks], dtype=float)
    return cols


def _trace(s: Scenario, cols: dict[str, np.ndarray], truth: dict[int, dict[str, float]], ks: list[int],
           notes: list[str]) -> Trace:
    """The `Trace` of the columns: KOC target from the impact on, bottomed from the last truth sample."""
    impact_time = impact_time_of(s)
    koc = koc_acceleration(cols["u"], cols["v"], s.rig.stroke)
    koc[cols["t"] < impact_time] = np.nan
    cols["a_opt"] = koc
    gaps = int(ks[-1] - ks[0] + 1 - len(ks))
    if ks[0] != 0 or gaps:
        notes.append(f"truth steps {ks[0]}..{ks[-1]} with {gaps} gaps")
    return Trace(cols, impact_time, s.control.step, bool(truth[ks[-1]].get("bottomed", 0.0) > 0.5))


def reconstruct(rec: Recording, fallback: Scenario | None = None, namespace: str | None = None) -> Reconstruction:
    """The run of `rec` (its rig in `namespace`, default: `recording_namespace`): trace, summary, what is missing."""
    ns = recording_namespace(rec, namespace)
    s, controller, _run = scenario_of(rec, fallback, ns)
    dt = s.control.step
    dt_ns = int(round(dt * 1e9))
    result = rec.result_metadata()
    live = result.get("summary") if isinstance(result.get("summary"), dict) else None
    missing, notes, published = _gaps(rec, result, live, ns)
    truth = _by_step(rec, topic(ns, TRUTH), dt_ns, _named)
    oracle = oracle_of(_run, s)
    if not truth:
        notes.append(f"no ground truth: the summary metrics need {topic(ns, TRUTH)}; figures use the sensors")
        return Reconstruction(rec, s, controller, None, None, oracle, missing, notes, live,
                              _sensor_only(rec, dt, dt_ns, ns), namespace=ns)
    ks = sorted(truth)
    cols = _columns(rec, truth, ks, dt, dt_ns, ns)
    assert set(cols) == set(TRUTH_COLUMNS + SAMPLE_COLUMNS + CONTROL_COLUMNS)
    trace = _trace(s, cols, truth, ks, notes)
    summary = summarize(s, trace, controller, oracle).to_dict()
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
    return Reconstruction(rec, s, controller, trace, summary, oracle, missing, notes, live, namespace=ns)


def _sensor_only(rec: Recording, dt: float, dt_ns: int, ns: str = NS) -> dict[str, np.ndarray]:
    """Pressures, temperatures and the valve on the steps of the p1 sensor (a recording without truth)."""
    streams = sensor_streams(rec, dt_ns, ns)
    ks = sorted(streams["s_p1"])
    out: dict[str, np.ndarray] = {"t": np.array([k * dt for k in ks])}
    for c in ("s_p1", "s_p2", "s_T1", "s_T2"):
        out[c] = np.array([streams[c].get(k, math.nan) for k in ks], dtype=float)
    act = _by_step(rec, topic(ns, ACTUAL), dt_ns, _first_position)
    out["Av"] = np.array([act.get(k, math.nan) for k in ks], dtype=float)
    return out


def analyze_file(path: str) -> Reconstruction:
    """`open_recording` + `reconstruct`."""
    return reconstruct(open_recording(path))


__all__ = ["Reconstruction", "analyze_file", "reconstruct", "scenario_of", "SIGNAL_FIELDS", "TRUTH_FIELDS"]
