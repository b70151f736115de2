"""The one list of controller strategies: name -> factory.

A strategy is a class (or function) taking a `ControllerConfig` and returning a `Controller`,
registered with `register("name", Factory)` (or as a decorator, `@register("name")`). The CLI
(`--controller`), the controller node's `strategy` parameter, `compare`, the benchmarks and the
campaign tool all read `controller_names()`. Strategies outside this package are picked up from
the modules named in ``ABSORBER_CONTROLLERS`` (comma-separated, imported on first use, also by the
nodes' processes) and from the ``absorber_ros.controllers`` entry-point group.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, TypeVar

from ..errors import ScenarioError

if TYPE_CHECKING:
    from ..params import Scenario
    from .base import Controller, ControllerConfig

ControllerFactory = Callable[["ControllerConfig"], "Controller"]
F = TypeVar("F", bound=ControllerFactory)

_REGISTRY: dict[str, ControllerFactory] = {}
_PLUGINS_LOADED: set[str] = set()
ENV = "ABSORBER_CONTROLLERS"
ENTRY_POINTS = "absorber_ros.controllers"


def register(name: str, factory: ControllerFactory | None = None) -> Callable[[F], F] | None:
    """Make a controller selectable by `name`; without `factory`, a decorator."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"strategy name {name!r} must be letters, digits and underscores")
    if factory is not None:
        _REGISTRY[name] = factory
        return None

    def deco(f: F) -> F:
        _REGISTRY[name] = f
        return f

    return deco


def unregister(name: str) -> None:
    """Remove `name` (tests that register a strategy of their own clean up with this)."""
    _REGISTRY.pop(name, None)


def _load_plugins() -> None:
    for mod in filter(None, (m.strip() for m in os.environ.get(ENV, "").split(","))):
        if mod not in _PLUGINS_LOADED:
            _PLUGINS_LOADED.add(mod)
            try:
                importlib.import_module(mod)
            except ImportError as exc:
                raise ScenarioError(ENV, f"cannot import controller module {mod!r}: {exc}") from exc
    if ENTRY_POINTS not in _PLUGINS_LOADED:
        _PLUGINS_LOADED.add(ENTRY_POINTS)
        for ep in entry_points(group=ENTRY_POINTS):
            ep.load()


def controller_names() -> tuple[str, ...]:
    """Every registered strategy, in registration order."""
    _load_plugins()
    return tuple(_REGISTRY)


def make_controller(name: str, scenario: Scenario, cfg: ControllerConfig | None = None) -> Controller:
    """Build the controller `name` for `scenario`; it only sees the `ControllerConfig`, never the truth."""
    from .base import ControllerConfig

    _load_plugins()
    if name not in _REGISTRY:
        raise ScenarioError("controller.strategy", f"{name!r} is not one of {', '.join(_REGISTRY)}")
    return _REGISTRY[name](cfg or ControllerConfig.from_scenario(scenario))
