"""`_kernel.clock_k` for the compiled copy of `control/_kernel` (numba cannot read the clock in nopython mode:
it asks the interpreter, ~0.6 µs a reading). Imported only where numba is."""

import time

import numba
from numba import objmode


@numba.njit(cache=True)  # object mode holds the interpreter: nogil would only warn
def clock_k():  # type: ignore[no-untyped-def]
    """Wall clock, ns (`time.perf_counter_ns`)."""
    with objmode(t="int64"):
        t = time.perf_counter_ns()
    return t
