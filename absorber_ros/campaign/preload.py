"""Imported once by the local pool's forkserver: every worker forked from it starts with the
modules imported and the compiled kernels loaded (about 0.5-1 s a worker otherwise). Then, however the
warm-up ended, the file named by `forkserver.READY_ENV` (if set) tells the sweep that the forkserver serves."""

import contextlib
import os

from .forkserver import READY_ENV

try:
    from .worker import warm_up

    warm_up()
finally:
    _ready = os.environ.pop(READY_ENV, None)
    if _ready:
        with contextlib.suppress(OSError):  # the sweep ended meanwhile, and removed its directory
            open(_ready, "w").close()
