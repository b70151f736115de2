"""The local pool's forkserver: started with Ctrl-C blocked, its preload (`preload`: the modules a run imports and
the compiled kernels) imported once, so that every worker forked from it starts warm."""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os
import signal

READY_ENV = "ABSORBER_FORKSERVER_READY"
"""Names the file the forkserver creates once its preload (`preload`: modules and compiled kernels) is imported."""
READY_WAIT_S = 300.0
"""The longest `LocalPool` waits for it (a first warm-up on a machine compiles the kernels)."""


def start_forkserver(ready: str) -> int | None:
    """Start this process's forkserver (if not running) with Ctrl-C blocked, which it keeps across fork and exec: a
    Ctrl-C of the terminal is the sweep's to handle (the forkserver would print a traceback from its start-up; the
    pool's workers ignore it). The forkserver creates the file `ready` once its preload is imported. Its process id
    if this call started it, else None."""
    multiprocessing.resource_tracker.ensure_running()  # its own start unblocks SIGINT: it goes first
    server = getattr(multiprocessing.forkserver, "_forkserver", None)  # the stdlib's one forkserver of this process
    before = getattr(server, "_forkserver_pid", None)
    os.environ[READY_ENV] = ready
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
        del os.environ[READY_ENV]
    pid = getattr(server, "_forkserver_pid", None)
    return pid if isinstance(pid, int) and pid != before else None
