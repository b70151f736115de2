"""`run_campaign`: expand a spec, skip what a resumed directory already holds, run the rest, write the table."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .executors import MAIN_GUARD, Batch, importing_main_script, make_executor
from .progress import Progress
from .spec import CampaignError, CampaignSpec, CampaignWarning, check_scheduler, check_size, check_timeout, stable_hash
from .store import ResultStore
from .worker import TaskRun


def task_runs(spec: CampaignSpec) -> Iterator[TaskRun]:
    """Every run as (index, hash, overrides, strategy); the hash keys the resolved scenario (base content,
    overrides, seed) and the strategy, so it is the same for the same run in any later sweep."""
    base = stable_hash(spec.base_data)
    for r in spec.runs():
        ov = r.overrides()
        yield r.index, stable_hash({"base": base, "set": ov, "strategy": r.strategy}), ov, r.strategy


def batches(runs: Iterator[TaskRun], size: int, skip: set[str], todo: int = 0, floor: int | None = None,
            workers: int = 1) -> Iterator[Batch]:
    """The runs not in `skip` in tasks of `size`. With a `floor` (one point's runs; and `todo`, the runs to
    do), guided at the tail: once fewer runs are left than 2 tasks a worker, a task carries a
    (2 x workers)-th of what is left in whole multiples of `floor`, so that the workers finish together
    instead of one waiting out another's last big task."""
    def cut(left: int) -> int:
        if floor is None:
            return size
        return min(size, floor * max(1, -(-left // (2 * max(1, workers) * floor))))

    b: Batch = []
    left = todo
    n = cut(left)
    for r in runs:
        if r[1] in skip:
            continue
        b.append(r)
        if len(b) >= n:
            left -= len(b)
            yield b
            b = []
            n = cut(left)
    if b:
        yield b


def run_campaign(spec: CampaignSpec, out: str | Path, *, workers: int | None = None, scheduler: str | None = None,
                 client: Any = None, resume: bool = False, quiet: bool = True, yes: bool = False,
                 report: bool = False, timeout: float | None = None, retry_errors: bool = False) -> Any:
    """Run `spec` into `out`; returns the results as a pyarrow.Table (``.to_pandas()``, ``polars.from_arrow``).

    `workers`: local pool size (default: all cores; 0 = in this process; given, it runs the local pool even when
    the spec names a `scheduler:`). `scheduler` (or the spec's `scheduler:`) or a `distributed.Client` sends the
    batches to a Dask cluster instead. `timeout` (or the spec's `timeout:`): wall seconds a run may take; a run
    stopped after it is an error row. `retry_errors` (implies `resume`): the runs whose row is an error run
    again, and their new rows replace those.
    """
    if workers != 0 and importing_main_script():
        raise CampaignError("run_campaign", f"called as a worker process imports the main script: {MAIN_GUARD}")
    for note in spec.notes:
        warnings.warn(note, CampaignWarning, stacklevel=2)
    n = spec.n_runs
    check_size(n, yes)
    limit = check_timeout(timeout, "--timeout") if timeout is not None else spec.timeout
    if scheduler is not None:
        check_scheduler(scheduler, "--scheduler")
    if (scheduler is not None or client is not None) and workers is not None:
        raise CampaignError("--workers", "sizes the local pool; with --scheduler (or a client) the cluster's workers "
                                         "run the sweep: give one of the two")
    address = scheduler if scheduler is not None else spec.scheduler if workers is None else None
    executor = make_executor(workers, address, client)
    try:
        resume = resume or retry_errors
        store = ResultStore(out, spec, resume, retry_errors)
    except BaseException:
        executor.close()
        raise
    progress: Progress | None = None
    try:
        try:
            done = store.done if resume else set()
            progress = Progress(n, len(done), quiet=quiet)
            if hasattr(executor, "notify"):
                executor.notify = progress.note
            size = spec.batch_size(executor.min_batch, executor.workers)
            floor = None if spec.batch is not None else spec.batch_size(1, executor.workers)
            todo = batches(task_runs(spec), size, done, n - len(done), floor, executor.workers)
            for rows in executor.map(spec.base_data, todo, limit):
                store.append(rows)
                progress.update(rows)
        finally:
            executor.close()
            store.close()
            if progress is not None:
                progress.close()
        table = store.finish()
    finally:
        store.release()
    if report:
        from .report import write_report

        write_report(out)
    return table
