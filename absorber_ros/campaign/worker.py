"""What a worker does with a batch of runs: build each scenario, run `simulate`, flatten to a row.

Runs in any process (the local pool, a Dask worker, or the caller's); needs no ROS. A run that
raises, or outlasts the campaign's `timeout`, becomes a row with its `error` text and no results.
"""

from __future__ import annotations

import ctypes
import json
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

from ..metrics import json_clean
from ..params import Scenario
from ..provenance import code_identity
from .spec import PASSIVE_TUNED, scenario_for, stable_hash

TaskRun = tuple[int, str, dict[str, Any], str]
"""(run index, run hash, scenario overrides incl. the seed, strategy): one run as a task carries it."""
Batch = list[TaskRun]
Rows = list[dict[str, Any]]


def flatten_summary(m: dict[str, Any]) -> dict[str, Any]:
    """The one place a run's summary becomes row columns: nested dicts as ``key.sub``, NaN as None."""
    out: dict[str, Any] = {}
    for k, v in m.items():
        if isinstance(v, dict):
            for kk, vv in v.items():
                out[f"{k}.{kk}"] = vv
        else:
            out[k] = v
    return json_clean(out)


def meta_columns(index: int, h: str, overrides: dict[str, Any], strategy: str) -> dict[str, Any]:
    """The leading columns of a row: run index, hash, swept values, strategy, seed."""
    row: dict[str, Any] = {"run": index, "hash": h}
    row.update({k: v for k, v in overrides.items() if k != "control.seed"})
    row["strategy"] = strategy
    row["seed"] = overrides.get("control.seed")
    return row


_points: OrderedDict[tuple[str, str], Scenario] = OrderedDict()


def run_scenario(base_data: dict[str, Any], overrides: dict[str, Any], base_key: str | None = None) -> Scenario:
    """`scenario_for(base_data, overrides)`, built once per scenario point: the runs of a point differ
    only in strategy and seed, and the seed (an int, validated up front) is set with `replace`."""
    if base_key is None or type(overrides.get("control.seed", 0)) is not int:
        return scenario_for(base_data, overrides)
    point = {k: v for k, v in overrides.items() if k != "control.seed"}
    key = (base_key, json.dumps(point, sort_keys=True))
    s = _points.get(key)
    if s is None:
        s = scenario_for(base_data, point)
        _points[key] = s
        if len(_points) > 64:
            _points.popitem(last=False)
    if "control.seed" in overrides:
        s = replace(s, control=replace(s.control, seed=overrides["control.seed"]))
    return s


def warm_up() -> None:
    """Load the compiled kernels (the plant's, the controllers' and the oracle's, and the in-process runs' spans: a
    passive run and one of each `warm_strategies`) and the modules a run imports; on an empty cache, compile them.
    `make test` runs it (``python -m absorber_ros.campaign.preload``) once for each copy of the code before the
    test workers start, which compiled it side by side otherwise."""
    from ..control import kernel as control_kernel
    from ..oracle import feasible_optimum
    from ..physics import Plant
    from ..scenario_file import load_scenario
    from ..sim import simulate
    from ..tuning import tuned_area  # noqa: F401

    s = load_scenario("default")
    Plant(s).warm_up()
    control_kernel.warm_up()
    feasible_optimum(s)
    for name in ("passive", *control_kernel.warm_strategies().values()):
        simulate(s, name)


class RunTimeout(BaseException):
    """A run outlasted the campaign's `timeout`. A BaseException, so that the controllers' own fault handling
    (every Exception becomes the safe valve opening, and the run goes on) does not take it."""


def _raise_in(thread_id: int, exc: type[BaseException] | None) -> None:
    """Raise `exc` in the thread `thread_id` at its next Python instruction (None: drop one not raised yet)."""
    ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(thread_id), ctypes.py_object(exc) if exc else None)


