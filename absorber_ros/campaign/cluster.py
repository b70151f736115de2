"""The Dask path (``--scheduler``, or a `distributed.Client`): batches as tasks on a distributed cluster, behind
the same `executors.Executor` protocol as the local pool, with the same policy for a run that takes its worker
down (an error row) or overruns the timeout in compiled code (`worker.overrun_limit`)."""

from __future__ import annotations

import os
import queue
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..provenance import code_identity
from .guard import SignalGuard
from .spec import CampaignError
from .worker import CRASH, Batch, Rows, check_identity, lost_row, overrun_limit, overrun_why, run_batch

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
            suspects: list[Batch] = []
            alone: set[int] = set()
            while pending or suspects:
                if not pending:
                    b = suspects.pop(0)
                    alone.add(b[0][0])
                    with guard.held():
                        submit(b)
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
                        rows = self._result(fut)
                    except KilledWorker:
                        rows = self._killed(base_data, b, submit, watch, suspects, alone)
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
                watch: OverrunWatch | None, suspects: list[Batch], alone: set[int]) -> Rows:
        """A task whose workers all died while it was theirs (distributed's `KilledWorker`, after its allowed
        failures): each of its runs again as a task of its own. A run alone in its task goes to `suspects`, run
        again once every other task has ended, with nothing beside it: a worker's death counts against every task
        it held, queued ones too, so a run queued behind the culprit was lost with it (seen, 2026-12-25). A run is
        an error row when a worker said it ended itself for it (`OverrunWatch`: stuck past the timeout), or when it
        ends its workers as the cluster's one task (a crash: the text says so)."""
        if len(batch) > 1:
            self.notify(f"a task of {len(batch)} runs took down every worker that ran it: each of its runs "
                        "runs again as its own task")
            for r in batch:
                submit([r])
            return []
        index = batch[0][0]
        seconds = None if watch is None else self._overran(watch, index)
        if seconds is None and index not in alone:
            self.notify(f"run {index} was on every worker that went down under it: it runs again alone once the "
                        "other tasks have ended")
            suspects.append(batch)
            return []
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

    def _result(self, fut: Any) -> Rows:
        """A finished task's rows. They live on the worker that ran it until fetched: a worker gone in between (a
        kill, the machine's end) takes them along, the task waits to run again, and with no worker left
        `fut.result()` waited for ever (seen: a serial test run hung 10 min here). So waited for in slices of
        `NO_WORKERS_CHECK_S`, each checking that the cluster has workers (`_without_workers`)."""
        since: float | None = None
        while True:
            try:
                return fut.result(timeout=NO_WORKERS_CHECK_S)  # type: ignore[no-any-return]
            except TimeoutError:
                since = self._without_workers(since)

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
