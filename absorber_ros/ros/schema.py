"""ROS parameter schema generated from the scenario dataclasses (no rclpy here).

Every scalar field of a `Scenario` section becomes one parameter named by its dotted key
(``impact.mass``), typed by the field (float -> double, int -> integer, bool, str), with the unit,
range and description from the field metadata. Optional floats (``rig.end_stop``, ``controller.mass``)
are doubles where NaN means "not set" (the core's default). Lists (``impact.pulses``), optional
sections (``impact.second``) and free text are left to the scenario file and the ``overrides``
parameter. The plant node's own parameters are generated the same way from the fields of `SessionConfig` (the
run protocol) and `PlantConfig` (the node's options) that name a `param`, and read back into them
(`PlantConfig.from_values`). `msgs_doc/parameters.md` is generated from the same schema.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..params import ControllerParams, Scenario, fld
from ..scenario_file import scenario_dir
from ..session import SessionConfig, hold_steps_default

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

def field_params(cls: type) -> tuple[ParamSpec, ...]:
    """The node parameters a configuration dataclass declares: one for each field with a `param` in its metadata
    (`params.fld`), typed by the field (an enum of strings: a string with its values as the choices), with its
    default, unit, range and description."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        m = f.metadata
        if not m.get("param"):
            continue
        kind, default = hints[f.name], f.default
        if isinstance(kind, type) and issubclass(kind, enum.Enum):
            kind, default = str, str(default.value)
        out.append(ParamSpec(m["param"], kind, default, m.get("unit", ""), m.get("lo"), m.get("hi"), m.get("doc", ""),
                             m.get("choices"), False, bool(m.get("lo_open"))))
    return tuple(out)


def config_values(cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """`cls`'s keyword arguments from the node's parameter `values` (by each field's `param`), converted to the
    field's type (`Pacing("realtime")`)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name](values[f.metadata["param"]]) for f in dataclasses.fields(cls)
            if f.metadata.get("param")}


@dataclass(frozen=True)
class PlantConfig:
    """The plant node's parameters, read once (and again after a change, for the next run): the run protocol
    (`SessionConfig`) and the node's own options. `PLANT_PARAMS` is generated from the two classes' fields."""

    session: SessionConfig
    wait_for_subscribers: int = fld(0, "-", 0, 100, "extra subscribers (e.g. recorders) every data topic and the "
                                    "clock must have, besides the controller, before the impact starts",
                                    param="wait_for_subscribers")
    wait_for_controller: bool = fld(True, doc="start only when the controller subscribes to every sensor topic",
                                    param="wait_for_controller")
    auto_start: bool = fld(False, doc="start the impact as soon as the subscribers are there (else: call the "
                           "start_impact service)", param="auto_start")
    exit_when_done: bool = fld(False, doc="shut the node down after one completed run (the launcher sets it)",
                               param="exit_when_done")
    out_dir: str = fld("", doc="write summary.json and trace.csv of each completed run here ('' = nowhere)",
                       param="out_dir")
    controller_label: str = fld("", doc="controller name written into the run summary (the launcher sets it)",
                                param="controller_label")
    executor: str = "fast"
    """`COMMON_PARAMS`' `executor`."""
    diagnostics_period: int = 100
    """`COMMON_PARAMS`' `diagnostics_period`."""

    @property
    def record_signals(self) -> bool:
        """The `record_signals` parameter (`SessionConfig.wait_for_signals`)."""
        return self.session.wait_for_signals

    @classmethod
    def from_values(cls, values: Mapping[str, Any], s: Scenario, safe_area: float, where: str = "") -> PlantConfig:
        """From the node's parameter values (name -> value, every one of `PLANT_PARAMS`); `hold_steps` 0 becomes
        1 ms of simulated time (`session.hold_steps_default`)."""
        sess = config_values(SessionConfig, values)
        sess["hold_steps"] = sess["hold_steps"] or hold_steps_default(s.control.step)
        return cls(SessionConfig(**sess, safe_area=safe_area, where=where), **config_values(cls, values),
                   executor=str(values["executor"]), diagnostics_period=int(values["diagnostics_period"]))


PLANT_PARAMS: tuple[ParamSpec, ...] = COMMON_PARAMS + field_params(SessionConfig) + field_params(PlantConfig)
"""The plant node's parameters: the common ones, then `SessionConfig`'s and `PlantConfig`'s fields."""

CONTROLLER_PARAMS: tuple[ParamSpec, ...] = COMMON_PARAMS + (
    _p("strategy", str, ControllerParams().strategy, doc="controller name from absorber_ros.control (validated; a "
       "change rebuilds and resets the controller)"),
)
