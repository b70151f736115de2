"""How every `absorber` command ends on a signal (issue 27, principle 5): one policy, one exit-code table.

SIGINT (Ctrl-C), SIGTERM (``kill``, a batch system's limit) and SIGHUP (the terminal closed) each end the command
through its own cleanup, as Ctrl-C always did: the first one raises in the main thread (`KeyboardInterrupt` for
SIGINT, `Terminated` for the others), so ``finally`` blocks commit or label what was done (a run folder committed
with its run marked aborted, a sweep's journal kept, staged outputs dropped). The exit status is ``128 + signal``
(130, 143, 129: the shell's convention; msgs_doc/protocol.md, "Exit codes").

A second signal while that cleanup runs does not interrupt it (an interrupted cleanup is how a sweep hung for ever in
multiprocessing's exit handler, joining workers that waited on a queue nobody read): it is reported and counted. A
third, or the cleanup outlasting `CLEANUP_S`, ends the process at once with the first signal's status (`os._exit`:
child processes end by their own lifeline, `absorber_ros.lifeline`, and the sweep's workers by theirs).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

HANDLED: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
CLEANUP_S = 25.0
"""The longest a command may take to clean up after the first signal before it is ended as it stands: a last resort
(measured on a loaded 2-core machine: a sweep stops in 0.6-2.7 s, `absorber run` in 0.9 s; run gives each node
`launcher.SHUTDOWN_GRACE_S` at most, one after the other, so a hung node could otherwise keep it for half a
minute)."""


class Terminated(BaseException):  # noqa: N818 - a stop, like KeyboardInterrupt, not an error
    """SIGTERM or SIGHUP in the main thread: unwinds like `KeyboardInterrupt` (not caught by ``except Exception``)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def exit_status(signum: int) -> int:
    """The documented exit status of a command ended by `signum`: 128 + its number (SIGINT 130, SIGTERM 143,
    SIGHUP 129)."""
    return 128 + int(signum)


class _State:
    first: int | None = None
    count: int = 0
    prog: str = "absorber"


_STATE = _State()


def first_signal() -> int | None:
    """The signal that is ending this command, or None."""
    return _STATE.first


def _exit_now(why: str) -> None:
    first = _STATE.first if _STATE.first is not None else signal.SIGINT
    try:
        print(f"{_STATE.prog}: {why}; exiting now ({exit_status(first)})", file=sys.stderr, flush=True)
        sys.stdout.flush()
    except Exception:  # noqa: BLE001, S110 - a closed stream must not keep the process alive
        pass
    os._exit(exit_status(first))


def _watchdog(limit: float) -> None:
    threading.Event().wait(limit)
    _exit_now(f"still cleaning up {limit:g} s after {signal.Signals(_STATE.first or signal.SIGINT).name}")


def _handler(signum: int, frame: Any) -> None:
    _STATE.count += 1
    if _STATE.first is None:
        _STATE.first = signum
        threading.Thread(target=_watchdog, args=(CLEANUP_S,), name="absorber-signal-deadline", daemon=True).start()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signum)
    if _STATE.count == 2:
        try:
            print(f"{_STATE.prog}: {signal.Signals(signum).name} again: already stopping (what was done is being "
                  f"kept); once more ends it at once", file=sys.stderr, flush=True)
        except Exception:  # noqa: BLE001, S110
            pass
        return
    _exit_now(f"{signal.Signals(signum).name} a third time")


def leave(status: int) -> int:
    """`status`, and after a real signal, an exit at once when the interpreter starts to exit: the first exit handler
    to run (they run last-registered first) ends the process with `status`, before multiprocessing's joins its
    children and before Python's finalisation resets the handlers, when a further Ctrl-C would kill the process by
    the signal (status -2, not 130). A command's own cleanup has run by then."""
    if _STATE.first is not None:
        import atexit

        def now() -> None:
            for stream in (sys.stdout, sys.stderr):
                try:
                    stream.flush()
                except Exception:  # noqa: BLE001, S110
                    pass
            os._exit(status)

        atexit.register(now)
    return status


@contextmanager
def policy(prog: str = "absorber") -> Iterator[None]:
    """This module's handlers for the duration of a command (main thread only; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _STATE.first, _STATE.count, _STATE.prog = None, 0, prog
    old = {s: signal.signal(s, _handler) for s in HANDLED}
    try:
        yield
    finally:
        if _STATE.first is None:  # after a signal the handlers stay to the process' end: a second Ctrl-C while
            for s, h in old.items():  # the interpreter exits (atexit joins) would otherwise die by SIGINT, not 130
                signal.signal(s, h)


@contextmanager
def kept_through(call: str) -> Iterator[None]:
    """Around a library call that catches the exception a signal handler raises in it (CasADi's IPOPT interface turns
    a KeyboardInterrupt into a warning and a failed solve, and runs on; building a solver, it returns as if nothing
    happened): a SIGINT, SIGTERM or SIGHUP that arrives during the call is raised again once it returns, also in
    place of an error the library raised instead. Main thread only; `call` names it in the message."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hit: list[int] = []
    old: dict[int, Any] = {}

    def note(signum: int, frame: Any) -> None:
        hit.append(signum)
        h = old.get(signum)
        if callable(h):
            h(signum, frame)
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt

    for sig in HANDLED:
        old[sig] = signal.signal(sig, note)
    try:
        yield
    except Exception:
        if not hit:
            raise
        # the library turned the signal into an error of its own: the signal is what ends the call
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev)
    if hit:
        s = hit[0]
        h = old.get(s)
        if h is signal.SIG_IGN:
            return
        if h is _handler:  # it ran inside the call (first signal noted, deadline started); raise what it raised
            if s == signal.SIGINT:
                raise KeyboardInterrupt(f"interrupted during {call}")
            raise Terminated(s)
        if callable(h):
            h(s, None)  # the caller's own handler decides
            return
        if s == signal.SIGINT:
            raise KeyboardInterrupt(f"interrupted during {call}")
        signal.raise_signal(s)  # SIG_DFL: what the signal would have done
