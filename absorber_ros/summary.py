"""The run summary as a type: what a run scored, how it was timed, what it recorded, what went wrong.

One frozen dataclass per group (`Metrics`, `RunInfo`, `Timing`, `Faults`), gathered in `RunSummary`.
Every field carries its unit, a label and a one-line meaning in its metadata, from which the JSON,
the text summary, msgs_doc and the README key list are generated. The JSON stays one flat object
(the groups are the type's structure, not nesting levels), so `absorber sim`, `absorber run` and
`absorber analyze` print the same keys.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

SCHEMA_VERSION = 2
"""Bumped when a key changes meaning or goes away."""


def q(unit: str, doc: str, label: str = "", scale: float = 1.0, fmt: str = "{:.2f}", shown_unit: str = "",
      when: str = "always", default: Any = dataclasses.MISSING) -> Any:
    """A summary field: SI `unit`, its meaning, and how the text summary shows it (`scale`, `fmt`,
    `shown_unit`; `when` = ``always``, ``nonzero`` or ``never``)."""
    meta = {"unit": unit, "doc": doc, "label": label, "scale": scale, "fmt": fmt,
            "shown_unit": shown_unit or unit, "when": when}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    if isinstance(default, (list, dict)):
        return field(default_factory=functools.partial(copy.copy, default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Stats:
    """Median, 99th percentile and maximum of a per-step wall-time series (µs); None when there is none."""

    median: float | None = None
    p99: float | None = None
    max: float | None = None

    @classmethod
    def of(cls, samples: Sequence[float] | np.ndarray) -> Stats:
        a = np.asarray(samples, dtype=float)
        a = a[np.isfinite(a)]
        if not a.size:
            return cls()
        return cls(float(np.median(a)), float(np.percentile(a, 99)), float(np.max(a)))

    def to_dict(self) -> dict[str, float | None]:
        return {"median": self.median, "p99": self.p99, "max": self.max}

    @classmethod
    def from_dict(cls, d: Any) -> Stats:
        if not isinstance(d, Mapping):
            return cls()
        return cls(*(None if d.get(k) is None else float(d[k]) for k in ("median", "p99", "max")))


@dataclass(frozen=True)
class Metrics:
    """How the run is judged (metrics.md), from the sampled truth; `compute_metrics` builds it."""

    peak_deceleration: float = q("m/s^2", "largest deceleration until the stop", "peak deceleration",
                                 shown_unit="m/s²")
    peak_deceleration_g: float = q("g", "peak deceleration in g (9.80665 m/s²)", when="never")
    max_displacement: float = q("m", "largest piston displacement", "max displacement", 1e3, shown_unit="mm")
    stroke_used: float = q("-", "max displacement over the stroke d", "stroke used", 100, shown_unit="%")
    stop_time: float | None = q("s", "time from the impact to the stop (v <= 0.5 % of v0); null if never",
                                "stop time", 1e3, shown_unit="ms")
    stop_displacement: float = q("m", "displacement at the stop", "stop displacement", 1e3, shown_unit="mm")
    stop_velocity: float = q("m/s", "velocity at the stop; if it bottomed, the velocity at the end stop", when="never")
    bottomed: bool = q("-", "the piston hit the end stop", "bottomed", fmt="{}")
    energy_absorbed_fraction: float = q("-", "absorbed energy over the impact energy (+ external work)",
                                        "energy absorbed", 100, "{:.3f}", "%")
    feasible_optimum_deceleration: float = q("m/s^2", "the oracle's plateau: closed valve to the KOC level, "
                                             "then constant force to u = d", "feasible optimum", shown_unit="m/s²")
    feasible: bool = q("-", "a valve limited to area_max can hold the optimum", "feasible", fmt="{}")
    feasibility_note: str = q("-", "why the optimum is not reachable ('' if it is)", when="never")
    optimality_ratio: float = q("-", "peak deceleration over the feasible optimum (1 = the physical limit)",
                                "optimality ratio", fmt="{:.4f}")
    tracking_rms: float = q("m/s^2", "RMS of a - a_opt over the controlled stage", "tracking rms",
                            shown_unit="m/s²")
    tracking_integral: float = q("m^2/s^3", "integral of (a - a_opt)² over the controlled stage", when="never")
    plateau_flatness: float = q("-", "(max - min) / mean of the absorber force over the controlled stage",
                                "plateau flatness", fmt="{:.4f}")
    valve_total_variation: float = q("m^2", "sum of |ΔAv| until the stop", "valve total variation", 1e6,
                                     shown_unit="mm²")
    valve_switches: int = q("-", "saturation switches (closed <-> fully open) until the stop", "valve switches",
                            fmt="{}")
    rebound_velocity: float = q("m/s", "largest velocity away from d after the stop", "rebound velocity",
                                fmt="{:.4f}")


@dataclass(frozen=True)
class RunInfo:
    """What was run, and the controller's own compute time per step."""

    scenario: str = q("-", "scenario name", when="never")
    controller: str = q("-", "controller strategy", when="never")
    seed: int = q("-", "the run's random seed (sensor noise, dropouts)", when="never")
    steps: int = q("-", "control steps in the trace (rest, stroke, post-stop)", "steps", fmt="{}")
    version: str = q("-", "absorber_ros version that produced the numbers", when="never")
    controller_step_us: Stats = q("us", "controller compute per step after the impact: median, p99, max (in-process,"
                                  " the steps the compiled loop takes count their kernel call)",
                                  "controller step", shown_unit="µs", default=Stats())
    complete: bool = q("-", "the run reached its stop rule and was finished normally", "complete", fmt="{}",
                       default=True)
    aborted: str | None = q("-", "why the run was aborted (null if it was not)", "aborted", fmt="{}",
                            when="nonzero", default=None)
    schema: int = q("-", "summary schema version", when="never", default=SCHEMA_VERSION)


