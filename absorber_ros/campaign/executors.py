"""Where batches of runs execute: in this process, a local process pool (pebble's), or a Dask cluster (`cluster`).

Each executor takes an iterator of batches and yields each batch's rows as the batch finishes (in completion
order), keeping only a bounded number of batches in flight so that a 100 000-run campaign never materialises in
the parent. What is ours is the policy: a run that takes its worker process down (a crash, a kill) or stalls it
becomes an error row once it has done so alone too, and the sweep goes on (`--resume` does the rest).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import multiprocessing.forkserver
import multiprocessing.resource_tracker
import os
import queue
import shutil
import signal
import tempfile
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Protocol

from ..lifeline import proc_stat, running
from . import worker
from .forkserver import READY_WAIT_S, start_forkserver
from .guard import MAIN_GUARD, SignalGuard, importing_main_script, script_main  # noqa: F401 - runner's imports
from .spec import CampaignError
from .worker import CRASH, Batch, Rows, lost_row, overrun_limit, overrun_why, run_batch

WATCH_S = 1.0
"""How often a local sweep waiting on its workers looks whether one has stalled."""
MAX_BREAKS = 10
"""Workers lost in a row (died, or killed as stalled, with no batch finished in between) after which a local sweep
gives up: a run to blame takes two (in its batch, then alone), so five such runs in a row become error rows and a
sixth ends it, as on a machine where every run crashes."""


class Executor(Protocol):
    """What `run_campaign` needs of an executor (inline, the local pool, Dask)."""

    name: str
    workers: int
    min_batch: int
    notify: Callable[[str], None]
    """Where it says what it did about a lost worker (the sweep's progress output)."""

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch],
            timeout: float | None = None) -> Iterator[Rows]: ...

    def close(self) -> None: ...


class InlineExecutor:
    """Runs every batch in the calling process (``--workers 0``: debugging, profiling)."""

    workers, name, min_batch = 1, "inline", 1

    def __init__(self) -> None:
        self.notify: Callable[[str], None] = lambda message: None

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch], timeout: float | None = None) -> Iterator[Rows]:
        for b in batches:
            yield run_batch(base_data, b, timeout)

    def close(self) -> None:
        pass


_FIELDS = 5
"""A worker's slot in the shared array: pid, parent pid, heartbeat, the run it runs (-1: none), that run's start
(`time.monotonic`, one clock for every process of the machine)."""
_slot: tuple[Any, int] | None = None
"""In a pool worker: the shared array and the offset of its slot (`_worker_init`)."""


def _worker_init(slots: Any, lock: Any, beat_s: float) -> None:
    """A worker's initializer: end with the sweep (SIGKILL included: its parent is the forkserver, which the worker
    keeps alive), claim a free slot of `slots`, and beat in it every `beat_s` from a thread, which runs while the
    worker is in Python or in compiled code (the kernels release the interpreter) and stops when the process is
    stopped or a call holds the interpreter."""
    global _slot
    sweep = multiprocessing.parent_process()
    if sweep is not None:
        threading.Thread(target=lambda: (multiprocessing.connection.wait([sweep.sentinel]), os._exit(1)),
                         name="absorber-sweep-lifeline", daemon=True).start()
    with lock:
        free = [i for i in range(0, len(slots), _FIELDS) if slots[i] == 0 or not running(int(slots[i]))]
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


