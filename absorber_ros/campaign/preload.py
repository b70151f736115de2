"""Imported once by the local pool's forkserver: every worker forked from it starts with the
modules imported and the compiled kernels loaded (about 0.5-1 s a worker otherwise). Then, however the
warm-up ended, the file named by `executors.READY_ENV` (if set) tells the sweep that the forkserver serves."""

import contextlib
import os

from .executors import READY_ENV, _warm

try:
    from . import worker  # noqa: F401

    _warm()
finally:
    _ready = os.environ.pop(READY_ENV, None)
    if _ready:
        with contextlib.suppress(OSError):  # the sweep ended meanwhile, and removed its directory
            open(_ready, "w").close()