@dataclass(frozen=True)
class Timing:
    """How a run over ROS 2 kept time (absent in-process)."""

    timing: str = q("-", "lockstep or realtime", "timing", fmt="{}")
    real_time_factor: float | None = q("-", "realtime: simulated seconds per wall second", when="never",
                                       default=None)
    period_us: float | None = q("us", "realtime: the wall period control.step / real_time_factor",
                                "realtime period", fmt="{:.0f}", shown_unit="µs wall", default=None)
    missed_deadlines: int = q("-", "steps whose command did not arrive in time (the valve held, then fell back)",
                              "missed deadlines", fmt="{}", default=0)
    missed_deadline_share: float = q("-", "missed deadlines over steps", when="never", default=0.0)
    missed_steps: list[int] = q("-", "the first 100 missed steps", when="never", default=[])
    latency_us: Stats = q("us", "sensor-to-command wall time per step: median, p99, max", "sensor->command",
                          shown_unit="µs", default=Stats())
    overruns: int = q("-", "realtime: samples published more than one period late", "overruns", fmt="{}",
                      when="nonzero", default=0)
    wall_time_s: float = q("s", "wall time of the run", when="never", default=0.0)
    steps_per_wall_s: float | None = q("1/s", "steps per wall second", when="never", default=None)


@dataclass(frozen=True)
class Faults:
    """What went wrong and how the rig handled it (msgs_doc/protocol.md, Faults)."""

    bad_commands: int = q("-", "valve commands that could not be read (held the last command)", "bad commands",
                          fmt="{}", when="nonzero", default=0)
    late_commands: int = q("-", "commands for a step already past", "late commands", fmt="{}", when="nonzero",
                           default=0)
    clamped_commands: int = q("-", "well-formed commands outside [area_min, area_max], clamped", "clamped commands",
                              fmt="{}", when="nonzero", default=0)
    foreign_messages: int = q("-", "per-step messages from another run or node, dropped", "foreign messages",
                              fmt="{}", when="nonzero", default=0)
    safe_fallback_steps: int = q("-", "steps at the safe area after hold_steps without a command",
                                 "safe fallback steps", fmt="{}", when="nonzero", default=0)


GROUPS: tuple[type, ...] = (Metrics, RunInfo, Timing, Faults)
_G = TypeVar("_G")


def _build(cls: type[_G], d: Mapping[str, Any]) -> _G:
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name in d:
            v = d[f.name]
            kw[f.name] = Stats.from_dict(v) if f.type in ("Stats", Stats) else v
    return cls(**kw)


