"""Where batches of runs execute: in this process, a local process pool, or a Dask distributed cluster.

Each executor takes an iterator of batches and yields each batch's rows as the batch finishes (in
completion order), keeping only a bounded number of batches in flight so that a 100 000-run
campaign never materialises in the parent.
"""

from __future__ import annotations

import inspect
import multiprocessing
import multiprocessing.connection
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os
import queue
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from ..runinfo import code_identity
from .spec import CampaignError
from .worker import CRASH, TaskRun, check_identity, lost_row, run_batch

Batch = list[TaskRun]
Rows = list[dict[str, Any]]

WORKER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                 "distributed.scheduler.worker-saturation": "inf",
                 "distributed.worker.memory.monitor-interval": "1s",
                 "distributed.admin.system-monitor.interval": "2s",
                 "distributed.admin.system-monitor.gil.enabled": False,
                 "distributed.scheduler.worker-ttl": "60s"}
"""Dask settings for a cluster that runs CPU-bound Python batches: the workers' statistical profiler
(every 10 ms) and event-loop tick (every 20 ms) take the GIL from the batch, and with saturation 1.1
a worker waits for the scheduler's next task after each one. The memory monitor (every 100 ms) and the
system monitor (every 500 ms) poll psutil in every worker and nanny: an idle LocalCluster of 2 workers
takes 6 % of a core in its parent and 5 % in each worker with Dask's defaults, 3.3 % and 1.2-1.6 % with
the first three settings, 1.3 % and 0.5-0.6 % with all (`benchmarks/bench_campaign.py`, `idle_cluster`).
GIL contention sampling (only where `gilknocker` is installed) knocks every 1 ms. A worker that has not sent
the scheduler a heartbeat for 60 s (a stopped process, a call that holds the interpreter; Dask's default waits
5 min) is dropped, its nanny starts it again and its tasks run elsewhere. As environment variables: `dask_env`."""


def dask_env(config: dict[str, Any] = WORKER_CONFIG) -> dict[str, str]:
    """`config` as the DASK_... environment variables that `dask scheduler` and `dask worker` read."""
    return {"DASK_" + k.upper().replace(".", "__").replace("-", "_"): str(v) for k, v in config.items()}


def _warm() -> None:
    """Load the compiled kernels (the plant's, the controllers' and the oracle's) and the modules a run imports
    before the first task."""
    from ..control import kernel as control_kernel
    from ..oracle import feasible_optimum
    from ..params import load_scenario
    from ..physics import Plant
    from ..sim import simulate  # noqa: F401
    from ..tuning import tuned_area  # noqa: F401

    s = load_scenario("default")
    Plant(s).warm_up()
    control_kernel.warm_up()
    feasible_optimum(s)


class InlineExecutor:
    """Runs every batch in the calling process (``--workers 0``: debugging, profiling)."""

    workers = 1
    name = "inline"
    min_batch = 1

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch], timeout: float | None = None) -> Iterator[Rows]:
        for b in batches:
            yield run_batch(base_data, b, timeout)

    def close(self) -> None:
        pass


def exit_with_sweep() -> None:
    """A pool worker's initializer: end the worker when the sweep that started it is gone, SIGKILL included.
    A pool worker waits on its task queue, whose write end it holds itself, and its parent is the forkserver
    (kept alive by the worker), so without this it would wait for ever: the sweep keeps the write end of
    `multiprocessing.parent_process().sentinel` open while it lives."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked in the forkserver (`start_forkserver`)
    parent = multiprocessing.parent_process()
    if parent is None:
        return

    def watch() -> None:
        multiprocessing.connection.wait([parent.sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="absorber-sweep-lifeline", daemon=True).start()


READY_ENV = "ABSORBER_FORKSERVER_READY"
"""Names the file a forkserver started by `start_forkserver` creates once its preload is imported (`preload`)."""
READY_WAIT_S = 300.0
"""The longest `LocalPool` waits for it (a first warm-up on a machine compiles the kernels)."""


def start_forkserver(ready: str) -> int | None:
    """Start this process's forkserver (if not running) with Ctrl-C blocked, which it keeps across fork and exec:
    a Ctrl-C of the terminal is the sweep's to handle (the forkserver ignores it once it serves, not while it
    starts and imports the preload, where it would print a traceback). The sweep gets a Ctrl-C of that moment
    once it is unblocked; the workers unblock it (`exit_with_sweep`). The forkserver creates the file `ready`
    once its preload is imported (`READY_ENV`). The forkserver's process id if this call started it, else None."""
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


