"""The two copies of `control/_kernel`: plain Python (`py`) and numba-compiled (`jit`), as for the plant.

Both execute the same source (the house way, `physics/kernel.py`). The compiled copy is used unless
numba is missing or the environment sets ``ABSORBER_JIT=0``; it calls the plant kernel's compiled
valve law.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING, Any

from ..physics import kernel as _plant_kernel
from ..physics.records import register_jit
from . import _kernel as py

if TYPE_CHECKING:
    from ..params import Scenario

JIT_OWN = ("clock_k",)
"""What the compiled copy takes from `_clock_jit` instead (the clock, which numba reads through the interpreter)."""
_FUNCS = tuple(f for f in _plant_kernel.own_functions(py) if f not in JIT_OWN)
"""Every function `_kernel` defines that its compiled copy compiles (its imports, the plant's valve law and
step, are the plant kernel's own)."""
PLANT_FUNCS = tuple(n for n in _plant_kernel.own_functions(_plant_kernel.py) if vars(py).get(n) is getattr(
    _plant_kernel.py, n))
"""What `_kernel` imports from the plant's kernel, which the compiled copy takes compiled (the valve law, a command's
opening, the plant's step, the run loop's trace row and stop rule): read from its imports, not listed."""
_jit: ModuleType | None = None
_tried = False


def _load_jit() -> ModuleType | None:
    """The compiled copy of `_kernel` (`physics.kernel.compiled_twin`), calling the plant kernel's compiled
    valve law; None when the plant's kernel is not compiled (``ABSORBER_JIT=0``, numba missing)."""
    global _jit, _tried
    if _tried:
        return _jit
    _tried = True
    plant = _plant_kernel.compiled()
    if plant is None:
        return None
    import warnings

    from numba.core.errors import NumbaWarning

    from . import _clock_jit

    # `ipc_span_k` reads the clock in object mode: numba says, at its compilation, that this takes the interpreter
    warnings.filterwarnings("ignore", "Code running in object mode won't allow parallel execution", NumbaWarning)
    own = {n: getattr(_clock_jit, n) for n in JIT_OWN}
    register_jit()  # the records by name (`physics.records.view_k`)
    _jit = _plant_kernel.compiled_twin(py, _FUNCS, {**{n: getattr(plant, n) for n in PLANT_FUNCS}, **own})
    return _jit


def cold() -> bool:
    """Whether the plant's or this kernel's compiled copy compiles (numba's cache empty or stale) on first
    use: a first run then prints `physics.kernel.COMPILE_NOTE`."""
    return _plant_kernel.cold() or _plant_kernel.cold_copy(_load_jit(), _FUNCS)


WARM_SCENARIOS = ("default", "noisy", "realistic")
"""The shipped scenarios whose runs take every path into the kernel a strategy has: ideal sensors (the one-call
step and the in-process spans), noisy ones (the observer: the general path through the blocks), and latency with
a lagging, dead-time actuator (the bridge, the dead-time prediction, the actuator's windows)."""


def warm_strategies() -> dict[tuple[type, object], str]:
    """One registered strategy per controller class and kernel correction that does kernel work
    (`ControllerFrame.kernel_work`): variants of one class differ in their constants only, which the kernel
    takes as numbers (one compiled signature). Derived from the registry: a strategy added there is warmed."""
    from ..scenario_file import load_scenario
    from .registry import controller_names, make_controller

    names = controller_names()
    if names in _WARM:
        return _WARM[names]
    s = load_scenario("default")
    out: dict[tuple[type, object], str] = {}
    for name in names:
        try:
            ctrl = make_controller(name, s)
        except Exception:  # noqa: BLE001 - a strategy that cannot be built here (an extra missing) has none to warm
            continue
        work = getattr(ctrl, "kernel_work", None)
        if work is not None and work():
            out.setdefault((type(ctrl), getattr(ctrl, "KIND", None)), name)
    _WARM[names] = out
    return out


_WARM: dict[tuple[str, ...], dict[tuple[type, object], str]] = {}
"""`warm_strategies` by the registry's names (a node warms up at every configure: the strategies are built once)."""


def warm_up(run: tuple[Scenario, str] | None = None) -> float:
    """Build (or load from numba's cache) every kernel signature a strategy calls step by step, now and not on the
    first steps after an impact, where a controller in realtime mode would miss its deadlines: each of
    `warm_strategies` on each of `WARM_SCENARIOS` for one impact on the plant (`_drive`). Derived from the registry
    and the runs themselves, so nothing is listed twice. (`ipc_span_k`, the in-process loop's many steps in one call,
    compiles on its first run.) Given `run` (a scenario and a strategy's name, a node's own), only that strategy on
    that scenario: the paths its run takes, at a tenth of the cost. The wall seconds it took (the plain-Python copy:
    the runs only)."""
    import time

    from ..scenario_file import load_scenario
    from .registry import make_controller

    t0 = time.perf_counter()
    if run is not None:
        s, name = run
        ctrl = make_controller(name, s)
        work = getattr(ctrl, "kernel_work", None)
        if work is not None and work():
            _drive(s, ctrl)
        return time.perf_counter() - t0
    names = warm_strategies().values()
    for scen in WARM_SCENARIOS:
        s = load_scenario(scen)
        for name in names:
            _drive(s, make_controller(name, s))
    return time.perf_counter() - t0


def _drive(s: Scenario, ctrl: Any) -> None:
    """`ctrl` on the plant of `s` from rest through the impact until the object has stopped and a few steps more
    (every path a run's steps take into the kernel: the onset, the moving steps, the stop), its commands applied,
    nothing recorded (no trace, no summary: the run loop's are `impact_run.ImpactRun`'s)."""
    import numpy as np

    from ..physics import Plant

    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    ctrl.reset()
    res = plant.initial(rng)
    after = -1
    for _ in range(plant.impact_step + int(s.control.duration_max / s.control.step)):
        res = plant.step(res.state, ctrl.step(res.sample).command, rng)
        if after < 0 and res.truth.impacted and res.truth.v <= 0.0:
            after = 0
        if after >= 0:
            after += 1
            if after > WARM_AFTER_STOP:
                break


WARM_AFTER_STOP = 20
"""Steps `_drive` takes after the stop (the strategies' opening after the stop)."""


def kernel() -> ModuleType:
    """The copy to run: compiled unless unavailable."""
    mod = _load_jit()
    return mod if mod is not None else py


class KernelUser:
    """Holds the kernel module in the attribute named `KERNEL_ATTR`; picklable and deep-copyable: the
    module is left out and looked up again (`kernel()`) on the way back."""

    KERNEL_ATTR = "_K"

    def __getstate__(self) -> dict:
        d = self.__dict__.copy()
        d.pop(self.KERNEL_ATTR, None)
        return d

    def __setstate__(self, d: dict) -> None:
        self.__dict__.update(d)
        setattr(self, self.KERNEL_ATTR, kernel())


def jit_status() -> str:
    """'numba', or 'python (why)' (the same reason as the plant kernel's)."""
    return "numba" if _load_jit() is not None else _plant_kernel.jit_status()
