"""The controller's nominal valve actuator: dead time, then an ideal, lag or rate-limited opening.

The same discrete law as the plant's kernel (`physics/_kernel.step_k`): the command is delayed by
the dead time and clipped; within each RK4 sub-step of length h the actuator moves towards the
target at the sub-step's middle, a lag as ``A + (A_tgt - A)(1 - e^{-t/τ})``, a rate limit as
``A + clip(A_tgt - A, ±r t)``. The controller runs it on its own command history (open loop: the
valve's position is not measured) to know the actual opening over the coming steps
(docs/control.md, "Actuator-aware prediction").
"""

from __future__ import annotations

import math
from collections import deque
from operator import mul

import numpy as np

from ..params import ActuatorParams
from ..physics.kernel import ACTUATORS
from ..physics.plant import ValveCommand
from . import _kernel
from .kernel import KernelUser, kernel

IDEAL, LAG, RATE = (int(ACTUATORS[k]) for k in ("ideal", "lag", "rate"))


class Actuator(KernelUser):
    """Actual valve opening from the commands sent, for a controller with step `dt`.

    `n_sub` sub-steps per control step (the plant's `control.substeps`): a step's actual opening is
    returned as its 2 n_sub + 1 samples at the half sub-steps, the points the plant's RK4 uses.
    """

    def __init__(self, act: ActuatorParams, dt: float, lo: float, hi: float, n_sub: int = 2) -> None:
        self.kind = int(ACTUATORS[act.model])
        self.tau = act.time_constant
        self.rate = act.rate_limit
        self.dead_steps = act.dead_time / dt
        self.dt = dt
        self.lo, self.hi = lo, hi
        self.n_sub = max(int(n_sub), 1)
        self.ideal = self.kind == IDEAL and self.dead_steps <= 0.0
        """True when the actual opening is the command itself (nothing to predict or invert)."""
        keep = int(math.ceil(self.dead_steps)) + 3
        self.history: deque[tuple[int, ValveCommand]] = deque(maxlen=keep)
        self.dead_whole = self.dead_steps == int(self.dead_steps)
        """Whether the dead time is a whole number of steps (then one command covers each step)."""
        self.dead_int = int(self.dead_steps)
        self.whole_windows = self.dead_whole and self.kind != IDEAL
        """Whether a whole step's `window` is `step_window` (whole dead steps, a lag or a rate limit)."""
        n = self.n_sub
        self._e_step = math.exp(-0.5 * (self.dt / n) / self.tau) if self.kind == LAG else 0.0
        """The lag's decay over half a sub-step of a whole step (the same expression as `window`'s)."""
        self._slopes: dict[int, tuple[tuple[float, ...], float]] = {}
        """`invert`'s least-squares weights and their sum of squares, by the number of samples."""
        self._mid = tuple((2 * j + 1) / (2 * n) for j in range(n))
        """A whole step's sub-step middles as fractions of the step."""
        self._K = kernel()
        self.reset()

    @property
    def delay(self) -> float:
        """Dead time, s."""
        return self.dead_steps * self.dt

    def reset(self, area: float | None = None) -> None:
        """Valve at rest at `area` (default its minimum), no command sent yet."""
        a0 = self.lo if area is None else area
        self.history.clear()
        self.history.append((-(10**9), ValveCommand.constant(a0)))
        self._windows: dict[tuple[int, float], tuple[float, ...]] = {}
        """`step_window`'s answers by (step, opening at its start), kept while the command they read stays
        the one acting (pushes in step order cannot change it)."""
        self._last_push = -(10**9)
        self.area = a0
        """Actual opening at the start of the next step to be `advance`d."""

    def push(self, step: int, cmd: ValveCommand) -> None:
        """Record the command sent at `step`."""
        if step <= self._last_push:
            self._windows.clear()
        self._last_push = step
        self.history.append((step, cmd))

    def _command_at(self, k: int) -> ValveCommand:
        """The command acting over step `k` (the latest sent at or before it)."""
        for k_step, c in reversed(self.history):
            if k_step <= k:
                return c
        return self.history[0][1]

    def target(self, t: float, step: int) -> float:
        """Commanded opening at time `t` (s) during `step`, after the dead time, clipped (the plant's `_target`)."""
        lo, hi = self.lo, self.hi
        if self.dead_steps <= 0.0:
            a = self.history[-1][1].at((t - step * self.dt) / self.dt)
            return lo if a < lo else (hi if a > hi else a)
        td = t / self.dt - self.dead_steps
        k = math.floor(td)
        for k_step, c in reversed(self.history):
            if k_step <= k:
                a = c.at(td - k_step)
                return lo if a < lo else (hi if a > hi else a)
        a = self.history[0][1].at(0.0)
        return lo if a < lo else (hi if a > hi else a)

    def window(self, area: float, step: int, start: float = 0.0, length: float = 1.0,
               n_sub: int | None = None) -> tuple[float, ...]:
        """Actual openings from `area` over [step + start, step + start + length] (in steps), at the half
        sub-steps (2 n + 1 samples, the plant's target times); the last one is the opening at the end."""
        if start == 0.0 and length == 1.0 and n_sub is None and self.whole_windows:
            return self.step_window(area, step)
        n = self.n_sub if n_sub is None else n_sub
        h = length * self.dt / n
        half = 0.5 * h
        t0 = step * self.dt if start == 0.0 else (step + start) * self.dt
        d = self.dead_steps
        if start == 0.0 and length == 1.0 and d == int(d):  # whole dead steps: one command covers the step
            lo, hi = self.lo, self.hi
            src = self._command_at(step - int(d))
            tg = [min(max(src.at(j / (2 * n)), lo), hi) for j in range(2 * n + 1)]
        else:
            tg = [self.target(t0 + j * half, step) for j in range(2 * n + 1)]
        kind = self.kind
        if kind == IDEAL:
            return tuple(tg)
        out = [area]
        a = area
        if kind == LAG:
            e = math.exp(-half / self.tau)
            for j in range(n):
                tgm = tg[2 * j + 1]
                am = tgm + (a - tgm) * e
                a = tgm + (a - tgm) * e * e
                out.append(am)
                out.append(a)
        else:
            dmax = self.rate * h
            for j in range(n):
                diff = tg[2 * j + 1] - a
                out.append(a + max(-0.5 * dmax, min(0.5 * dmax, diff)))
                a = a + max(-dmax, min(dmax, diff))
                out.append(a)
        return tuple(out)

    def step_window(self, area: float, step: int) -> tuple[float, ...]:
        """`window` over a whole step with whole dead steps, for a lag or a rate limit: one command covers
        the step, and only its values at the sub-step middles are needed (a lag's in `_kernel.lag_window_k`)."""
        key = (step, area)
        hit = self._windows.get(key)
        if hit is not None:  # the dead-time prediction asked for it a step ago
            return hit
        lo, hi = self.lo, self.hi
        k = step - self.dead_int
        src = self.history[0][1]
        for k_step, c in reversed(self.history):  # _command_at
            if k_step <= k:
                src = c
                break
        p = src.profile
        mids = self._mid
        if self.kind == LAG:
            K = self._K
            if len(mids) == 2:
                w = K.lag_window2_k(p, area, self._e_step, lo, hi, mids[0], mids[1])
            elif K is _kernel:
                out: list[float] = [0.0] * (2 * len(mids) + 1)
                K.lag_window_k(p, area, self._e_step, lo, hi, mids, out)
                w = tuple(out)
            else:
                arr = K.lag_window_k(p, area, self._e_step, lo, hi, mids, np.empty(2 * len(mids) + 1))
                w = tuple(arr.tolist())
        else:
            wl = [area]
            a = area
            dmax = self.rate * (self.dt / self.n_sub)
            at = _kernel.command_at  # ValveCommand.at
            for s in mids:
                tgm = at(p, s)
                diff = (lo if tgm < lo else (hi if tgm > hi else tgm)) - a
                wl.append(a + max(-0.5 * dmax, min(0.5 * dmax, diff)))
                a = a + max(-dmax, min(dmax, diff))
                wl.append(a)
            w = tuple(wl)
        if k <= self._last_push:  # the command it read is the one that acts
            if len(self._windows) >= 8:
                self._windows.clear()
            self._windows[key] = w
        return w

    def advance(self, step: int) -> tuple[float, ...]:
        """The actual opening over `step` (its command and the earlier ones pushed); moves `area` to its end."""
        w = self.step_window(self.area, step) if self.whole_windows else self.window(self.area, step)
        self.area = w[-1]
        return w

    def toward(self, area: float, target: float, t: float) -> float:
        """Actual opening `t` seconds after the command went to `target` from the opening `area` (dead time aside)."""
        if self.kind == LAG:
            return target + (area - target) * math.exp(-t / self.tau)
        if self.kind == RATE:
            d = self.rate * t
            return area + max(-d, min(d, target - area))
        return target

    def lead_time(self, area_from: float, area_to: float) -> float:
        """Time for the opening to go from `area_from` to `area_to` with the valve commanded fully open, s."""
        if area_to <= area_from:
            return 0.0
        if self.kind == LAG:
            span = self.hi - area_from
            if span <= 0.0:
                return 0.0
            f = (area_to - area_from) / span
            return -self.tau * math.log(1.0 - f) if f < 1.0 else math.inf
        if self.kind == RATE:
            return (area_to - area_from) / self.rate
        return 0.0

    def invert(self, required: tuple[float, ...] | list[float], area: float, gain: float,
               rate_prev: float = 0.0, clip: bool = False) -> tuple[float, ...]:
        """Command that makes the actual opening follow `required` (samples over one step) from `area`.

        Lag: c = A_req + τ dA_req/dt + k (A_req(0) - A) (smoothed inversion, k = `gain`; dA_req/dt the
        least-squares slope of `required` over the step); rate limit:
        the required profile itself plus k (A_req(0) - A) (the limiter cannot be inverted, only fed
        early); ideal: `required`. `rate_prev` (m²/s) stands in for dA_req/dt of a one-sample profile.
        `clip`: the command clipped to the valve's range.
        """
        n = len(required)
        e0 = required[0] - area
        if self.kind == LAG:
            tau = self.tau
            if n == 1:
                c: tuple[float, ...] | list[float] = (required[0] + tau * rate_prev + gain * e0,)
            else:
                # least-squares slope over the step: the lag filters the shape inside one step anyway
                ls = self._slopes.get(n)
                if ls is None:
                    mid = 0.5 * (n - 1)
                    ls = self._slopes[n] = (tuple(j - mid for j in range(n)), sum((j - mid) ** 2 for j in range(n)))
                lead = tau * sum(map(mul, ls[0], required)) / ls[1] * (n - 1) / self.dt + gain * e0
                if clip:
                    lo, hi = self.lo, self.hi
                    return tuple([lo if b < lo else (hi if b > hi else b) for b in [a + lead for a in required]])
                return tuple([a + lead for a in required])
        elif self.kind == RATE:
            c = [a + gain * e0 for a in required]
        else:
            c = required
        if clip:
            lo, hi = self.lo, self.hi
            return tuple([lo if a < lo else (hi if a > hi else a) for a in c])
        return tuple(c)