def _stat(pid: int) -> list[str] | None:
    """Process `pid`'s /proc/PID/stat fields after its name (state, parent pid, ...); None when unreadable (ended,
    or no /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def _alive(pid: int) -> bool:
    """Whether process `pid` runs (a zombie does not)."""
    fields = _stat(pid)
    if fields is not None:
        return fields[0] != "Z"
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


class SignalGuard:
    """Ctrl-C and SIGTERM held back from the pool's bookkeeping in the sweep's main thread.

    Their handlers raise (KeyboardInterrupt; SystemExit, `commands.sweep`) wherever the main thread is, and
    the pool's bookkeeping takes locks its manager thread also takes: `concurrent.futures.wait` takes every
    pending future's lock in a Python loop, and a SIGTERM there can leave one held: the manager thread (setting
    that future's result), and with it `LocalPool.close`, would wait for ever (the likely cause of one CI
    sweep that had not exited 60 s after its SIGTERM, 2026-12-21; not reproduced in 45 trials).
    While `held`, a signal is recorded; it is handed to the handler it came for when the held code ends."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None
        """The first signal that came while held."""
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
            if self.pending is None:
                self.pending = signum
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
    """Whether this call comes from the main script's own code as a worker process imports it (a process of
    the local pool imports it as ``__mp_main__``, as every multiprocessing start method but fork does): a
    script that starts a sweep outside ``if __name__ == "__main__":`` would start one in each worker."""
    f = inspect.currentframe()
    while f is not None:
        if f.f_code.co_name == "<module>" and f.f_globals.get("__name__") == "__mp_main__":
            return True
        f = f.f_back
    return False


def _script_main() -> bool:
    """Whether the main module is a user's script or module (which the workers import), not this package's CLI."""
    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    path = getattr(main, "__file__", None)
    if name.startswith("absorber_ros") or (path is not None and os.path.basename(path) == "absorber"):
        return False
    return bool(name) or path is not None


MAIN_GUARD = ('a script that calls `run_campaign` with the local pool must make the call under `if __name__ == '
              '"__main__":` (its worker processes import the script; Python\'s multiprocessing rule), or pass '
              'workers=0')


STALL_S = 30.0
"""How long a local pool worker may show no sign of life (a stopped process; a call that holds the interpreter,
which stops its heartbeat thread), or run a run past the campaign's timeout (compiled code, which the timeout's
exception cannot interrupt), before the sweep kills it (`LocalPool`); the second also on Dask (`overrun_limit`)."""
WATCH_S = 1.0
"""How often a local sweep waiting on its workers looks whether one has stalled."""
MAX_BREAKS = 10
"""Pool failures in a row (a worker died, or was killed as stalled, with no batch finished since the last one)
after which a local sweep gives up instead of starting its pool again: a run to blame takes two (once among the
others, once alone): five such runs in a row become error rows and a sixth ends it, as on a machine where every
run crashes."""


def overrun_limit(timeout: float) -> float:
    """The wall seconds one run may take under the campaign's `timeout` before its worker process is ended as
    stuck in compiled code (the timeout's exception waits for the next Python instruction): the local pool's
    sweep kills it (`LocalPool`), a Dask worker ends itself (`OverrunWatch`)."""
    return timeout + STALL_S


def overrun_why(seconds: float, timeout: float) -> str:
    """Why a worker process `seconds` into one run past `overrun_limit(timeout)` was ended (stderr, error rows)."""
    return (f"was {seconds:.0f} s in one run, past the campaign's timeout of {timeout:g} s (stuck in compiled code, "
            "which the timeout cannot stop)")


