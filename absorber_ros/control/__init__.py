"""Controllers: the IPC strategies, their state estimator and the baselines, selectable by name.

Modules point one way: `base` (what a controller is told and answers) <- `blocks` (the IPC blocks)
<- `estimation`, `actuator` <- `strategies`, `nmpc`; `registry` holds the one list of strategies.
"""

from __future__ import annotations

from . import strategies as _strategies  # noqa: F401  (registers the IPC strategies and AIA)
from .base import STAGES, Controller, ControllerConfig, PassiveController, Stage, StepCommand
from .registry import controller_names, make_controller, register, unregister

try:
    from . import nmpc as _nmpc  # noqa: F401  (registers `nmpc` when CasADi is installed: extra [nmpc])
except ImportError:  # pragma: no cover - the optional extra is missing
    pass

__all__ = [
    "STAGES", "Controller", "ControllerConfig", "PassiveController", "Stage", "StepCommand", "controller_names",
    "make_controller", "register", "unregister",
]