@dataclass(frozen=True)
class RunSummary:
    """One run's summary; `to_dict()` is the flat JSON object every command prints."""

    metrics: Metrics
    run: RunInfo
    timing: Timing | None = None
    faults: Faults = Faults()
    extra: Mapping[str, Any] = field(default_factory=dict)
    """Keys that belong to the run but to no group: the recording's counts (`recording`, `recorded_counts`,
    `published_counts`)."""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for g in (self.metrics, self.run, self.timing, self.faults):
            if g is None:
                continue
            for f in dataclasses.fields(g):
                v = getattr(g, f.name)
                out[f.name] = v.to_dict() if isinstance(v, Stats) else (list(v) if isinstance(v, list) else v)
        out.update(self.extra)
        return out

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(json_clean(self.to_dict()), indent=indent)

    def replace(self, **groups: Any) -> RunSummary:
        return dataclasses.replace(self, **groups)

    def with_extra(self, **extra: Any) -> RunSummary:
        return dataclasses.replace(self, extra={**self.extra, **extra})

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSummary:
        """The summary a command printed (or a recording stored), back as the type; unknown keys go to `extra`."""
        timing = _build(Timing, d) if "timing" in d else None
        known = set(field_names())
        extra = {k: v for k, v in d.items() if k not in known}
        return cls(_build(Metrics, d), _build(RunInfo, d), timing, _build(Faults, d), extra)


def fields_of(group: type) -> Iterator[dataclasses.Field[Any]]:
    yield from dataclasses.fields(group)


def field_names() -> tuple[str, ...]:
    """Every summary key, in output order."""
    return tuple(f.name for g in GROUPS for f in dataclasses.fields(g))


def json_clean(obj: Any) -> Any:
    """NaN/inf -> None recursively, so that a summary is strict JSON (live, in-process and analysed alike)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return json_clean(obj.item())
    return obj


def _fmt(f: dataclasses.Field[Any], v: Any) -> str:
    m = f.metadata
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, Stats):
        if v.median is None:
            return "—"
        u = m["shown_unit"]
        return f"median {v.median:.1f} {u}   p99 {v.p99:.1f} {u}   max {v.max:.1f} {u}"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return str(v)
    text = m["fmt"].format(v * m["scale"]) if m["scale"] != 1.0 else m["fmt"].format(v)
    unit = m["shown_unit"]
    return f"{text} {unit}" if unit not in ("-", "") else text


def _shown(f: dataclasses.Field[Any], v: Any) -> bool:
    when = f.metadata["when"]
    if when == "never" or not f.metadata["label"]:
        return False
    if when == "nonzero":
        return bool(v)
    return True


def text_summary(s: RunSummary) -> str:
    """The readable table `absorber sim/run/analyze` print without --json, generated from the field metadata."""
    r = s.run
    lines = [f"scenario {r.scenario}   controller {r.controller}   seed {r.seed}"]
    if not s.metrics.feasible:
        lines.append(f"  NOT REACHABLE: {s.metrics.feasibility_note}")
    for g in (s.metrics, s.run, s.timing, s.faults):
        if g is None:
            continue
        for f in dataclasses.fields(g):
            v = getattr(g, f.name)
            if _shown(f, v):
                lines.append(f"  {f.metadata['label']:<22} {_fmt(f, v)}")
    t = s.timing
    if t is not None and t.period_us is not None and t.latency_us.median is not None \
            and t.latency_us.median > t.period_us:
        lines.append("  note: the period is shorter than the loop's latency, so most steps miss; "
                     "lower --real-time-factor or raise control.step")
    return "\n".join(lines)


def field_of(key: str) -> dataclasses.Field[Any]:
    """The summary field named `key` (its metadata: unit, label, scale, fmt, shown_unit)."""
    for g in GROUPS:
        for f in dataclasses.fields(g):
            if f.name == key:
                return f
    raise KeyError(key)


def label_of(key: str) -> tuple[str, str]:
    """(label, unit as shown) of a summary key, for tables that show a chosen few (compare, report)."""
    m = field_of(key).metadata
    unit = m["shown_unit"]
    return m["label"] or key, "" if unit in ("-", "") else unit


def shown(key: str, value: Any) -> str:
    """`value` of `key` as the text summary shows it, without the unit ('—' when missing)."""
    f = field_of(key)
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    m = f.metadata
    return m["fmt"].format(value * m["scale"]) if m["scale"] != 1.0 else m["fmt"].format(value)


def key_table() -> list[tuple[str, str, str, str]]:
    """(group, key, unit, meaning) of every summary key: msgs_doc and the README are generated from it."""
    return [(g.__name__, f.name, f.metadata["unit"], f.metadata["doc"]) for g in GROUPS for f in dataclasses.fields(g)]