_FIELDS = 5
"""A pool worker's slot in the shared array: pid, parent pid, heartbeat, the run it runs (-1: none), that run's
start (`time.monotonic`, one clock for every process of the machine)."""
_slot: tuple[Any, int] | None = None
"""In a pool worker: the shared array and the offset of its slot (`_pool_worker_init`)."""


def _pool_worker_init(slots: Any, lock: Any, beat_s: float) -> None:
    """A pool worker's initializer: end with the sweep (`exit_with_sweep`), claim a slot of `slots`, and beat in it
    every `beat_s` from a thread, which runs while the worker is in Python or in compiled code (the kernels
    release the interpreter) and stops when the process is stopped or a call holds the interpreter."""
    global _slot
    exit_with_sweep()
    with lock:
        free = [i for i in range(0, len(slots), _FIELDS) if slots[i] == 0]
        if not free:
            return
        base = free[0]
        slots[base + 1], slots[base + 2], slots[base + 3] = os.getppid(), time.monotonic(), -1
        slots[base] = os.getpid()
    _slot = (slots, base)

    def beat() -> None:
        while True:
            slots[base + 2] = time.monotonic()
            time.sleep(beat_s)

    threading.Thread(target=beat, name="absorber-sweep-heartbeat", daemon=True).start()


def _on_run(index: int) -> None:
    """`run_batch`'s `on_run` in a pool worker: the run it starts (and when), for the sweep's stall watch."""
    if _slot is not None:
        slots, base = _slot
        slots[base + 4] = time.monotonic()
        slots[base + 3] = index


def _kill(pid: int, ppid: int) -> None:
    """SIGKILL process `pid` if it is still the pool worker its slot names (the same parent: not a reused pid)."""
    fields = _stat(pid)
    if fields is None and os.path.isdir("/proc"):
        return  # ended
    if fields is not None and fields[1] != str(ppid):  # without /proc: trust the pid
        return
    try:
        os.kill(pid, signal.SIGKILL)
    except OSError:
        pass


