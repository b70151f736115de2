"""What every controller shares: what it is told, what it returns, and the safe fallback."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from ..params import ActuatorParams, ControllerTuning, Scenario
from ..physics.gas import GasConstants
from ..physics.plant import SensorSample, ValveCommand, unchecked_constructor


class Stage(StrEnum):
    """What a controller did in a step (published as an index into `STAGES`; new stages go at the end)."""

    REST = "rest"
    CLOSED = "closed"
    SDP = "sdp"
    IDP = "idp"
    SODP = "sodp"
    GIDP = "gidp"
    OPEN = "open"
    TRACK = "track"
    PASSIVE = "passive"
    STOPPED = "stopped"
    SAFE = "safe"
    LEAD = "lead"
    """Opening ahead of the KOC switch so that the actuator's lag is caught up at the switch."""


STAGES: tuple[Stage, ...] = tuple(Stage)
"""Stage labels in publication order (`STAGES.index("gidp")` works with plain strings too)."""


@dataclass(frozen=True)
class ChannelSpec:
    """A sensor channel's datasheet values the estimator may use (never its bias or the truth)."""

    enabled: bool = True
    noise: float = 0.0
    """White-noise standard deviation (SI unit of the channel)."""
    lsb: float = 0.0
    """Quantisation step (0: none)."""
    lag: float = 0.0
    """First-order lag time constant, s."""
    latency: int = 0
    """Delay in control steps."""
    range_max: float = math.inf
    """Largest reading (a quantised sensor saturates there)."""


@dataclass(frozen=True)
class SensorKnowledge:
    """Datasheet knowledge of the four sensor channels (defaults: ideal sensors)."""

    pressure: ChannelSpec = ChannelSpec()
    temperature: ChannelSpec = ChannelSpec()
    acceleration: ChannelSpec = ChannelSpec()
    displacement: ChannelSpec = ChannelSpec()

    @classmethod
    def from_scenario(cls, s: Scenario) -> SensorKnowledge:
        def spec(p) -> ChannelSpec:  # type: ignore[no-untyped-def]
            lsb = (p.range_max - p.range_min) / (2**p.bits - 1) if p.bits else 0.0
            return ChannelSpec(p.enabled, p.noise, lsb, p.lag, p.latency, p.range_max if p.bits else math.inf)

        se = s.sensors
        return cls(spec(se.pressure), spec(se.temperature), spec(se.acceleration), spec(se.displacement))


@dataclass(frozen=True)
class ControllerConfig:
    """What the controller knows (control.md): geometry, gas, stroke, valve limits, step and nominal mass.

    Never the impact velocity, the true mass or the disturbance.
    """

    A1: float
    A2: float
    h01: float
    h02: float
    stroke: float
    R: float
    kappa: float
    area_min: float
    area_max: float
    dt: float
    mass: float
    safe_area: float
    passive_area: float
    p01: float
    p02: float
    T01: float
    T02: float
    gas: GasConstants = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
    sensors: SensorKnowledge = field(default_factory=SensorKnowledge)
    """Sensor datasheet values (noise, resolution, lag, latency) for the state estimator."""
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    """The nominal valve actuator (`controller.actuator` over `valve.actuator`); default ideal."""
    substeps: int = 2
    """Sub-steps per control step of the actuator and prediction models."""
    tuning: ControllerTuning = field(default_factory=ControllerTuning)
    """Controller tunables (`controller.tuning`)."""

    @property
    def mass_known(self) -> bool:
        """False when `controller.mass: unknown` (the controller identifies M_eq online)."""
        return math.isfinite(self.mass)

    def __post_init__(self) -> None:
        if self.gas is None:
            object.__setattr__(self, "gas", GasConstants.of(self.R, self.kappa))

    @classmethod
    def from_scenario(cls, s: Scenario) -> ControllerConfig:
        r = s.rig
        safe = s.controller.safe_area if s.controller.safe_area is not None else s.passive.area
        return cls(
            A1=r.A1, A2=r.A2, h01=r.h01, h02=r.h02, stroke=r.stroke, R=s.gas.R, kappa=s.gas.kappa,
            area_min=s.valve.area_min, area_max=s.valve.area_max, dt=s.control.step, mass=s.nominal_mass,
            safe_area=safe, passive_area=s.passive.area, p01=r.p01, p02=r.p02, T01=r.T01, T02=r.T02,
            sensors=SensorKnowledge.from_scenario(s), actuator=s.nominal_actuator, substeps=s.control.substeps,
            tuning=s.controller.tuning,
        )


@dataclass(frozen=True)
class StepCommand:
    """A controller's answer to one sample: the valve command and its internal signals."""

    command: ValveCommand
    stage: str = "rest"
    a_opt: float = math.nan
    """KOC acceleration target (Eq. 30), m/s² (negative = deceleration)."""
    dF: float = math.nan
    """Identified force difference F_ext - F_dist (Eq. 38), N."""
    a_pred: float = math.nan
    """Predicted acceleration at the end of the step, m/s²."""
    compute_s: float = 0.0
    fault: str = ""
    """Non-empty when the controller fell back to the safe valve setting, saying why."""
    A_act_pred: float = math.nan
    """Actual valve opening predicted for the end of the coming step (after dead time and lag), m²."""
    M_eq: float = math.nan
    """Equivalent mass the controller works with (identified online when `controller.mass: unknown`), kg."""
    notes: tuple[str, ...] = ()
    """Conditions worth a diagnostic this step (e.g. a saturated pressure channel bridged by the model)."""


step_command = unchecked_constructor(StepCommand)
"""`StepCommand` with every field named, without the dataclass ``__init__`` (the hot path)."""
_valve_command = unchecked_constructor(ValveCommand)


def valve_command(profile: tuple[float, ...], step: int) -> ValveCommand:
    """`ValveCommand(profile, step)` without the dataclass ``__init__`` when the profile is non-empty and
    finite (what its ``__post_init__`` checks: one non-finite sample makes the sum non-finite); else the
    checked constructor, which raises `CommandError`."""
    if profile and math.isfinite(sum(profile)):
        return _valve_command(profile=profile, step=step)  # type: ignore[no-any-return]
    return ValveCommand(profile, step)


class Controller(Protocol):
    """One control law. `step` is called once per control step with that step's sensor sample."""

    name: str

    def reset(self) -> None: ...

    def step(self, sample: SensorSample) -> StepCommand: ...


def bad_fields(sample: SensorSample, required: tuple[str, ...]) -> list[str]:
    """Names of the required sensor fields that are missing or not finite."""
    return [f for f in required if not math.isfinite(getattr(sample, f))]


class PassiveController:
    """Baseline: one constant valve area for the whole run."""

    name = "passive"

    def __init__(self, cfg: ControllerConfig, area: float | None = None) -> None:
        self.cfg = cfg
        self.area = cfg.passive_area if area is None else area

    def reset(self) -> None:
        pass

    def step(self, sample: SensorSample) -> StepCommand:
        a = min(max(self.area, self.cfg.area_min), self.cfg.area_max)
        return StepCommand(ValveCommand.constant(a, sample.step), stage=Stage.PASSIVE, A_act_pred=a)
