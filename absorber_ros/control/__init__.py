"""Controllers: the IPC strategies and the baselines, selectable by name."""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable

from ..errors import ScenarioError
from ..params import Scenario
from .base import STAGES, Controller, ControllerConfig, PassiveController, StepCommand

ControllerFactory = Callable[[ControllerConfig], Controller]

_REGISTRY: dict[str, ControllerFactory] = {
    "passive": PassiveController,
}


def register(name: str, factory: ControllerFactory) -> None:
    """Make a controller selectable by `name`."""
    _REGISTRY[name] = factory


def _load_builtin() -> None:
    if importlib.util.find_spec(f"{__name__}.strategies") is not None:
        importlib.import_module(f"{__name__}.strategies")  # registers the IPC strategies and AIA


def controller_names() -> tuple[str, ...]:
    _load_builtin()
    return tuple(_REGISTRY)


def make_controller(name: str, scenario: Scenario, cfg: ControllerConfig | None = None) -> Controller:
    """Build the controller `name` for `scenario`; it only sees the `ControllerConfig`, never the truth."""
    _load_builtin()
    if name not in _REGISTRY:
        raise ScenarioError("controller.strategy", f"{name!r} is not one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name](cfg or ControllerConfig.from_scenario(scenario))


__all__ = [
    "STAGES", "Controller", "ControllerConfig", "PassiveController", "StepCommand", "controller_names",
    "make_controller", "register",
]
