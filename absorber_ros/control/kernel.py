"""The two copies of `control/_kernel`: plain Python (`py`) and numba-compiled (`jit`), as for the plant.

Both execute the same source (the house way, `physics/kernel.py`). The compiled copy is used unless
numba is missing or the environment sets ``ABSORBER_JIT=0``; it calls the plant kernel's compiled
valve law.
"""

from __future__ import annotations

import importlib.util
import inspect
import sys
from types import ModuleType

from ..physics import kernel as _plant_kernel
from . import _kernel as py

_FUNCS = tuple(n for n, f in vars(py).items() if inspect.isfunction(f) and f.__module__ == py.__name__)
"""Every function `_kernel` defines (its imports, the plant's valve law, are the plant kernel's own)."""
_jit: ModuleType | None = None
_tried = False
RETYPE: tuple[type[Exception], ...] = ()
"""What the compiled copy raises for arguments it cannot type (a tuple mixing ints and floats):
retry with floats."""


def _load_jit() -> ModuleType | None:
    """Load `_kernel.py` a second time as `absorber_ros.control._kernel_jit` with every function jitted."""
    global _jit, _tried, RETYPE
    if _tried:
        return _jit
    _tried = True
    plant = _plant_kernel._load_jit()  # honours ABSORBER_JIT=0 and a missing numba
    if plant is None:
        return None
    import numba
    from numba.core.errors import TypingError

    name = __name__.rsplit(".", 1)[0] + "._kernel_jit"
    spec = importlib.util.spec_from_file_location(name, py.__file__)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    mod.__dict__["flow_k"] = plant.flow_k
    mod.__dict__["psi_k"] = plant.psi_k
    for fn in _FUNCS:
        setattr(mod, fn, numba.njit(cache=True, nogil=True)(getattr(mod, fn)))
    _jit = mod
    RETYPE = (TypingError,)
    return mod


def kernel() -> ModuleType:
    """The copy to run: compiled unless unavailable."""
    mod = _load_jit()
    return mod if mod is not None else py


def jit_status() -> str:
    return "numba" if _load_jit() is not None else f"python ({_plant_kernel.jit_status()})"
