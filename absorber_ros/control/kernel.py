"""The two copies of `control/_kernel`: plain Python (`py`) and numba-compiled (`jit`), as for the plant.

Both execute the same source (the house way, `physics/kernel.py`). The compiled copy is used unless
numba is missing or the environment sets ``ABSORBER_JIT=0``; it calls the plant kernel's compiled
valve law.
"""

from __future__ import annotations

from types import ModuleType

from ..physics import kernel as _plant_kernel
from . import _kernel as py
from ._kernel import AT_COMMAND, AT_GIVEN, AT_SAMPLES

JIT_OWN = ("clock_k",)
"""What the compiled copy takes from `_clock_jit` instead (the clock, which numba reads through the interpreter)."""
_FUNCS = tuple(f for f in _plant_kernel.own_functions(py) if f not in JIT_OWN)
"""Every function `_kernel` defines that its compiled copy compiles (its imports, the plant's valve law and
step, are the plant kernel's own)."""
PLANT_FUNCS = ("flow_k", "area_k", "command_at", "advance_k")
"""What `_kernel` takes from the plant's kernel (the compiled copy takes the plant's compiled ones)."""
_jit: ModuleType | None = None
_tried = False
RETYPE: tuple[type[Exception], ...] = ()
"""What the compiled copy raises for arguments it cannot type (a tuple mixing ints and floats):
retry with floats."""


def _load_jit() -> ModuleType | None:
    """The compiled copy of `_kernel` (`physics.kernel.compiled_twin`), calling the plant kernel's compiled
    valve law; None when the plant's kernel is not compiled (``ABSORBER_JIT=0``, numba missing)."""
    global _jit, _tried, RETYPE
    if _tried:
        return _jit
    _tried = True
    plant = _plant_kernel.compiled()
    if plant is None:
        return None
    import warnings

    from numba.core.errors import NumbaWarning, TypingError

    from . import _clock_jit

    # `ipc_span_k` reads the clock in object mode: numba says, at its compilation, that this takes the interpreter
    warnings.filterwarnings("ignore", "Code running in object mode won't allow parallel execution", NumbaWarning)
    own = {n: getattr(_clock_jit, n) for n in JIT_OWN}
    _jit = _plant_kernel.compiled_twin(py, _FUNCS, {**{n: getattr(plant, n) for n in PLANT_FUNCS}, **own})
    RETYPE = (TypingError,)
    return _jit


def cold() -> bool:
    """Whether the plant's or this kernel's compiled copy compiles (numba's cache empty or stale) on first
    use: a first run then prints `physics.kernel.COMPILE_NOTE`."""
    return _plant_kernel.cold() or _plant_kernel.cold_copy(_load_jit(), _FUNCS)


PROFILE_LENGTHS = (1, 2, 3, 5, 11)
"""Command profiles `warm_up` builds the kernel for: constant, ramp, GIDP (3), a window of 2 sub-steps or
the curved families (5), two_stage (11); other lengths compile (or load from numba's cache) on first use."""


