"""The scenario schema: frozen dataclasses with units and bounds in field metadata, validated at construction.

Every error names the dotted key, the value and the allowed range. All values are SI (m, m², m³, kg, s, Pa, K, N).
Reading a scenario file (YAML, ``base:`` inheritance, ``KEY=VALUE`` overrides) is `absorber_ros.scenario_file`'s;
`from_dict`/`to_dict` here turn a plain mapping into a `Scenario` and back.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from .errors import ScenarioError

INF = math.inf


def fld(
    default: Any,
    unit: str = "",
    lo: float | None = None,
    hi: float | None = None,
    doc: str = "",
    choices: tuple[str, ...] | None = None,
    lo_open: bool = False,
    param: str | None = None,
) -> Any:
    """A dataclass field with unit, range and description in its metadata; `param`: the name of the node parameter
    that sets it (`SessionConfig`, `ros.schema.PlantConfig`: the ROS descriptors are generated from these)."""
    meta = {"unit": unit, "lo": lo, "hi": hi, "doc": doc, "choices": choices, "lo_open": lo_open, "param": param}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else f"{hi:g}"
    return f"{left}{lo_s}, {hi_s}]"


@dataclass(frozen=True)
class GasParams:
    """Working gas: ideal gas constants."""

    R: float = fld(287.69, "J/(kg K)", 1.0, 1e5, "specific gas constant", lo_open=True)
    kappa: float = fld(1.4, "-", 1.0, 2.0, "heat capacity ratio cp/cv", lo_open=True)

    @property
    def cv(self) -> float:
        return self.R / (self.kappa - 1.0)

    @property
    def cp(self) -> float:
        return self.kappa * self.cv


@dataclass(frozen=True)
class RigParams:
    """Double-chamber cylinder (Table 2): chamber 1 downstream, chamber 2 upstream."""

    V01: float = fld(7.54e-6, "m^3", 0.0, 1.0, "initial volume of chamber 1", lo_open=True)
    V02: float = fld(118.12e-6, "m^3", 0.0, 1.0, "initial volume of chamber 2", lo_open=True)
    h01: float = fld(0.006, "m", 0.0, 10.0, "initial height of chamber 1", lo_open=True)
    h02: float = fld(0.094, "m", 0.0, 10.0, "initial height of chamber 2", lo_open=True)
    p01: float = fld(300e3, "Pa", 0.0, 1e8, "initial pressure in chamber 1", lo_open=True)
    p02: float = fld(300e3, "Pa", 0.0, 1e8, "initial pressure in chamber 2", lo_open=True)
    T01: float = fld(293.15, "K", 0.0, 2000.0, "initial temperature in chamber 1", lo_open=True)
    T02: float = fld(293.15, "K", 0.0, 2000.0, "initial temperature in chamber 2", lo_open=True)
    stroke: float = fld(0.090, "m", 0.0, 10.0, "assumed available stroke d (<= h02)", lo_open=True)
    end_stop: float | None = fld(
        None, "m", 0.0, 10.0, "end-stop position on the chamber-2 side (default (d+h02)/2)"
    )
    end_stop_low: float | None = fld(
        None, "m", None, 0.0, "end-stop position on the chamber-1 side (default -h01/2)"
    )
    stop_stiffness: float = fld(2e8, "N/m", 0.0, 1e12, "contact stiffness of the end stops")
    stop_damping: float = fld(2e3, "N s/m", 0.0, 1e9, "contact damping of the end stops")

    @property
    def A1(self) -> float:
        return self.V01 / self.h01

    @property
    def A2(self) -> float:
        return self.V02 / self.h02

    @property
    def stop_high(self) -> float:
        return self.end_stop if self.end_stop is not None else 0.5 * (self.stroke + self.h02)

    @property
    def stop_low(self) -> float:
        return self.end_stop_low if self.end_stop_low is not None else -0.5 * self.h01


@dataclass(frozen=True)
class SecondImpact:
    """A second object hitting during the stroke: plastic collision (momentum conserved)."""

    time: float = fld(0.01, "s", 0.0, None, "time after the first impact")
    mass: float = fld(0.0, "kg", 0.0, 1e4, "added mass (0: velocity jump only)")
    velocity: float = fld(0.0, "m/s", -1e3, 1e3, "velocity of the second object (mass > 0) or jump")


@dataclass(frozen=True)
class ForcePulse:
    """External force pulse F_ext(t) acting on the object (positive compresses the absorber)."""

    time: float = fld(0.005, "s", 0.0, None, "start time after the impact")
    duration: float = fld(0.002, "s", 0.0, None, "pulse length", lo_open=True)
    force: float = fld(100.0, "N", -1e7, 1e7, "peak force")
    shape: str = fld("half_sine", "", doc="pulse shape", choices=("half_sine", "rect"))


@dataclass(frozen=True)
class ImpactParams:
    """The impacting object and what happens to it during the stroke."""

    mass: float = fld(5.0, "kg", 0.0, 1e4, "object plus piston mass M", lo_open=True)
    velocity: float = fld(5.0, "m/s", 0.0, 1e3, "impact velocity v0", lo_open=True)
    time: float = fld(0.0005, "s", 0.0, 1.0, "rest time before the impact (onset detection)")
    second: SecondImpact | None = fld(None, doc="optional second impact")
    pulses: tuple[ForcePulse, ...] = fld((), doc="external force pulses")


@dataclass(frozen=True)
class DisturbanceParams:
    """Forces the controller does not model: F_dist = k u + c v + Coulomb + custom (Eq. 1)."""

    stiffness: float = fld(0.0, "N/m", -1e9, 1e9, "elastic coefficient k")
    damping: float = fld(0.0, "N s/m", -1e9, 1e9, "viscous coefficient c")
    friction: float = fld(0.0, "N", 0.0, 1e7, "Coulomb friction force magnitude")
    friction_velocity: float = fld(
        1e-3, "m/s", 0.0, 10.0, "velocity scale of the tanh-smoothed friction", lo_open=True
    )
    custom: str | None = fld(
        None, doc="user force law 'module:function' with f(t, u, v) -> N, t from the impact"
    )


@dataclass(frozen=True)
class ActuatorParams:
    """Valve actuator between the command and the effective orifice area."""

    model: str = fld("ideal", doc="actuator dynamics", choices=("ideal", "lag", "rate"))
    time_constant: float = fld(2e-4, "s", 0.0, 10.0, "first-order lag time constant", lo_open=True)
    rate_limit: float = fld(0.1, "m^2/s", 0.0, 1e3, "opening rate limit", lo_open=True)
    dead_time: float = fld(0.0, "s", 0.0, 1.0, "pure delay of the command")


@dataclass(frozen=True)
class ValveParams:
    """Controlled orifice between the chambers (effective area, discharge folded in)."""

    area_min: float = fld(0.0, "m^2", 0.0, 1.0, "smallest opening Av_min")
    area_max: float = fld(20e-6, "m^2", 0.0, 1.0, "largest opening Av_max", lo_open=True)
    actuator: ActuatorParams = fld(ActuatorParams(), doc="actuator dynamics")


@dataclass(frozen=True)
class LeakageParams:
    """Extra orifices switched on at a time (the paper's sudden-leakage case)."""

    area_between: float = fld(0.0, "m^2", 0.0, 1.0, "leak area between the chambers")
    area_atmosphere: float = fld(0.0, "m^2", 0.0, 1.0, "leak area from each chamber to ambient")
    time: float = fld(0.0, "s", 0.0, None, "switch-on time after the impact")
    p_atm: float = fld(101325.0, "Pa", 0.0, 1e8, "ambient pressure", lo_open=True)
    T_atm: float = fld(293.15, "K", 0.0, 2000.0, "ambient temperature", lo_open=True)


@dataclass(frozen=True)
class HeatParams:
    """Convective heat exchange with the walls, Q_i = h S_i (T_wall - T_i)."""

    coefficient: float = fld(0.0, "W/(m^2 K)", 0.0, 1e6, "heat transfer coefficient h (0 adiabatic)")
    wall_temperature: float = fld(293.15, "K", 0.0, 2000.0, "wall temperature", lo_open=True)


@dataclass(frozen=True)
class SensorParams:
    """One sensor channel: lag -> noise + bias -> quantisation -> latency -> dropout."""

    enabled: bool = fld(True, doc="sensor present")
    noise: float = fld(0.0, "unit", 0.0, None, "white-noise standard deviation")
    bias: float = fld(0.0, "unit", None, None, "fixed offset")
    bits: int = fld(0, "bit", 0, 32, "quantisation resolution over [range_min, range_max] (0 off)")
    range_min: float = fld(0.0, "unit", None, None, "lower end of the quantised range")
    range_max: float = fld(0.0, "unit", None, None, "upper end of the quantised range")
    lag: float = fld(0.0, "s", 0.0, 10.0, "first-order lag time constant (0 none)")
    latency: int = fld(0, "steps", 0, 1000, "delay in control steps")
    dropout: float = fld(0.0, "-", 0.0, 1.0, "probability that a sample is missing (NaN)")


@dataclass(frozen=True)
class SensorsParams:
    """The rig's sensors; `pressure` and `temperature` apply to both chambers."""

    pressure: SensorParams = fld(SensorParams(), doc="p1, p2 in Pa")
    temperature: SensorParams = fld(SensorParams(), doc="T1, T2 in K")
    acceleration: SensorParams = fld(SensorParams(), doc="piston acceleration in m/s^2")
    displacement: SensorParams = fld(SensorParams(), doc="piston displacement in m")


@dataclass(frozen=True)
class ControlParams:
    """Control loop timing and the run's length."""

    step: float = fld(1e-4, "s", 1e-6, 0.01, "control step dt")
    substeps: int = fld(2, "-", 1, 10000, "fixed RK4 sub-steps per control step")
    duration_max: float = fld(0.2, "s", 0.0, 100.0, "longest simulated time after the impact", lo_open=True)
    post_stop: float = fld(0.005, "s", 0.0, 10.0, "time simulated after the object stops (rebound)")
    seed: int = fld(0, "-", 0, 2**63 - 1, "seed of the run's random generator (sensors)")


@dataclass(frozen=True)
class PassiveParams:
    """Passive baseline: one constant valve area for the whole run."""

    area: float = fld(7.1e-6, "m^2", 0.0, 1.0, "constant valve area")


@dataclass(frozen=True)
class ControllerActuatorParams:
    """The controller's nominal valve actuator; each field unset (null) is the rig's own (`valve.actuator`)."""

    model: str | None = fld(None, doc="actuator dynamics (default: valve.actuator.model)",
                            choices=("ideal", "lag", "rate"))
    time_constant: float | None = fld(None, "s", 0.0, 10.0, "first-order lag time constant "
                                      "(default: valve.actuator.time_constant)", lo_open=True)
    rate_limit: float | None = fld(None, "m^2/s", 0.0, 1e3, "opening rate limit (default: valve.actuator.rate_limit)",
                                   lo_open=True)
    dead_time: float | None = fld(None, "s", 0.0, 1.0, "pure delay of the command (default: valve.actuator.dead_time)")

    def resolve(self, rig: ActuatorParams) -> ActuatorParams:
        """The nominal actuator: these fields where set, the rig's elsewhere."""
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return ActuatorParams(**{f.name: getattr(rig, f.name) if own[f.name] is None else own[f.name]
                                 for f in dataclasses.fields(ActuatorParams)})


@dataclass(frozen=True)
class ControllerTuning:
    """Tunables of the IPC frame and the strategies (control.md, docs/control.md)."""

    horizon: float = fld(1.0, "steps", 0.5, 20.0, "assumed_kinematics: steps over which the profile reaches "
                         "b_opt (1 = the paper; receding horizon)")
    lag_gain: float = fld(2.0, "-", 0.0, 100.0, "lag inversion: gain k on the predicted opening error, "
                          "c = A_req + tau dA_req/dt + k (A_req - A)")
    open_lead: float = fld(1.0, "-", 0.0, 10.0, "opening ahead of the KOC switch: scale of the lead time the "
                           "actuator model asks for (0 = no lead)")
    disturbance_trend: bool = fld(True, doc="extrapolate the identified dΔF/dt over the dead-time prediction")
    observer_gain: float = fld(0.1, "-", 0.0, 1.0, "noisy sensors: weight of the measured pressures and ΔF against "
                               "the model's one-step prediction in the state the correction sees (1 = measured only)",
                               lo_open=True)
    observer_gain_kinematics: float = fld(0.3, "-", 0.0, 1.0, "noisy sensors: the same weight for the "
                                          "estimated displacement and velocity", lo_open=True)


@dataclass(frozen=True)
class ControllerParams:
    """What the controller is told (never the truth)."""

    mass: float | str | None = fld(None, "kg", 0.0, 1e4, "nominal mass M (default: the true mass; "
                                   "unknown: identified online, EPPC)", lo_open=True, choices=("unknown",))
    actuator: ControllerActuatorParams = fld(ControllerActuatorParams(), doc="nominal valve actuator "
                                             "(unset fields: the rig's)")
    tuning: ControllerTuning = fld(ControllerTuning(), doc="controller tunables")
    strategy: str = fld("assumed_kinematics", doc="strategy used when none is named on the command line")
    safe_area: float | None = fld(
        None, "m^2", 0.0, 1.0, "valve area commanded on bad input (default: passive.area)"
    )


@dataclass(frozen=True)
class Scenario:
    """A complete, validated description of one impact run."""

    name: str = fld("default", doc="scenario name")
    description: str = fld("", doc="free text")
    gas: GasParams = fld(GasParams())
    rig: RigParams = fld(RigParams())
    impact: ImpactParams = fld(ImpactParams())
    disturbance: DisturbanceParams = fld(DisturbanceParams())
    valve: ValveParams = fld(ValveParams())
    leakage: LeakageParams = fld(LeakageParams())
    heat: HeatParams = fld(HeatParams())
    sensors: SensorsParams = fld(SensorsParams())
    control: ControlParams = fld(ControlParams())
    passive: PassiveParams = fld(PassiveParams())
    controller: ControllerParams = fld(ControllerParams())

    def __post_init__(self) -> None:
        validate_scenario(self)

    @property
    def nominal_mass(self) -> float:
        """The controller's mass M: `controller.mass`, the true mass when unset, NaN when `unknown`."""
        m = self.controller.mass
        if m is None:
            return self.impact.mass
        return math.nan if isinstance(m, str) else m

    @property
    def nominal_actuator(self) -> ActuatorParams:
        """The controller's actuator model: `controller.actuator` over `valve.actuator`."""
        return self.controller.actuator.resolve(self.valve.actuator)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


SCENARIO_KEYS = frozenset(f.name for f in dataclasses.fields(Scenario))
"""The top-level keys of a scenario file (`name`, `description` and the sections): the commands and the campaign
spec tell a scenario given where a campaign spec goes, and the other way round, by them."""


MAX_STEPS = 10_000_000
"""The most control steps a run may have (rest before the impact, then `duration_max`): each in-range on its own,
``control.step: 1.0e-6`` with ``control.duration_max: 100`` allows 10^8 steps: 22 GB of trace for a run that does
not stop."""


def min_mass(s: Scenario) -> float:
    """The lightest object the plant's fixed RK4 sub-step resolves, kg: the closed gas spring's stiffness
    K = kappa (p01 V01 / h01² + p02 V02 / h02²) (both chambers, linearised at rest; A = V/h) with ω h <= 1, i.e.
    M >= K h² for h = control.step / control.substeps. Lighter objects oscillate faster than a sub-step, and the
    integrator divides by zero or takes a square root of a negative pressure instead of giving numbers."""
    r, c = s.rig, s.control
    stiffness = s.gas.kappa * (r.p01 * r.V01 / (r.h01 * r.h01) + r.p02 * r.V02 / (r.h02 * r.h02))
    h = c.step / c.substeps
    return stiffness * h * h


def _check_mass(s: Scenario, key: str, mass: float) -> None:
    floor = min_mass(s)
    if mass < floor:
        h = s.control.step / s.control.substeps
        raise ScenarioError(key, f"{mass:g} kg is lighter than {floor:.3g} kg, the smallest mass the model can "
                            f"compute with this rig at the RK4 sub-step {h:g} s (control.step / control.substeps: its "
                            "gas spring would oscillate faster than one sub-step); give at least "
                            f"{floor:.3g} kg, or raise control.substeps")


def validate_scenario(s: Scenario) -> None:
    """Cross-field checks the per-field ranges cannot express."""
    c = s.control
    steps = int(round(s.impact.time / c.step)) + math.ceil(c.duration_max / c.step)
    if steps > MAX_STEPS:
        raise ScenarioError(
            "control.step", f"{c.step:g} s over impact.time + control.duration_max = "
            f"{s.impact.time + c.duration_max:g} s is {steps} steps; a run has at most {MAX_STEPS} (about 230 bytes "
            "of trace each): raise control.step or lower control.duration_max"
        )
    _check_mass(s, "impact.mass", s.impact.mass)
    if isinstance(s.controller.mass, float):
        _check_mass(s, "controller.mass", s.controller.mass)
    r = s.rig
    if r.stroke > r.h02:
        raise ScenarioError("rig.stroke", f"{r.stroke:g} m must be <= rig.h02 = {r.h02:g} m")
    if not (r.stroke < r.stop_high < r.h02):
        raise ScenarioError(
            "rig.end_stop", f"{r.stop_high:g} m must lie in (rig.stroke, rig.h02) = ({r.stroke:g}, {r.h02:g})"
        )
    if not (-r.h01 < r.stop_low < 0.0):
        raise ScenarioError("rig.end_stop_low", f"{r.stop_low:g} m must lie in ({-r.h01:g}, 0)")
    if s.valve.area_min > s.valve.area_max:
        raise ScenarioError(
            "valve.area_min", f"{s.valve.area_min:g} m^2 must be <= valve.area_max = {s.valve.area_max:g}"
        )
    if not (s.valve.area_min <= s.passive.area <= s.valve.area_max):
        raise ScenarioError(
            "passive.area",
            f"{s.passive.area:g} m^2 outside the valve range [{s.valve.area_min:g}, {s.valve.area_max:g}]",
        )
    for name in ("pressure", "temperature", "acceleration", "displacement"):
        sp: SensorParams = getattr(s.sensors, name)
        if sp.bits and not sp.range_max > sp.range_min:
            raise ScenarioError(
                f"sensors.{name}.range_max",
                f"{sp.range_max:g} must be > sensors.{name}.range_min = {sp.range_min:g} when bits > 0",
            )


# ----------------------------------------------------------------------------- generic (de)serialisation

def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        optional = len(args) < len(typing.get_args(tp))
        if len(args) == 1:
            return args[0], optional
        return typing.Union[tuple(args)], optional  # noqa: UP007 - rebuilt from a runtime tuple
    return tp, False


def _convert_named_number(value: Any, key: str, meta: dict[str, Any]) -> Any:
    """`float | str` fields: a number in range, or one of the named `choices` (numeric text is a number)."""
    if isinstance(value, str):
        if value in (meta.get("choices") or ()):
            return value
        try:
            value = float(value)
        except ValueError:
            raise ScenarioError(key, f"{value!r} is neither a number nor one of {', '.join(meta.get('choices') or ())}"
                                ) from None
    return _convert(float, value, key, {**meta, "choices": None})


def _convert(tp: Any, value: Any, key: str, meta: dict[str, Any]) -> Any:
    tp, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise ScenarioError(key, f"null is not allowed; expected {getattr(tp, '__name__', tp)}")
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and set(typing.get_args(tp)) == {float, str}:
        return _convert_named_number(value, key, meta)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ScenarioError(key, f"expected a mapping of {tp.__name__} fields, got {value!r}")
        return from_dict(tp, value, key)
    if typing.get_origin(tp) is tuple:
        (item_tp, _) = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(key, f"expected a list, got {value!r}")
        return tuple(_convert(item_tp, v, f"{key}[{i}]", {}) for i, v in enumerate(value))
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(key, f"expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            else:
                raise ScenarioError(key, f"expected an integer, got {value!r}")
        _check_range(value, key, meta)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(key, f"expected a number, got {value!r}")
        if isinstance(value, int):
            _check_range(value, key, meta)  # exactly, before float() overflows on a long integer
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(key, f"{value!r} is not a finite number; allowed {_range_text(meta)}")
        _check_range(value, key, meta)
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(key, f"expected a string, got {value!r}")
        choices = meta.get("choices")
        if choices and value not in choices:
            raise ScenarioError(key, f"{value!r} is not one of {', '.join(choices)}")
        return value
    raise ScenarioError(key, f"unsupported field type {tp!r}")


def _check_range(value: float | int, key: str, meta: dict[str, Any]) -> None:
    """`value` within the field's range; an int is compared exactly (Python compares int and float without rounding),
    so an integer of any length is refused by its size, never by an overflow."""
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (lo is not None and (value < lo or (meta.get("lo_open") and value == lo))) or (
        hi is not None and value > hi
    )
    if bad:
        unit = meta.get("unit") or ""
        shown = f"{value:g}" if isinstance(value, float) else _int_text(value)
        raise ScenarioError(key, f"{shown} {unit} is out of range; allowed {_range_text(meta)} {unit}".rstrip())


def _int_text(value: int) -> str:
    """An integer for a message: in full up to 20 digits, else its sign and length (str() of a long one raises)."""
    n = value.bit_length() * 30103 // 100000 + 1  # about log10(2) digits a bit: no str() of the whole number
    return str(value) if n <= 20 else f"{'-' if value < 0 else ''}an integer of about {n} digits"


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """`typing.get_type_hints(cls)`, once per class (it re-evaluates every annotation string on each call)."""
    return typing.get_type_hints(cls)


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass `cls` from a nested mapping, rejecting unknown keys and bad values."""
    hints = _hints(cls)
    names = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            key = f"{prefix}.{k}" if prefix else str(k)
            raise ScenarioError(key, f"unknown key; allowed keys here: {', '.join(names)}")
    kwargs = {}
    for name, f in names.items():
        if name in data:
            key = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _convert(hints[name], data[name], key, dict(f.metadata))
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (TypeError, ValueError) as exc:
        raise ScenarioError(prefix, str(exc)) from exc


def to_dict(obj: Any) -> Any:
    """Plain nested dict/list/scalars of a parameter dataclass (YAML/JSON ready)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Validate a scenario mapping (e.g. one stored in a recording)."""
    return from_dict(Scenario, data)
