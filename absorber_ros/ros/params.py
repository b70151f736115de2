"""Declare, read and validate the nodes' ROS parameters from the schema in `schema.py`."""

from __future__ import annotations

import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..errors import ScenarioError
from ..forcelaw import KEY as FORCE_LAW_KEY
from ..forcelaw import runtime_change_refusal
from ..params import Scenario
from ..scenario_file import load_scenario, parse_overrides
from .schema import ParamSpec, overrides_from_values, param_specs

_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE,
    int: ParameterType.PARAMETER_INTEGER,
    bool: ParameterType.PARAMETER_BOOL,
    str: ParameterType.PARAMETER_STRING,
    list: ParameterType.PARAMETER_STRING_ARRAY,
}
_BIG = sys.float_info.max
_INT_MIN, _INT_MAX = -(2**63), 2**63 - 1


def descriptor(sp: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """`ParameterDescriptor` with the unit, range and choices of `sp` (ranges only on non-optional numbers)."""
    unit = f" [{sp.unit}]" if sp.unit else ""
    extra = "NaN = not set (core default)" if sp.optional and sp.kind is float else ""
    rng = sp.range_text()
    d = ParameterDescriptor(
        name=sp.name, type=_TYPES[sp.kind], description=f"{sp.doc}{unit}", read_only=read_only,
        additional_constraints="; ".join(x for x in (f"allowed {rng}" if rng else "", extra) if x),
    )
    if sp.kind is float and not sp.optional and (sp.lo is not None or sp.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-_BIG if sp.lo is None else float(sp.lo), to_value=_BIG if sp.hi is None else float(sp.hi),
            step=0.0)]
    elif sp.kind is int and (sp.lo is not None or sp.hi is not None):
        d.integer_range = [IntegerRange(
            from_value=_INT_MIN if sp.lo is None else int(sp.lo), to_value=_INT_MAX if sp.hi is None else int(sp.hi),
            step=1)]
    return d


def _bad_param(exc: Exception, specs: list[ParamSpec] | tuple[ParamSpec, ...]) -> ScenarioError:
    text = str(exc)
    for sp in specs:
        if f"'{sp.name}'" in text or f" {sp.name} " in text or text.startswith(sp.name):
            want = sp.ros_type + (" (write floats with a decimal point, e.g. 4.0)" if sp.kind is float else "")
            rng = sp.range_text()
            return ScenarioError(sp.name, f"{text.strip()}; expected {want}" + (f" in {rng}" if rng else ""))
    return ScenarioError("parameter", text)


READ_ONLY = frozenset({"scenario", "overrides", "timing", "executor", "autostart"})
"""Fixed for the node's lifetime (the generated scenario parameters can change; see the nodes)."""


def declare(node: Node, specs: list[ParamSpec] | tuple[ParamSpec, ...]) -> None:
    """Declare all of `specs` in one `declare_parameters` call; a bad override raises `ScenarioError`."""
    entries: list[Any] = []
    for sp in specs:
        if node.has_parameter(sp.name):  # declared by an earlier configure (a lifecycle node's second one)
            continue
        value: Any = Parameter.Type.STRING_ARRAY if sp.kind is list else sp.default
        entries.append((sp.name, value, descriptor(sp, read_only=sp.name in READ_ONLY)))
    try:
        node.declare_parameters("", entries)
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        raise _bad_param(exc, specs) from exc
    for sp in specs:
        if sp.choices:
            check_choice(sp, node.get_parameter(sp.name).value)


def check_choice(sp: ParamSpec, v: Any) -> None:
    if sp.choices and v not in sp.choices and not (sp.optional and v == ""):  # "" = unset
        raise ScenarioError(sp.name, f"{v!r} is not one of {', '.join(sp.choices)}")


def value(node: Node, name: str) -> Any:
    p = node.get_parameter_or(name, Parameter(name, Parameter.Type.NOT_SET, None))
    return p.value


def string_list(node: Node, name: str) -> list[str]:
    try:
        v = node.get_parameter(name).value
    except Exception:  # uninitialised string array = empty
        return []
    return list(v or [])


def load_node_scenario(node: Node) -> tuple[Scenario, list[ParamSpec]]:
    """Load `scenario` + `overrides`, then declare the generated parameters (defaults = that scenario) and
    return the scenario with every parameter applied; raises `ScenarioError` naming the bad key."""
    base = load_scenario(str(value(node, "scenario")), parse_overrides(string_list(node, "overrides")))
    specs = param_specs(base)
    declare(node, specs)
    return scenario_with(node, specs, {}), specs


def runtime_refusal(node: Node, params: list[Any]) -> str | None:
    """Why a `ros2 param set` of `params` is refused before anything else is checked (None: go on): a
    parameter that names code (`disturbance.custom`) outside the registered force laws."""
    for p in params:
        if p.name == FORCE_LAW_KEY:
            why = runtime_change_refusal(p.value, value(node, FORCE_LAW_KEY))
            if why is not None:
                return f"{FORCE_LAW_KEY}: {why}"
    return None


def scenario_with(node: Node, specs: list[ParamSpec], changes: dict[str, Any]) -> Scenario:
    """The node's scenario with its current parameter values and `changes` (name -> value) applied."""
    vals = {sp.name: node.get_parameter(sp.name).value for sp in specs}
    vals.update(changes)
    scen = str(value(node, "scenario"))
    ov = parse_overrides(string_list(node, "overrides"))
    ov.update(overrides_from_values(specs, vals))
    return load_scenario(scen, ov)


def make_executor(node: Node) -> Any:
    """A SingleThreadedExecutor with `node` added (the `fast` loop waits on its own wait set in between)."""
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    return ex
