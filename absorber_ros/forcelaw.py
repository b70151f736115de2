"""The user force law of ``disturbance.custom``, checked where it is loaded.

`physics.model.load_force_law("module:function")` returns a `CheckedForceLaw`: a function that
cannot be called as f(t, u, v) is refused at load; every call that raises, returns
something that is not a number, or a non-finite or absurd force (|F| > `FORCE_LIMIT`) raises
`ForceLawError` naming the function and the simulated time. The plant kernel and the oracle's
integration (their Python copies) call the same checked object, so a bad law stops a run at its first bad value instead
of integrating NaN.

A force law names code (importing its module runs the module's top level), so it is chosen where the
user launches the run (``--set``, a scenario file, the nodes' ``overrides`` or parameter file), never
by a message: over ROS at run time (``ros2 param set``) only a law registered as an entry point in the
group `ENTRY_POINTS` by an installed package may be set (`runtime_change_refusal`).
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable
from importlib.metadata import entry_points

from .errors import ScenarioError

KEY = "disturbance.custom"
FORCE_LIMIT = 1e9
"""N; |F_custom| above this is refused (a gigNewton, ~10⁵ t-force: beyond any rig)."""

ForceLaw = Callable[[float, float, float], float]
ENTRY_POINTS = "absorber_ros.force_laws"
"""Entry-point group of force laws that may be set at run time (value ``module:function``)."""


def registered_force_laws() -> dict[str, str]:
    """name -> ``module:function`` of the force laws installed packages register (`ENTRY_POINTS`)."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINTS)}


def runtime_change_refusal(value: object, current: object) -> str | None:
    """Why `disturbance.custom` may not become `value` at run time (None: it may): unchanged, unset, or the
    ``module:function`` of a registered law (then checked as ``--set`` checks it, when the scenario is built)."""
    if value == current or value in ("", None):
        return None
    laws = registered_force_laws()
    if value in laws.values():
        return None
    known = ", ".join(f"{n} ({v})" for n, v in sorted(laws.items())) or "none installed"
    return (f"{value!r} names code (importing it runs that module): not settable at run time over ROS. Set it "
            f"where the run is launched (--set {KEY}=..., a scenario file, the node's `overrides` or parameter "
            f"file), or register it as an entry point in the group {ENTRY_POINTS!r} (registered: {known})")


class ForceLawError(ScenarioError):
    """The user force law cannot be loaded, or returned/raised something unusable at time `t`."""

    def __init__(self, spec: str, message: str, t: float | None = None) -> None:
        self.spec = spec
        self.t = t
        where = "" if t is None else f" at t = {t * 1e3:.6g} ms from the impact"
        super().__init__(KEY, f"{spec!r}{where}: {message}")


class CheckedForceLaw:
    """`fn(t, u, v) -> N` that raises `ForceLawError` instead of returning garbage."""

    __slots__ = ("fn", "spec")

    def __init__(self, fn: ForceLaw, spec: str) -> None:
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError):
            sig = None  # a builtin without an introspectable signature: checked at the first call
        if sig is not None:
            try:
                sig.bind(0.0, 0.0, 0.0)
            except TypeError as exc:
                raise ForceLawError(spec, f"has the signature {sig}, but is called as f(t, u, v) ({exc})") from None
        self.fn = fn
        self.spec = spec

    def __call__(self, t: float, u: float, v: float) -> float:
        try:
            f = self.fn(t, u, v)
        except ForceLawError:
            raise
        except Exception as exc:
            raise ForceLawError(self.spec, f"raised {type(exc).__name__}: {exc} (u = {u:.6g} m, v = {v:.6g} m/s)",
                                t) from exc
        if isinstance(f, bool) or not isinstance(f, numbers.Real):
            raise ForceLawError(self.spec, f"returned {f!r} ({type(f).__name__}); a force law returns one number (N)",
                                t)
        f = float(f)
        if not math.isfinite(f) or abs(f) > FORCE_LIMIT:
            raise ForceLawError(self.spec, f"returned {f!r} N (u = {u:.6g} m, v = {v:.6g} m/s); allowed a finite "
                                           f"force in [-{FORCE_LIMIT:g}, {FORCE_LIMIT:g}] N", t)
        return f

    def __repr__(self) -> str:
        return f"CheckedForceLaw({self.spec!r})"
