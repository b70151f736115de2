"""What a sweep's main thread guards: its bookkeeping against Ctrl-C and SIGTERM (`SignalGuard`), and a user's
script against starting a sweep in each worker process that imports it (`importing_main_script`)."""

from __future__ import annotations

import inspect
import os
import signal
import sys
import threading
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

MAIN_GUARD = ('a script that calls `run_campaign` with the local pool must make the call under `if __name__ == '
              '"__main__":` (its worker processes import the script; Python\'s multiprocessing rule), or pass '
              'workers=0')


class SignalGuard:
    """Ctrl-C and SIGTERM held back from a pool's bookkeeping in the sweep's main thread: their handlers raise
    wherever the main thread is, and the bookkeeping takes locks the pool's own threads also take (one left held
    would hang the pool's shutdown). While `held`, a signal is recorded and handed to its handler when the held
    code ends."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None
        self.original: dict[int, Any] = {}

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self.original[s] = signal.signal(s, self._handler)

    def uninstall(self) -> None:
        for s, h in self.original.items():
            signal.signal(s, h)
        self.original = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.depth > 0:
            self.pending = signum if self.pending is None else self.pending
        else:
            self._deliver(signum, frame)

    def _deliver(self, signum: int, frame: Any) -> None:
        h = self.original.get(signum, signal.SIG_DFL)
        if callable(h):
            h(signum, frame)
        elif h == signal.SIG_DFL:
            self.uninstall()
            signal.raise_signal(signum)

    def close(self, pending: Iterable[Any]) -> None:
        """A map's end: cancel its `pending` futures with the signals held, then give the handlers back."""
        try:
            with self.held():
                for f in pending:
                    f.cancel()
        finally:
            self.uninstall()

    @contextmanager
    def held(self) -> Iterator[None]:
        self.depth += 1
        try:
            yield
        finally:
            self.depth -= 1
            if self.depth == 0 and self.pending is not None:
                signum, self.pending = self.pending, None
                self._deliver(signum, None)


def importing_main_script() -> bool:
    """Whether this call comes from the main script's own code as a worker process imports it (as ``__mp_main__``,
    which every multiprocessing start method but fork does): a script that starts a sweep outside ``if __name__ ==
    "__main__":`` would start one in each worker."""
    f = inspect.currentframe()
    while f is not None:
        if f.f_code.co_name == "<module>" and f.f_globals.get("__name__") == "__mp_main__":
            return True
        f = f.f_back
    return False


def script_main() -> bool:
    """Whether the main module is a user's script or module (which the workers import), not this package's CLI."""
    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    path = getattr(main, "__file__", None)
    if name.startswith("absorber_ros") or (path is not None and os.path.basename(path) == "absorber"):
        return False
    return bool(name) or path is not None