@contextmanager
def deadline(seconds: float | None) -> Iterator[None]:
    """Raise `RunTimeout` in this thread if the block runs longer than `seconds` of wall time (None: no limit).
    A timer thread raises it between two Python instructions, so compiled code finishes its call first; it
    works in any thread (a Dask worker runs its tasks outside the main thread, where signals cannot go)."""
    if seconds is None:
        yield
        return
    me = threading.get_ident()
    lock = threading.Lock()
    armed = [True]

    def fire() -> None:
        with lock:
            if armed[0]:
                _raise_in(me, RunTimeout)

    timer = threading.Timer(seconds, fire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        with lock:
            armed[0] = False
        timer.cancel()
        _raise_in(me, None)


def run_one(base_data: dict[str, Any], run: TaskRun, base_key: str | None = None,
            timeout: float | None = None) -> dict[str, Any]:
    """One run as a row: meta columns, every summary key, `tuned_area`, `wall_s`, `cpu_s` (this process's
    CPU time: below `wall_s` when the machine is shared), `error` (also a run stopped after `timeout`
    wall seconds)."""
    from ..sim import simulate
    from ..tuning import tuned_area

    index, h, overrides, strategy = run
    row = meta_columns(index, h, overrides, strategy)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with deadline(timeout):
            s = run_scenario(base_data, overrides, base_key)
            row["seed"] = s.control.seed
            tuned = None
            if strategy == PASSIVE_TUNED:
                tuned = tuned_area(s)
                s = replace(s, passive=replace(s.passive, area=tuned))
                res = simulate(s, "passive")
            else:
                res = simulate(s, strategy)
            summary = flatten_summary(res.metrics)
        row.update(summary)
        row["tuned_area"] = tuned
        row["error"] = None
    except RunTimeout:
        row["error"] = f"RunTimeout: the run took longer than the campaign's timeout of {timeout:g} s (wall)"
    except Exception as exc:  # noqa: BLE001 - a failing run is a result, the campaign goes on
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0
    return row


class WorkerMismatch(RuntimeError):
    """A worker's code is not the sweep's (`provenance.code_identity`): its numbers would not be the sweep's."""


def check_identity(expected: str | None) -> str:
    """This process's `code_identity`; raises `WorkerMismatch` when it is not `expected` (None: no check)."""
    mine = code_identity()
    if expected is not None and mine != expected:
        raise WorkerMismatch(f"this worker runs absorber_ros {mine}, the sweep {expected}")
    return mine


def run_batch(base_data: dict[str, Any], runs: Sequence[TaskRun], timeout: float | None = None,
              identity: str | None = None, on_run: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """A task: the rows of a batch of runs, in order (`timeout`: each run's wall-time limit); refused
    (`WorkerMismatch`) on a worker whose code is not `identity`, the sweep's. `on_run` is told each run's
    index as it starts, and -1 at the end, however the batch ends (the local pool's watch on its workers,
    `executors.LocalPool`; a Dask worker's watchdog, `cluster.OverrunWatch`)."""
    check_identity(identity)
    key = stable_hash(base_data)
    if on_run is None:
        return [run_one(base_data, r, key, timeout) for r in runs]
    rows = []
    try:
        for r in runs:
            on_run(r[0])
            rows.append(run_one(base_data, r, key, timeout))
    finally:
        on_run(-1)
    return rows


CRASH = "a crash, e.g. a segmentation fault, or a kill, e.g. by the out-of-memory killer"
"""What ends a worker process with a run in it (the `WorkerLost` error rows' text, `lost_row`)."""


def lost_row(base_data: dict[str, Any], run: TaskRun, error: str, wall_s: float | None) -> dict[str, Any]:
    """The error row of a run that ended its worker process (a crash, a kill, a stall), as `run_one` gives a
    run that raised: its meta columns, the seed it ran with, `error`, no results."""
    index, h, overrides, strategy = run
    row = meta_columns(index, h, overrides, strategy)
    try:
        row["seed"] = scenario_for(base_data, overrides).control.seed
    except Exception:  # noqa: BLE001 - the seed column stays the swept one
        pass
    row["error"] = error
    row["wall_s"] = wall_s
    row["cpu_s"] = None
    return row


STALL_S = 30.0
"""How long a local worker may show no sign of life (a stopped process; a call that holds the interpreter, which
stops its heartbeat thread), or run a run past the campaign's timeout (compiled code, which the timeout's exception
cannot interrupt), before the sweep kills it (`executors.LocalPool`); the second also on Dask
(`cluster.OverrunWatch`)."""


def overrun_limit(timeout: float) -> float:
    """The wall seconds one run may take under the campaign's `timeout` before its worker process is ended as stuck
    in compiled code (the timeout's exception waits for the next Python instruction)."""
    return timeout + STALL_S


def overrun_why(seconds: float, timeout: float) -> str:
    """Why a worker process `seconds` into one run past `overrun_limit(timeout)` was ended (stderr, error rows)."""
    return (f"was {seconds:.0f} s in one run, past the campaign's timeout of {timeout:g} s (stuck in compiled code, "
            "which the timeout cannot stop)")