class LocalPool:
    """A pebble process pool over this machine's cores (the default; nothing to start), whose workers fork from a
    forkserver that has the kernels loaded. Pebble starts a worker again when one dies and fails only that
    worker's task; the sweep watches the workers' heartbeats and runs (`worker.STALL_S`) and kills a stalled one.
    The run a lost worker was running runs again alone; one that is lost alone too becomes an error row."""

    name, min_batch = "local", 1

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self.notify: Callable[[str], None] = lambda message: None
        self._ctx = multiprocessing.get_context("forkserver")
        self._ctx.set_forkserver_preload(["absorber_ros.campaign.preload"])
        self._dir = tempfile.mkdtemp(prefix="absorber-pool-")
        self._preloading = start_forkserver(os.path.join(self._dir, "ready"))
        """The forkserver's pid (if this pool started it) until `_wait_forkserver` saw its preload imported, then
        None: `close` ends one still loading."""
        self._slots = self._ctx.Array("d", self.workers * _FIELDS, lock=False)
        self._killed: dict[int, tuple[int, str]] = {}
        """pid -> (its run, why) of the workers this sweep killed as stalled."""
        self.pool = self._new_pool()

    def _new_pool(self) -> Any:
        from pebble import ProcessPool

        return ProcessPool(self.workers, context=self._ctx, initializer=_worker_init,
                           initargs=(self._slots, self._ctx.Lock(), min(1.0, worker.STALL_S / 10)))

    def _restart(self) -> None:
        self.pool.stop()
        self.pool.join()
        self.pool = self._new_pool()

    def _wait_forkserver(self) -> None:
        """Until the forkserver has imported its preload (a Ctrl-C of this wait leaves nothing half started)."""
        server = self._preloading
        deadline = time.monotonic() + READY_WAIT_S
        while (server is not None and not os.path.exists(os.path.join(self._dir, "ready")) and running(server)
               and time.monotonic() < deadline):
            time.sleep(0.01)
        self._preloading = None
        shutil.rmtree(self._dir, ignore_errors=True)  # read once: a sweep killed later leaves nothing here

    def _slots_now(self) -> dict[int, tuple[int, float, int, float]]:
        """pid -> (parent pid, last heartbeat, run index or -1, its start) of each live worker."""
        s = self._slots
        return {int(s[i]): (int(s[i + 1]), s[i + 2], int(s[i + 3]), s[i + 4])
                for i in range(0, len(s), _FIELDS) if s[i] > 0 and running(int(s[i]))}

    def _kill_stalled(self, timeout: float | None) -> None:
        now = time.monotonic()
        for pid, (ppid, beat, run, started) in self._slots_now().items():
            if now - beat > worker.STALL_S:
                why = (f"showed no sign of life for {now - beat:.0f} s (the process was stopped, or is stuck in a "
                       "call that holds the interpreter)")
            elif timeout is not None and run >= 0 and now - started > overrun_limit(timeout):
                why = overrun_why(now - started, timeout)
            else:
                continue
            if pid not in self._killed:
                self._killed[pid] = (run, why)
                self.notify(f"a worker process (pid {pid}) {why}" + (f" in run {run}" if run >= 0 else "") + ": killed")
                st = proc_stat(pid)
                if st is not None and st[1] == ppid:  # still the worker its slot names, not a reused pid
                    os.kill(pid, signal.SIGKILL)

    def map(self, base_data: dict[str, Any], batches: Iterable[Batch], timeout: float | None = None) -> Iterator[Rows]:
        """The batches' rows as they finish; Ctrl-C and SIGTERM act only while it waits for one (`SignalGuard`). One
        batch more than workers is in flight, so that a run to run again alone runs next."""
        it = iter(batches)
        todo: deque[tuple[Batch, bool]] = deque()
        """Batches to run before the iterator's, each with whether it is a run run again alone."""
        pending: dict[Future[Rows], tuple[Batch, bool]] = {}
        finished: queue.SimpleQueue[Future[Rows]] = queue.SimpleQueue()
        guard = SignalGuard()
        started, breaks = False, 0
        from pebble import ProcessExpired

        def fill() -> None:
            while len(pending) <= self.workers:
                job = todo.popleft() if todo else None
                if job is None:
                    b = next(it, None)
                    if b is None:
                        return
                    job = (b, False)
                try:
                    f = self.pool.schedule(run_batch, (base_data, job[0], timeout, None, _on_run))
                except RuntimeError:  # pebble's pool broke (a worker died with no batch running): its futures
                    todo.appendleft(job)  # say so; with none pending, start it again here
                    if pending:
                        return
                    self._restart()
                    continue
                pending[f] = job
                f.add_done_callback(finished.put)

        guard.install()
        try:
            self._wait_forkserver()
            while True:
                with guard.held():
                    fill()
                if not pending:
                    return
                try:
                    f = finished.get(timeout=WATCH_S)
                except queue.Empty:
                    with guard.held():
                        self._kill_stalled(timeout)
                    continue
                if f not in pending:
                    continue  # a batch of a pool that broke, already queued again
                with guard.held():
                    batch, alone = pending.pop(f)
                    try:
                        rows = f.result()
                    except BrokenProcessPool as exc:  # a worker died with none running a batch
                        if not started and not self._killed:  # before any run (a script without the main guard)
                            hint = f"; no run had finished: {MAIN_GUARD}" if script_main() else ""
                            raise CampaignError("--workers", f"a worker process died ({exc}); the finished runs are "
                                                             f"kept: rerun with --resume{hint}") from exc
                        breaks = self._count_break(breaks, exc)
                        todo.extendleft([(batch, alone), *pending.values()])
                        pending.clear()
                        self._restart()
                        rows = []
                    except ProcessExpired as exc:  # the worker died running this batch
                        breaks = self._count_break(breaks, exc)
                        rows = self._lost(base_data, batch, alone, exc.pid, todo)
                    else:
                        started, breaks = True, 0
                if rows:
                    yield rows
        finally:
            guard.close(pending)

    @staticmethod
    def _count_break(breaks: int, exc: BaseException) -> int:
        """One more worker lost in a row; refused past `MAX_BREAKS` (every run would end its worker)."""
        if breaks + 1 > MAX_BREAKS:
            raise CampaignError("--workers", f"worker processes died or stalled {breaks + 1} times with no batch "
                                             "finished in between; the finished runs are kept: rerun with --resume"
                                ) from exc
        return breaks + 1

    def _lost(self, base_data: dict[str, Any], batch: Batch, alone: bool, pid: int | None,
              todo: deque[tuple[Batch, bool]]) -> Rows:
        """The worker `pid` died running `batch`: the run it was running (to blame) runs again alone, or is an error
        row if it ran alone; the batch's other runs run again as a batch."""
        if pid in self._killed:
            run, why = self._killed.pop(pid)  # type: ignore[arg-type]
        else:
            run, why = int(self._slot_run(pid)), f"ended its worker process ({CRASH})"
        blamed = [r for r in batch if r[0] == run] or ([] if len(batch) > 1 else batch)
        rest = [r for r in batch if r not in blamed]
        if rest or not blamed:
            todo.appendleft((rest or batch, False))
        if alone and blamed:
            self.notify(f"run {blamed[0][0]} {why} also alone: it is an error row")
            return [lost_row(base_data, blamed[0], f"WorkerLost: the run {why}, also when run alone", None)]
        if blamed:
            what = "the killed worker's run" if "ended its worker" not in why else \
                "a worker process died while these runs ran"
            self.notify(f"{what}: {blamed[0][0]}; each of them runs again alone")
            todo.appendleft((blamed, True))
        return []

    def _slot_run(self, pid: int | None) -> int:
        """The run worker `pid` was running when it died (-1: unknown); its slot is freed."""
        s = self._slots
        for i in range(0, len(s), _FIELDS):
            if pid is not None and int(s[i]) == pid:
                s[i] = 0
                return int(s[i + 3])
        return -1

    def close(self) -> None:
        """Stop the pool: its workers end (SIGTERM, then SIGKILL after 3 s: a stopped one too). A forkserver still
        importing its preload (compiling the kernels on a first run: ~40 s) is ended too: it notices its parent's
        end only once loaded, and kept the terminal's output and a core for that long after a Ctrl-C."""
        pid, self._preloading = self._preloading, None
        if pid is not None and running(pid):  # our child: its pid is not reused before we reap it
            os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(ChildProcessError):
                os.waitpid(pid, 0)
        self.pool.stop()
        self.pool.join()
        shutil.rmtree(self._dir, ignore_errors=True)


MAX_WORKERS_PER_CORE = 4
"""The local pool's bound: the runs are CPU-bound, so processes beyond the cores add memory, not speed."""


def make_executor(workers: int | None, scheduler: str | None, client: Any = None) -> Executor:
    """Dask if a scheduler (or client) is given, inline for ``workers == 0``, else the local pool."""
    if client is not None or scheduler:
        from .cluster import DaskExecutor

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