def warm_up(K: ModuleType | None = None) -> float:
    """Call every entry point of the kernel once with the argument types a controller passes, so that the
    compiled copy is built (or loaded from numba's cache: 0.6 s measured; about 9 s cold) now and not on
    the first steps after the impact, where a controller in realtime mode would miss its deadlines
    (loaded lazily, a run's entry points cost about 0.07 s, spread over its first moving steps).
    `K`: the copy (default the one `kernel()` runs). The wall seconds it took."""
    import math
    import time

    import numpy as np

    t0 = time.perf_counter()
    if K is None:
        K = kernel()
    C: tuple[float, ...] | np.ndarray = (1.2566e-3, 1.2566e-3, 6e-3, 9.4e-2, 1.4, 287.69, 287.69, 0.5283, 7.0,
                                         1.4286, 1.7143, 0.4842)
    if K is not py:
        C = np.array(C)  # as `blocks.StepModel.C`
    x = (0.03, 4.0, 4.0e5, 5.0e5, 2.0e-5, 1.6e-4, 20.0)  # u, v, p1, p2, m1, m2, dF
    u, v, p1, p2, m1, m2, dF = x
    for n in PROFILE_LENGTHS:
        prof = tuple(5e-6 + 1e-7 * j for j in range(n))
        for mode in (AT_COMMAND, AT_SAMPLES):
            K.integrate_k(C, 5.0, *x, prof, mode, 1e-4, 2)
        K.lag_window2_k(prof, 4e-6, 0.9, 0.0, 2e-5, 0.25, 0.75)
    w = (5e-6,) * 5
    K.integrate_k(C, 5.0, *x, w, AT_GIVEN, 1e-4, 2)
    for d in (1, 2, 3):
        K.delay_chain_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, (w,) * d, 1e-4, 0.0)
    K.lag_window_k(w[:3], 4e-6, 0.9, 0.0, 2e-5, (0.5,), np.empty(3))
    for n in (2, 4):
        K.sdp_given_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 1e-4, n, (5e-6,) * (3 * n))
        K.sdp_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 2e-5, 1e-4, n)
    K.rk4_from_k(C, 5.0, *x, u, v, m2, 5e-5, 5e-6, 5e-6, 5e-6)
    K.step_cost_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, 5e-6, -175.0, 1e-4, 4)
    K.fminbound_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 1e-4, 4, 0.0, 2e-5, 1e-9, 500)
    K.inverse_dynamics_k(C, 5.0, u, v, -150.0, p1, p2, m2, -150.0, -1e5, 0.0, v, u, np.array([0.0, 5e-5, 1e-4]))
    K.inverse_dynamics3_k(C, 5.0, u, v, -150.0, p1, p2, m2, -150.0, -1e5, 0.0, v, u, 0.0, 5e-5, 1e-4)
    K.inverse_dynamics5_k(C, 5.0, u, v, -150.0, p1, p2, m2, -150.0, -1e5, 0.0, v, u, 0.0, 2.5e-5, 5e-5, 7.5e-5, 1e-4)
    K.idp_kin_k(C, 5.0, u, v, -150.0, p1, p2, m2, -150.0, v, u, -1e5)  # kinematics families other than polynomials
    K.inverse_dynamics_exp_k(C, 5.0, u, v, -150.0, p1, p2, m2, -175.0, 25.0, 3e4, v, u, np.array([0.0, 5e-5, 1e-4]))
    grid = tuple(j / 10 for j in range(11))  # two_stage's default grid
    K.two_stage_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 2e-5, 1e-4, 4, grid, np.empty(11))
    K.idp_tail_k(C, 5.0, u, v, -150.0, p1, p2, m2, 0.3, 1e-4, grid, np.empty(11))
    for standard in (False, True):
        for bounded in (False, True):
            K.constant_valve_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 2e-5, 1e-4, 0.0, 2e-5, standard,
                               bounded)
    K.sodp_bounded_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 1e-4, 5e-6, 0.0, 2e-5, 1e-9)
    K.sodp_linear_k(C, 5.0, u, v, -150.0, p1, p2, m1, m2, dF, -175.0, 1e-4, 0.0, 2e-5)
    K.aia_schedule_k(C, 5.0, u, v, -150.0, p1, p2, m2, -150.0, 0.0, 0.0, v, u, 1e-4, 1e-3, 1e-4,
                     (0.0, 0.25, 0.5, 0.75, 1.0), 0.0, 2e-5, np.empty((2, 5)))  # AIA's default grid
    P = (1e-10, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 10.0, 0.0, 1e6)
    K.kf_step_k(u, v, dF, 0.0, P, 1e-4, 5.0, 100.0, 120.0, 1e-18, 1e-10, 1.0, 1.0, True, u, 1e-10, True, 25.0, 4.0)
    K.kf_update_k(0, u, 1e-10, u, v, dF, 0.0, P)
    E: tuple[float, ...] | np.ndarray = (1.2566e-3, 1.2566e-3, 6e-3, 9.4e-2, 287.0, 1.4, 293.0, 293.0, 1.5e5, 0.2857,
                                         1.7e-4, 1.6e-4, 500.0, 1e-12, 1e-4, 287.69, 0.5283, 7.0, 1.4286, 1.7143,
                                         0.4842, 0.04, 9e4, 1.0, 1.0)  # as `estimation.StateEstimator.E`
    S: list[float] | np.ndarray = [0.0] * py.S_SIZE  # as `estimation.StateEstimator.S`
    if K is not py:
        E, S = np.array(E), np.zeros(py.S_SIZE)
    S[py.S_M] = 5.0
    nan = math.nan
    for flag in (False, True):
        K.est_fuse_k(E, S, flag, p1, p2, nan, nan, nan, nan, 5e-6, p1, p2)
        K.est_gas_k(E, flag, u, v, -150.0, p1, p2, nan, nan, dF)
        K.est_pseudo_u_k(E, flag, flag, m2, p1, p2, 293.0, 293.0)
    K.est_gas_u_k(E, p1, p2, 293.0, 293.0)
    K.est_track_k(E, m2, 5e-6, p1, p2, p1, p2)
    Q = np.array([0.0, 0.0, 1.0, 0.002, 2e-4, 0.1, 0.094, 0.0, 2e-5, 1e-4, 2e-5, 0.2])  # `_kernel_constants`
    assert Q.shape[0] == py.Q_SIZE
    sample = (p1, p2, u, -150.0, 293.0, 293.0, 5e-6, p1, p2, False, nan, np.empty(11))
    K.ipc_two_stage_k(E, S, C, 5.0, Q, grid, 4, *sample)
    for standard in (False, True):
        for bounded in (False, True):
            K.ipc_constant_valve_k(E, S, C, 5.0, Q, standard, bounded, *sample)
    K.ipc_gidp_k(E, S, C, 5.0, Q, py.KIN_LINEAR, (0.0, 5e-5, 1e-4), 1e-4, *sample)
    for family in (py.KIN_QUADRATIC, py.KIN_EXPONENTIAL):  # the curved families' five instants
        K.ipc_gidp_k(E, S, C, 5.0, Q, family, (0.0, 2.5e-5, 5e-5, 7.5e-5, 1e-4), 1e-4, *sample)
    return time.perf_counter() - t0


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
