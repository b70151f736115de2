"""Parent-death watch: a process started by `absorber run` stops when the launcher dies, even by SIGKILL.

The launcher puts its own PID into `ABSORBER_PARENT_PID` of every child. `watch_parent` asks the
kernel for a signal at the parent's death (Linux `prctl(PR_SET_PDEATHSIG)`) and also polls, because
the death signal fires when the parent *thread* exits and is not available on every system. The
callback runs once, on the watch thread or (with `handle`) inside the signal handler, wherever the
main thread was: it must only record the death and take no lock. A node's callback asks its spin
loop to stop (`ros.entry.StopRequest`), and the loop's normal finishing path (summary marked
aborted, recording closed) runs.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from collections.abc import Callable

PARENT_ENV = "ABSORBER_PARENT_PID"
POLL_S = 0.2
_PR_SET_PDEATHSIG = 1


def proc_stat(pid: int) -> tuple[str, int] | None:
    """Process `pid`'s state letter and parent PID from ``/proc/PID/stat`` (None when it is gone, unreadable or
    there is no /proc). The name field may hold spaces and parentheses: the fields after its last ``)`` count."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            fields = fh.read().rsplit(b")", 1)[1].split()
        return fields[0].decode(), int(fields[1])
    except (OSError, ValueError, IndexError):
        return None


def running(pid: int) -> bool:
    """Whether process `pid` runs: it exists and is not a zombie (`proc_stat`)."""
    st = proc_stat(pid)
    return st is not None and st[0] != "Z"


def parent_pid_from_env(env: dict[str, str] | None = None) -> int | None:
    """The launcher's PID if this process was started by one (`ABSORBER_PARENT_PID`), else None."""
    text = (os.environ if env is None else env).get(PARENT_ENV, "")
    try:
        pid = int(text)
    except ValueError:
        return None
    return pid if pid > 1 else None


def parent_alive(pid: int) -> bool:
    """Whether `pid` is still this process's parent (a reparented orphan has another parent)."""
    return os.getppid() == pid


def _death_signal(sig: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def watch_parent(on_death: Callable[[], None], pid: int | None = None, poll_s: float = POLL_S,
                 death_signal: int | None = signal.SIGTERM, handle: bool = False) -> threading.Thread | None:
    """Call `on_death` once when the parent `pid` (default: from the environment) is gone.

    Returns the daemon watch thread, or None when there is no parent to watch. With `death_signal`,
    the kernel also sends that signal at the parent's death; with `handle` (call from the main thread)
    this module's handler takes it and calls `on_death`, so the death is told apart from any other
    stop (use a signal nothing else sends, e.g. SIGUSR1). Else the process's own handler decides.
    """
    pid = parent_pid_from_env() if pid is None else pid
    if pid is None:
        return None
    fired = threading.Event()

    def once() -> None:
        if not fired.is_set():
            fired.set()
            on_death()

    if not parent_alive(pid):
        once()
        return None
    if death_signal is not None:
        if handle:
            signal.signal(death_signal, lambda _sig, _frame: once())
        _death_signal(death_signal)

    def loop() -> None:
        while not fired.wait(poll_s):
            if not parent_alive(pid):
                once()
                return

    th = threading.Thread(target=loop, name="absorber-lifeline", daemon=True)
    th.start()
    return th