class LocalPool:
    """A process pool over this machine's cores (the default; nothing to start).

    It watches its workers. A run that ends its worker process (a crash, the out-of-memory killer), or one that
    stalls it (`STALL_S`, then the sweep kills the worker), breaks the pool: it starts again, the lost batches are
    run again, and the runs that were running then are each run again alone; one that ends or stalls its worker
    alone too becomes an error row, and the sweep goes on."""

    name = "local"
    min_batch = 1

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.notify: Callable[[str], None] = lambda message: None
        """Where the pool says what it did about a worker that died or stalled (the sweep's progress output)."""
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(["absorber_ros.campaign.preload"])
        self._dir = tempfile.mkdtemp(prefix="absorber-pool-")
        self._server = start_forkserver(self._ready_file)
        """The forkserver's pid while `_wait_forkserver` has its preload to wait for (it started it), else None."""
        self._new_pool()

    def _new_pool(self) -> None:
        self._slots = self._ctx.Array("d", self.workers * _FIELDS, lock=False)
        self.pool = ProcessPoolExecutor(self.workers, mp_context=self._ctx, initializer=_pool_worker_init,
                                        initargs=(self._slots, self._ctx.Lock(), min(1.0, STALL_S / 10)))

    @property
    def _ready_file(self) -> str:
        return os.path.join(self._dir, "forkserver.ready")

    def _wait_forkserver(self) -> None:
        """Until the forkserver has imported its preload (a Ctrl-C of this wait leaves nothing half started)."""
        server, self._server = self._server, None
        if server is not None:
            deadline = time.monotonic() + READY_WAIT_S
            while not os.path.exists(self._ready_file) and _alive(server) and time.monotonic() < deadline:
                time.sleep(0.01)
        shutil.rmtree(self._dir, ignore_errors=True)  # read once: a sweep killed later leaves nothing here

    def worker_slots(self) -> list[tuple[int, int, float, int, float]]:
        """(pid, parent pid, last heartbeat, run index or -1, its start) of each worker that has started."""
        s = self._slots
        return [(int(s[i]), int(s[i + 1]), s[i + 2], int(s[i + 3]), s[i + 4])
                for i in range(0, len(s), _FIELDS) if s[i] > 0]

    def _stalled(self, timeout: float | None) -> dict[int, tuple[int, int, str]]:
        """The workers to kill as stalled: pid -> (parent pid, run index or -1, why)."""
        now = time.monotonic()
        out: dict[int, tuple[int, int, str]] = {}
        for pid, ppid, beat, run, started in self.worker_slots():
            if not _alive(pid):
                continue
            if now - beat > STALL_S:
                out[pid] = (ppid, run, f"showed no sign of life for {now - beat:.0f} s (the process was stopped, or "
                                       "is stuck in a call that holds the interpreter)")
            elif timeout is not None and run >= 0 and now - started > overrun_limit(timeout):
                out[pid] = (ppid, run, overrun_why(now - started, timeout))
        return out

    def _kill_stalled(self, timeout: float | None, killed: dict[int, tuple[int, int, str]]) -> None:
        for pid, (ppid, run, why) in self._stalled(timeout).items():
            if pid not in killed:
                killed[pid] = (ppid, run, why)
                self.notify(f"a worker process (pid {pid}) {why}" + (f" in run {run}" if run >= 0 else "")
                            + ": killed")
                _kill(pid, ppid)

    def _restart(self) -> dict[int, float]:
        """After the pool broke: its workers' runs then (index -> seconds it had run), its remaining workers ended
        (one that is stopped would not end on the pool's SIGTERM) and the pool shut, and a new pool."""
        now = time.monotonic()
        slots = self.worker_slots()
        current = {run: now - started for _, _, _, run, started in slots if run >= 0}
        for pid, ppid, *_ in slots:
            _kill(pid, ppid)
        self.pool.shutdown(wait=True)
        self._new_pool()
        return current

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch], timeout: float | None = None) -> Iterator[Rows]:
        """The batches' rows as they finish; Ctrl-C and SIGTERM act only while it waits for one (`SignalGuard`)."""
        window = 2 * self.workers + 1
        it = iter(batches)
        redo: deque[Batch] = deque()
        """Batches lost with a broken pool, less the runs blamed for it: run before the iterator's."""
        alone: deque[TaskRun] = deque()
        """Runs that were running when the pool broke: each is run again by itself, nothing else in flight."""
        solo: TaskRun | None = None
        """The run in flight alone."""
        pending: dict[Future[Rows], Batch] = {}
        finished: queue.SimpleQueue[Future[Rows]] = queue.SimpleQueue()
        killed: dict[int, tuple[int, int, str]] = {}
        guard = SignalGuard()

        broken = False
        """Whether a submit found the pool broken (its batch put back)."""

        def submit(b: Batch) -> bool:
            nonlocal broken
            try:
                f = self.pool.submit(run_batch, base_data, b, timeout, None, _on_run)
            except BrokenProcessPool:
                broken = True
                return False
            pending[f] = b
            f.add_done_callback(finished.put)
            return True

        def fill() -> None:
            nonlocal solo
            if solo is not None or broken:
                return
            if alone:
                if not pending:
                    solo = alone.popleft()
                    if not submit([solo]):
                        alone.appendleft(solo)
                        solo = None
                return
            while len(pending) < window:
                b = redo.popleft() if redo else next(it, None)
                if b is None:
                    return
                if not submit(b):
                    redo.appendleft(b)
                    return

        started = False
        """Whether a batch has finished (a pool that breaks before one may be a script without the main guard)."""
        breaks = 0
        guard.install()
        try:
            self._wait_forkserver()
            while True:
                with guard.held():
                    fill()  # the first submits start the workers: a Ctrl-C while they fork would leave one reading
                    # the pool's semaphores after this process removed them, which it reports with a traceback
                if not pending:
                    if not broken:
                        return
                    breaks = self._count_break(breaks, None)
                    self._restart()  # a worker died between batches: nothing was lost
                    broken = False
                    continue
                try:
                    f = finished.get(timeout=WATCH_S)
                except queue.Empty:
                    with guard.held():
                        self._kill_stalled(timeout, killed)
                    continue
                if f not in pending:
                    continue  # a batch of a pool that broke, already run again
                with guard.held():
                    b = pending.pop(f)
                    try:
                        rows = f.result()
                    except BrokenProcessPool as exc:
                        if not killed and not self.worker_slots():  # no worker started (a script without the
                            # main guard, say): starting the pool again would fail the same way
                            hint = f"; no run had finished: {MAIN_GUARD}" if not started and _script_main() else ""
                            raise CampaignError("--workers", f"a worker process died ({exc}); the finished runs "
                                                             f"are kept: rerun with --resume{hint}") from exc
                        breaks = self._count_break(breaks, exc)
                        lost = [b, *pending.values()]
                        pending.clear()
                        rows = self._recovered(base_data, lost, killed, solo, alone, redo)
                        killed.clear()
                        solo, broken = None, False
                    else:
                        started, breaks = True, 0
                        if b == [solo]:
                            solo = None
                if rows:
                    yield rows
        finally:
            guard.close(pending)

    @staticmethod
    def _count_break(breaks: int, exc: BaseException | None) -> int:
        """One more pool failure in a row; refused past `MAX_BREAKS` (every run would end its worker)."""
        if breaks + 1 > MAX_BREAKS:
            raise CampaignError("--workers", f"worker processes died or stalled {breaks + 1} times with no batch "
                                             "finished in between; the finished runs are kept: rerun with --resume"
                                ) from exc
        return breaks + 1

    def _recovered(self, base_data: dict[str, Any], lost: list[Batch], killed: dict[int, tuple[int, int, str]],
                   solo: TaskRun | None, alone: deque[TaskRun], redo: deque[Batch]) -> Rows:
        """The pool broke: restart it; the error rows of the runs to blame that ran alone, the other blamed runs
        queued to run alone, the rest of the `lost` batches queued to run again. When this sweep killed stalled
        workers, their runs are to blame; otherwise every run that was running (which worker died first is not
        known)."""
        current = self._restart()
        if killed:
            why = {run: w for _, run, w in killed.values() if run >= 0}
        else:
            why = {run: f"ended its worker process ({CRASH})" for run in current}
        rows: Rows = []
        blamed = []
        for batch in lost:
            keep = []
            for r in batch:
                if r[0] not in why:
                    keep.append(r)
                elif solo is not None and r[0] == solo[0]:
                    rows.append(lost_row(base_data, r, f"WorkerLost: the run {why[r[0]]}, also when run alone",
                                         current.get(r[0])))
                else:
                    alone.append(r)
                    blamed.append(r[0])
            if keep:
                redo.append(keep)
        if blamed:
            what = "the killed worker's run" if killed else "a worker process died while these runs ran"
            self.notify(f"{what}: {', '.join(map(str, blamed))}; the pool started again, and each of them runs "
                        "again alone")
        for row in rows:
            self.notify(f"run {row['run']} {why[row['run']]} also alone: it is an error row")
        return rows

    def close(self) -> None:
        """Shut the pool, its workers' current batches finished, and any of them that stalls killed."""
        done = threading.Event()

        def reap() -> None:
            killed: dict[int, tuple[int, int, str]] = {}
            while not done.wait(WATCH_S):
                self._kill_stalled(None, killed)

        reaper = threading.Thread(target=reap, name="absorber-sweep-reaper", daemon=True)
        reaper.start()
        try:
            self.pool.shutdown(wait=True, cancel_futures=True)
        finally:
            done.set()
        shutil.rmtree(self._dir, ignore_errors=True)


