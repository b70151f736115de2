"""The user force law of ``disturbance.custom``, checked where it is loaded.

`physics.model.load_force_law("module:function")` returns a `CheckedForceLaw`: a function that
cannot be called as f(t, u, v) is refused at load; every call that raises, returns
something that is not a number, or a non-finite or absurd force (|F| > `FORCE_LIMIT`) raises
`ForceLawError` naming the function and the simulated time. The plant kernel and the oracle's
integration (their Python copies) call the same checked object, so a bad law stops a run at its first bad value instead
of integrating NaN.
"""

from __future__ import annotations

import inspect
import math
import numbers
from collections.abc import Callable

from .errors import ScenarioError

KEY = "disturbance.custom"
FORCE_LIMIT = 1e9
"""N; |F_custom| above this is refused (a gigNewton, ~10⁵ t-force: beyond any rig)."""

ForceLaw = Callable[[float, float, float], float]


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
