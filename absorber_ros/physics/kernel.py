"""The two copies of `_kernel`: plain Python (`py`) and numba-compiled (`jit`, when numba is installed).

Both execute the same source. The compiled copy is used unless numba is missing, the environment
sets ``ABSORBER_JIT=0``, or the scenario has a user force law (which only the Python copy can call).
"""

from __future__ import annotations

import importlib.util
import inspect
import math
import os
import sys
from collections.abc import Mapping, Sequence
from types import ModuleType

import numpy as np

from ..params import Scenario
from . import _closed_valve as _closed_valve_py
from . import _kernel as py
from .gas import GasConstants
from .records import import_numba, register_jit


def own_functions(src: ModuleType) -> tuple[str, ...]:
    """Every function module `src` defines itself (not those it imports): what `compiled_twin` compiles of it."""
    return tuple(n for n, f in vars(src).items() if inspect.isfunction(f) and f.__module__ == src.__name__)


_FUNCS = own_functions(py)
_CLOSED_VALVE_FUNCS = own_functions(_closed_valve_py)
_jit: ModuleType | None = None
_closed_valve_jit: ModuleType | None = None
_jit_error: str | None = None


def jit_unavailable() -> str | None:
    """Why the compiled copies are not used, or None when they are."""
    if os.environ.get("ABSORBER_JIT", "1") == "0":
        return "disabled by ABSORBER_JIT=0"
    if importlib.util.find_spec("numba") is None:
        return "numba is not installed"
    return None


def compiled_twin(src: ModuleType, funcs: Sequence[str], replace: Mapping[str, object] | None = None) -> ModuleType:
    """`src` loaded a second time, as ``<src>_jit``, with the names in `replace` swapped in and every
    function named in `funcs` compiled (``numba.njit(cache=True, nogil=True)``): one source, two copies."""
    import_numba()
    import numba

    name = src.__name__ + "_jit"
    spec = importlib.util.spec_from_file_location(name, src.__file__)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    mod.__dict__.update(replace or {})
    for fn in funcs:
        setattr(mod, fn, numba.njit(cache=True, nogil=True)(getattr(mod, fn)))
    return mod


def compiled() -> ModuleType | None:
    """The compiled copy of `_kernel` (built on first use), or None when `jit_unavailable`."""
    global _jit, _jit_error
    if _jit is not None or _jit_error is not None:
        return _jit
    _jit_error = jit_unavailable()
    if _jit_error is not None:
        return None

    def zero(t: float, u: float, v: float, law: None) -> float:
        return 0.0

    register_jit()
    _jit = compiled_twin(py, _FUNCS, {"custom_force": zero})
    return _jit


def kernel(custom: bool = False) -> ModuleType:
    """The copy to run: compiled unless unavailable or a user force law needs the Python one."""
    if not custom:
        mod = compiled()
        if mod is not None:
            return mod
    return py


def closed_valve(custom: bool = False) -> ModuleType:
    """The copy of `_closed_valve` (the oracle's integration) to run, as `kernel(custom)` picks the plant's: the
    compiled one calls the compiled plant kernel's functions (`rk4_k`, `rhs_into` ...) where it imports them."""
    global _closed_valve_jit
    plant = kernel(custom)
    if plant is py:
        return _closed_valve_py
    if _closed_valve_jit is None:
        plant_funcs = {n: getattr(plant, n) for n in _FUNCS if vars(_closed_valve_py).get(n) is getattr(py, n)}
        _closed_valve_jit = compiled_twin(_closed_valve_py, _CLOSED_VALVE_FUNCS, plant_funcs)
    return _closed_valve_jit


COMPILE_NOTE = "compiling the plant and controller kernels, first run only, about 30 s"
"""The one line a first run (numba's cache empty or stale) prints before the kernels compile."""


def uncached(mods: Sequence[ModuleType], funcs: Sequence[Sequence[str]]) -> list[str]:
    """The functions of the compiled copies `mods` (names `funcs`) that numba's cache holds no valid entry
    for: they compile on first use. Read from numba's cache index (its private `FunctionCache`); a function
    whose cache cannot be read counts as cached (no false alarm)."""
    out = []
    for mod, names in zip(mods, funcs, strict=True):
        for fn in names:
            try:
                index = getattr(mod, fn)._cache._cache_file._load_index()
            except Exception:  # numba's private cache API moved: say nothing rather than something wrong
                continue
            if not index:
                out.append(f"{mod.__name__}.{fn}")
    return out


COLD_SHARE = 0.5
"""A compiled copy is cold when at least this share of its functions has no cache entry (a fresh install or
an edited source: all of them; a warm one lacks only those no run has called yet, e.g. the oracle's)."""


def cold_copy(mod: ModuleType | None, funcs: Sequence[str]) -> bool:
    return mod is not None and bool(funcs) and len(uncached([mod], [funcs])) >= COLD_SHARE * len(funcs)


def cold() -> bool:
    """Whether the plant kernel's compiled copy will compile (not load from numba's cache) on first use."""
    return cold_copy(compiled(), _FUNCS)


def jit_status() -> str:
    return "numba" if compiled() is not None else f"python ({_jit_error})"


def unrefined(P: np.ndarray) -> np.ndarray:
    """`P` with the near-q = 1 sub-step refinement off: a cheaper, slightly less accurate integration
    (passive tuning uses it to find where to look, then decides with `P`)."""
    Q = P.copy()
    py.PLANT.fields_of(Q[:py.P_PULSE0])["split"] = 1.0
    return Q


ACTUATORS = {"ideal": 0.0, "lag": 1.0, "rate": 2.0}
FINE_RATIO = 0.02
"""Sub-steps where |p1 - p2| < 2 % of the larger pressure are refined (flow near q = 1)."""
FINE_SPLIT = 32


def pack(s: Scenario) -> np.ndarray:
    """The parameter array P of `_kernel` for scenario `s` (times measured from the impact)."""
    g = GasConstants.of(s.gas.R, s.gas.kappa)
    r, d, lk, ht, act = s.rig, s.disturbance, s.leakage, s.heat, s.valve.actuator
    sec = s.impact.second
    head = py.PLANT.new(
        False, R=g.R, cv=g.cv, cp=g.cp, qcr=g.q_cr, cpsi=g.c_psi, e1=g.e1, e2=g.e2, psimax=g.psi_max, A1=r.A1, A2=r.A2,
        h01=r.h01, h02=r.h02, k=d.stiffness, c=d.damping, fc=d.friction, veps=d.friction_velocity, shi=r.stop_high,
        slo=r.stop_low, ks=r.stop_stiffness, cs=r.stop_damping, lb=lk.area_between, la=lk.area_atmosphere,
        patm=lk.p_atm, tatm=lk.T_atm, heat=ht.coefficient, tw=ht.wall_temperature,
        per1=2.0 * math.sqrt(math.pi * r.A1), per2=2.0 * math.sqrt(math.pi * r.A2), act=ACTUATORS[act.model],
        tau=act.time_constant, rate=act.rate_limit, leakt=lk.time,
        hasleak=1.0 if (lk.area_between > 0.0 or lk.area_atmosphere > 0.0) else 0.0,
        sect=sec.time if sec is not None else -1.0, secm=sec.mass if sec is not None else 0.0,
        secv=sec.velocity if sec is not None else 0.0, fine=FINE_RATIO, split=float(FINE_SPLIT),
        npulse=float(len(s.impact.pulses)))
    vals = head.tolist()
    for p in s.impact.pulses:
        vals += [p.time, p.duration, p.force, 1.0 if p.shape == "half_sine" else 0.0]
    return np.array(vals, dtype=float)