OVERRUN_TOPIC = "absorber_ros.overrun"
"""The Dask event topic (`Worker.log_event`, `Client.get_events`) on which a worker's `OverrunWatch` names the run
it ended its process for, so that the run's error row can say so."""
OVERRUN_FLUSH_S = 0.5
"""How long an `OverrunWatch` waits between logging that event and ending the process: the worker's stream to
the scheduler sends it within milliseconds, but nothing public confirms that it did (without the event the
row gives the crash text)."""


class OverrunWatch:
    """`run_batch`'s `on_run` in a Dask task of a campaign with a timeout: ends the worker process (stderr says
    which run and why) once one run is more than `overrun_limit(timeout)` wall seconds in, stuck in compiled code
    that released the interpreter, which the timeout's exception cannot interrupt and which leaves the worker's
    heartbeats going, so the scheduler's worker TTL never drops it. The nanny starts the worker again, the
    scheduler runs the task again, and after its allowed failures the task's `KilledWorker` makes the run an
    error row (`DaskExecutor._killed`). Only in a worker with a nanny: without one (``dask worker --no-nanny``,
    a LocalCluster of threads in the sweep's own process) ending the process would lose the worker for good, or
    end the sweep, so the run is left to run on as before. A worker of several threads takes its other tasks
    down with it; the scheduler runs them again (each such loss counts towards their allowed failures too)."""

    def __init__(self, timeout: float, tag: str) -> None:
        self.timeout = timeout
        self.limit = overrun_limit(timeout)
        self.tag = tag
        """Names the sweep's map in the events (`OVERRUN_TOPIC`): one cluster serves many sweeps."""
        self.active: bool | None = None
        """Whether it watches this process's runs: known at its first call, in the task."""
        self._worker: Any = None

    def __call__(self, index: int) -> None:
        if self.active is None:
            try:
                from distributed import get_worker

                self._worker = get_worker()
            except (ImportError, ValueError):
                self.active = False
            else:
                self.active = getattr(self._worker, "nanny", None) is not None
        if self.active:
            _watchdog.watch(index, self)

    def end(self, index: int, seconds: float) -> None:
        """End this worker process for run `index`, `seconds` in: a line on stderr, the event, then `os._exit`."""
        why = overrun_why(seconds, self.timeout)
        print(f"absorber_ros: Dask worker process {os.getpid()} {why} in run {index}: it ends itself, and its nanny "
              "starts it again", file=sys.stderr, flush=True)
        try:
            self._worker.log_event(OVERRUN_TOPIC, {"tag": self.tag, "run": index, "seconds": seconds})
            time.sleep(OVERRUN_FLUSH_S)
        finally:
            os._exit(1)


