"""ROS parameter schema generated from the scenario dataclasses (no rclpy here).

Every scalar field of a `Scenario` section becomes one parameter named by its dotted key
(``impact.mass``), typed by the field (float -> double, int -> integer, bool, str), with the unit,
range and description from the field metadata. Optional floats (``rig.end_stop``, ``controller.mass``)
are doubles where NaN means "not set" (the core's default). Lists (``impact.pulses``), optional
sections (``impact.second``) and free text are left to the scenario file and the ``overrides``
parameter. `msgs_doc/parameters.md` is generated from the same schema.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass
from typing import Any

from ..params import ControllerParams, Scenario
from ..scenario_file import scenario_dir

SKIP = frozenset({"name", "description", "controller.strategy"})
"""Keys not exposed as generated parameters (`controller.strategy` is the node's `strategy`)."""


@dataclass(frozen=True)
class ParamSpec:
    """One generated parameter: name, Python type, default and the field's metadata."""

    name: str
    kind: type
    default: Any
    unit: str
    lo: float | None
    hi: float | None
    doc: str
    choices: tuple[str, ...] | None = None
    optional: bool = False
    lo_open: bool = False

    @property
    def ros_type(self) -> str:
        return {float: "double", int: "integer", bool: "bool", str: "string"}[self.kind]

    def range_text(self) -> str:
        if self.choices:
            return ", ".join(self.choices)
        if self.lo is None and self.hi is None:
            return ""
        left = "(" if self.lo_open else "["
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{left}{lo}, {hi}]"


def _unwrap(tp: Any) -> tuple[Any, bool]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0], True
        if set(args) == {float, str}:  # a number or a named choice (controller.mass: unknown): a string
            return str, True
    return tp, False


def param_specs(s: Scenario) -> list[ParamSpec]:
    """The parameter schema of scenario `s` (defaults = the scenario's values, floats as floats)."""
    out: list[ParamSpec] = []

    def walk(obj: Any, prefix: str) -> None:
        hints = typing.get_type_hints(type(obj))
        for f in dataclasses.fields(obj):
            key = f"{prefix}{f.name}"
            if key in SKIP:
                continue
            tp, optional = _unwrap(hints[f.name])
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(tp):
                if not optional and value is not None:
                    walk(value, key + ".")
                continue
            if tp not in (float, int, bool, str):
                continue  # tuples (pulses) stay in the scenario file / overrides
            m = f.metadata
            if value is None:
                default: Any = math.nan if tp is float else ("" if tp is str else None)
                if default is None:
                    continue
            else:
                default = tp(value)
            named_number = tp is str and float in typing.get_args(hints[f.name])  # "4.5" or "unknown"
            out.append(ParamSpec(key, tp, default, m.get("unit", ""), m.get("lo"), m.get("hi"), m.get("doc", ""),
                                 None if named_number else m.get("choices"), optional, bool(m.get("lo_open"))))

    walk(s, "")
    return out


def overrides_from_values(specs: list[ParamSpec], values: dict[str, Any]) -> dict[str, Any]:
    """Parameter values -> scenario overrides (NaN / '' of optional fields -> None)."""
    out: dict[str, Any] = {}
    for sp in specs:
        if sp.name not in values:
            continue
        v = values[sp.name]
        unset = (sp.kind is float and isinstance(v, float) and math.isnan(v)) or (sp.kind is str and v == "")
        if sp.optional and unset:
            v = None
        out[sp.name] = v
    return out


def _p(name: str, kind: type, default: Any, unit: str = "", lo: float | None = None, hi: float | None = None,
       doc: str = "", choices: tuple[str, ...] | None = None, lo_open: bool = False) -> ParamSpec:
    return ParamSpec(name, kind, default, unit, lo, hi, doc, choices, False, lo_open)


SHIPPED = tuple(p.stem for p in sorted(scenario_dir().glob("*.yaml")))
"""The shipped scenarios' names, from scenarios/ itself."""

COMMON_PARAMS: tuple[ParamSpec, ...] = (
    _p("scenario", str, "default", doc=f"scenario name ({', '.join(SHIPPED)}) or YAML path (read-only)"),
    _p("overrides", list, [], doc="KEY=VALUE scenario overrides, as `absorber sim --set` (string array)"),
    _p("executor", str, "fast", doc="fast: the per-step topics on a dedicated wait set, the executor between "
       "steps (services, parameters); single: everything through rclpy's SingleThreadedExecutor",
       choices=("fast", "single")),
    _p("autostart", bool, True, doc="configure and activate at start-up (a managed node); false: wait for `ros2 "
       "lifecycle set NODE configure`, then `activate` (the launch file drives the transitions) (read-only)"),
    _p("diagnostics_period", int, 100, "steps", 1, 1_000_000, "publish /diagnostics every this many steps "
       "(and on events)"),
)

PLANT_PARAMS: tuple[ParamSpec, ...] = COMMON_PARAMS + (
    _p("timing", str, "lockstep", doc="lockstep: wait for each step's command; realtime: advance with the wall "
       "clock x real_time_factor", choices=("lockstep", "realtime")),
    _p("real_time_factor", float, 1.0, "-", 0.0, 100.0, "realtime mode: simulated seconds per wall second",
       lo_open=True),
    _p("command_timeout", float, 2.0, "s (wall)", 0.0, 3600.0, "lockstep: a command later than this is a missed "
       "deadline (the valve holds its last command)", lo_open=True),
    _p("hold_steps", int, 0, "steps", 0, 1_000_000, "watchdog: a missing command holds the last one for at most "
       "this many steps, then the valve goes to the safe area (0 = 1 ms of simulated time)"),
    _p("abort_after", float, 10.0, "s (wall)", 0.0, 3600.0, "watchdog: no valve command for this long aborts the "
       "run (summary complete: false, exit 1)", lo_open=True),
    _p("wait_for_subscribers", int, 0, "-", 0, 100, "extra subscribers (e.g. recorders) every data topic must "
       "have, besides the controller, before the impact starts"),
    _p("wait_for_controller", bool, True, doc="start only when the controller subscribes to every sensor topic"),
    _p("auto_start", bool, False, doc="start the impact as soon as the subscribers are there (else: call the "
       "start_impact service)"),
    _p("start_timeout", float, 60.0, "s (wall)", 0.0, 3600.0, "give up (exit 1) if the subscribers or the first "
       "command do not come within this time (auto_start only)", lo_open=True),
    _p("exit_when_done", bool, False, doc="shut the node down after one completed run (the launcher sets it)"),
    _p("out_dir", str, "", doc="write summary.json and trace.csv of each completed run here ('' = nowhere)"),
    _p("controller_label", str, "", doc="controller name written into the run summary (the launcher sets it)"),
    _p("record_signals", bool, True, doc="subscribe to the controller's signals to fill the trace's controller "
       "columns and controller_step_us"),
)

CONTROLLER_PARAMS: tuple[ParamSpec, ...] = COMMON_PARAMS + (
    _p("strategy", str, ControllerParams().strategy, doc="controller name from absorber_ros.control (validated; a "
       "change rebuilds and resets the controller)"),
)
