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
import sys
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
_TAGS: dict[str, frozenset[str]] = {}
_PLUGINS_LOADED: set[str] = set()
_PLUGIN_ERRORS: dict[str, str] = {}
ENV = "ABSORBER_CONTROLLERS"
ENTRY_POINTS = "absorber_ros.controllers"
TAGS = ("paper", "baseline", "variant", "reference")
"""`paper`: the paper's strategies (Table 1); `baseline`: passive and AIA; `variant`: other IPC
versions; `reference`: a different control approach to compare with (NMPC)."""


def register(name: str, factory: ControllerFactory | None = None, tags: tuple[str, ...] = ("variant",)
             ) -> Callable[[F], F] | None:
    """Make a controller selectable by `name`; without `factory`, a decorator. `tags` group it (`TAGS`)."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"strategy name {name!r} must be letters, digits and underscores")
    bad = set(tags) - set(TAGS)
    if bad:
        raise ValueError(f"tags {sorted(bad)} are not among {', '.join(TAGS)}")

    def deco(f: F) -> F:
        _REGISTRY[name] = f
        _TAGS[name] = frozenset(tags)
        return f

    if factory is not None:
        deco(factory)  # type: ignore[arg-type]
        return None
    return deco


def unregister(name: str) -> None:
    """Remove `name` (tests that register a strategy of their own clean up with this)."""
    _REGISTRY.pop(name, None)
    _TAGS.pop(name, None)


def _load_plugins() -> None:
    """Import the modules named in ABSORBER_CONTROLLERS and the entry points, once each. A module that
    fails is reported on stderr (once) and left out; asking for its strategy names the failure."""
    for mod in filter(None, (m.strip() for m in os.environ.get(ENV, "").split(","))):
        if mod not in _PLUGINS_LOADED:
            _PLUGINS_LOADED.add(mod)
            try:
                importlib.import_module(mod)
            except Exception as exc:  # a broken plugin must not take the CLI down with a traceback
                _PLUGIN_ERRORS[mod] = f"{type(exc).__name__}: {exc}"
                print(f"absorber: {ENV}: cannot import controller module {mod!r}: {_PLUGIN_ERRORS[mod]}",
                      file=sys.stderr)
    if ENTRY_POINTS not in _PLUGINS_LOADED:
        _PLUGINS_LOADED.add(ENTRY_POINTS)
        for ep in entry_points(group=ENTRY_POINTS):
            try:
                ep.load()
            except Exception as exc:
                _PLUGIN_ERRORS[ep.value] = f"{type(exc).__name__}: {exc}"
                print(f"absorber: entry point {ep.name!r}: {_PLUGIN_ERRORS[ep.value]}", file=sys.stderr)


def controller_names(tag: str | None = None) -> tuple[str, ...]:
    """Every registered strategy in registration order, or those tagged `tag`."""
    _load_plugins()
    if tag is not None and tag not in TAGS:
        raise ValueError(f"tag {tag!r} is not one of {', '.join(TAGS)}")
    return tuple(n for n in _REGISTRY if tag is None or tag in _TAGS[n])


def make_controller(name: str, scenario: Scenario, cfg: ControllerConfig | None = None) -> Controller:
    """Build the controller `name` for `scenario`; it only sees the `ControllerConfig`, never the truth."""
    from .base import ControllerConfig

    _load_plugins()
    if name not in _REGISTRY:
        why = "".join(f"; {ENV} module {m!r} failed: {e}" for m, e in _PLUGIN_ERRORS.items())
        raise ScenarioError("controller.strategy", f"{name!r} is not one of {', '.join(_REGISTRY)}{why}")
    return _REGISTRY[name](cfg or ControllerConfig.from_scenario(scenario))