class _Watchdog:
    """A process's one watchdog thread for its `OverrunWatch`es: it sleeps until the earliest watched run's limit
    (woken only when a run's limit comes before the one it sleeps to), so a run costs a dict entry, no thread."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._runs: dict[int, tuple[int, float, OverrunWatch]] = {}
        """Task thread -> (its run, that run's start, its watch)."""
        self._wake: float | None = None
        self._thread: threading.Thread | None = None

    def watch(self, index: int, w: OverrunWatch) -> None:
        """The calling thread starts run `index` under `w` (-1: it runs none)."""
        me = threading.get_ident()
        with self._cond:
            if index < 0:
                self._runs.pop(me, None)
                return
            started = time.monotonic()
            self._runs[me] = (index, started, w)
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name="absorber-overrun-watchdog", daemon=True)
                self._thread.start()
            elif self._wake is None or started + w.limit < self._wake:
                self._cond.notify()

    def _loop(self) -> None:
        with self._cond:
            while True:
                now = time.monotonic()
                if not self._runs:
                    self._wake = None
                    self._cond.wait()
                    continue
                index, started, w = min(self._runs.values(), key=lambda r: r[1] + r[2].limit)
                if now >= started + w.limit:
                    break
                self._wake = started + w.limit
                self._cond.wait(self._wake - now)
        w.end(index, now - started)


_watchdog = _Watchdog()


NO_WORKERS_CHECK_S = 1.0
"""How often a Dask sweep whose tasks have not finished looks whether the cluster still has workers."""
NO_WORKERS_LIMIT_S = 60.0
"""How long a Dask sweep waits on a cluster without workers (all stopped or lost) before it gives up."""


class DaskExecutor:
    """Batches as tasks on a Dask distributed cluster (``--scheduler tcp://HOST:PORT``), or on `client`.

    Workers need only ``pip install absorber_ros`` (no ROS). Each task carries the base scenario's mapping
    (about 1 KB) and its batch's run keys, and returns the batch's rows: nothing is shared between tasks. (A
    copy scattered to every worker, `scatter(broadcast=True)`, made repeated sweeps on one client hang in the
    workers' gather loop, or fail with "lost dependencies".) A run that ends every worker that runs it is an
    error row (`_killed`); with a timeout, so is one stuck past it in compiled code (`OverrunWatch`).
    """

    name = "dask"
    min_batch = 48
    """Runs per task (in whole scenario points) unless the spec sets `batch:` (or the campaign is too small to
    give each worker 4; smaller at the tail, `runner.batches`): a task's round trip through the scheduler
    stays a small share of it (960 runs of ~5 ms on 2 workers: best of 5, 4.87 s with 16 a task, 4.59 s
    with 48)."""

    def __init__(self, address: str | None = None, client: Any = None, timeout: float = 10.0) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - the `campaign` extra installs it
            raise CampaignError("--scheduler", "needs dask[distributed]: pip install 'absorber_ros[campaign]'") from exc
        self._own = client is None
        if client is None:
            try:
                client = Client(address, timeout=timeout)
            except (OSError, TimeoutError, ValueError) as exc:
                raise CampaignError("--scheduler", f"cannot reach a Dask scheduler at {address!r}: {exc}") from exc
        self.client = client
        self.notify: Callable[[str], None] = lambda message: None
        """Where the sweep hears of a run that took its workers down (the progress output)."""
        self.identity = code_identity()
        try:
            self._check_workers()
        except BaseException:
            self.close()
            raise
        self.workers = max(1, sum(client.nthreads().values()))

    def _check_workers(self) -> None:
        """Refuse, before anything runs, a cluster whose workers run other code than this sweep (another
        absorber_ros version or source: their rows would mix two codes' numbers); a worker that joins later
        is refused by its first task (`worker.WorkerMismatch`)."""
        try:
            seen = self.client.run(check_identity, None)
        except Exception as exc:  # noqa: BLE001 - e.g. a worker without absorber_ros
            raise CampaignError("--scheduler", f"cannot ask the cluster's workers which absorber_ros they run "
                                               f"({type(exc).__name__}: {exc}); install it on every worker") from exc
        other = {w: v for w, v in seen.items() if v != self.identity}
        if other:
            listed = ", ".join(f"{w} runs {v}" for w, v in sorted(other.items()))
            raise CampaignError("--scheduler", f"{len(other)} of the cluster's {len(seen)} workers run other code "
                                               f"than this sweep (absorber_ros {self.identity}): {listed}; install "
                                               "the same absorber_ros on every worker. Nothing was run")

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch], timeout: float | None = None) -> Iterator[Rows]:
        """The batches' rows as they finish. Ctrl-C and SIGTERM act only while it waits for one (`SignalGuard`),
        on a queue the futures' callbacks fill: one landing inside a Dask call (each runs the client's `sync`)
        left distributed's cancel callback printing a NameError traceback (distributed 2026.11: `utils.sync`
        schedules `cancel` before its `future` is bound)."""
        from distributed import KilledWorker

        window = 2 * max(1, sum(self.client.nthreads().values())) + 1
        it = iter(batches)
        pending: dict[Any, Batch] = {}
        finished: queue.SimpleQueue[Any] = queue.SimpleQueue()
        guard = SignalGuard()
        watch = OverrunWatch(timeout, uuid.uuid4().hex) if timeout is not None else None

        def submit(b: Batch) -> None:
            f = self.client.submit(run_batch, base_data, b, timeout, self.identity, watch, pure=False)
            pending[f] = b
            f.add_done_callback(finished.put)

        guard.install()
        try:
            with guard.held():
                for b in it:
                    submit(b)
                    if len(pending) >= window:
                        break
            idle_since: float | None = None
            while pending:
                try:
                    fut = finished.get(timeout=NO_WORKERS_CHECK_S)
                except queue.Empty:
                    with guard.held():
                        idle_since = self._without_workers(idle_since)
                    continue
                idle_since = None
                with guard.held():
                    b = pending.pop(fut)
                    try:
                        rows = fut.result()
                    except KilledWorker:
                        rows = self._killed(base_data, b, submit, watch)
                    except Exception as exc:  # noqa: BLE001 - runs catch their own errors: this is the cluster's
                        raise CampaignError("--scheduler", f"a task failed on the cluster ({type(exc).__name__}: "
                                                           f"{exc}); the finished runs are kept: rerun with --resume"
                                            ) from exc
                    fut.release()
                if rows:
                    yield rows
                with guard.held():
                    nxt = next(it, None)
                    if nxt is not None:
                        submit(nxt)
        finally:
            guard.close(pending)

    def _killed(self, base_data: dict[str, Any], batch: Batch, submit: Callable[[Batch], None],
                watch: OverrunWatch | None) -> Rows:
        """A task whose workers all died running it (distributed's `KilledWorker`, after its allowed failures):
        each of its runs again as a task of its own; a run alone in its task is an error row, whose text says
        whether its workers ended themselves for it (`OverrunWatch`) or died of something else."""
        if len(batch) > 1:
            self.notify(f"a task of {len(batch)} runs took down every worker that ran it: each of its runs "
                        "runs again as its own task")
            for r in batch:
                submit([r])
            return []
        index = batch[0][0]
        seconds = None if watch is None else self._overran(watch, index)
        if watch is None or seconds is None:
            self.notify(f"run {index} took down every worker that ran it: it is an error row")
            error = (f"WorkerLost: the run ended every Dask worker process that ran it ({CRASH}; distributed's "
                     "KilledWorker)")
        else:
            why = overrun_why(seconds, watch.timeout)
            self.notify(f"run {index} {why}: every worker that ran it ended itself, and it is an error row")
            error = (f"WorkerLost: the run {why}, and every Dask worker process that ran it ended itself for it "
                     "(distributed's KilledWorker)")
        return [lost_row(base_data, batch[0], error, None)]

    def _overran(self, watch: OverrunWatch, index: int) -> float | None:
        """How many seconds into run `index` of `watch`'s map a worker ended itself (`OVERRUN_TOPIC`); None when
        no worker said so."""
        try:
            events = self.client.get_events(OVERRUN_TOPIC)
        except Exception:  # noqa: BLE001 - the row then gives the crash text
            return None
        for _, msg in events:
            if isinstance(msg, dict) and msg.get("tag") == watch.tag and msg.get("run") == index:
                return float(msg["seconds"])
        return None

    def _without_workers(self, since: float | None) -> float | None:
        """No task finished in `NO_WORKERS_CHECK_S`: when the cluster has no worker, since when (refused after
        `NO_WORKERS_LIMIT_S`: its tasks would wait for ever), else None (the tasks are merely long)."""
        if sum(self.client.nthreads().values()) > 0:
            return None
        now = time.monotonic()
        if since is None:
            return now
        if now - since >= NO_WORKERS_LIMIT_S:
            raise CampaignError("--scheduler", f"the cluster at {self.client.scheduler.address} has had no workers for "
                                               f"{NO_WORKERS_LIMIT_S:g} s; the finished runs are kept: start workers "
                                               "and rerun with --resume")
        return since

    def close(self) -> None:
        if self._own:
            self.client.close()


MAX_WORKERS_PER_CORE = 4
"""The local pool's bound: the runs are CPU-bound, so processes beyond the cores add memory, not speed."""


def make_executor(workers: int | None, scheduler: str | None, client: Any = None) -> Any:
    """Dask if a scheduler (or client) is given, inline for ``workers == 0``, else the local pool."""
    if client is not None or scheduler:
        return DaskExecutor(scheduler, client)
    top = MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= top):
        raise CampaignError("--workers", f"must be an integer in [0, {top}] on this {os.cpu_count()}-core machine "
                                         f"(0 runs in this process; more than {MAX_WORKERS_PER_CORE} processes a core "
                                         "only share the cores, each with its own copy of the numerical stack), got "
                                         f"{workers!r}")
    if workers == 0:
        return InlineExecutor()
    return LocalPool(workers)
