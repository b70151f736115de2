"""`run_campaign`: expand a spec, skip what a resumed directory already holds, run the rest, write the table."""

from __future__ import annotations

import socket
import struct
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .executors import MAIN_GUARD, Batch, importing_main_script, make_executor
from .progress import Progress
from .spec import CampaignError, CampaignSpec, CampaignWarning, check_scheduler, check_size, check_timeout, stable_hash
from .store import ResultStore
from .worker import TaskRun

CONNECT_TIMEOUT_S = 10.0
"""Wall seconds a scheduler address has to connect and greet (the Dask client's own connect timeout)."""
HANDSHAKE_MAX_BYTES = 1 << 16
"""A Dask comm handshake is a few dozen bytes; a first frame claiming more is not one (an HTTP reply read as a
length asked distributed for 3 EiB)."""


def probe_scheduler(address: str, key: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """A ``tcp://`` address answers as a Dask scheduler does within `timeout`, else `CampaignError` naming `key`.

    A Dask server writes its comm handshake as soon as it accepts (distributed.comm: a little-endian 8-byte length,
    then msgpack frames holding ``compression``, ``python`` and ``pickle-protocol``); the probe reads it, bounded in
    size and time, and closes. distributed's own client waits for ever on a silent acceptor and reads a web server's
    ``HTTP/1.1`` as a frame length. Other transports (tls, ws, ucx) are left to the client."""
    scheme, _, rest = address.rpartition("://")
    if (scheme or "tcp") != "tcp":
        return
    host, _, port = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")
    where = f"{address!r} is not a Dask scheduler"
    end = time.monotonic() + timeout
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as s:
            got = b""
            need = 8
            while len(got) < need:
                s.settimeout(max(0.01, end - time.monotonic()))
                chunk = s.recv(need - len(got))
                if not chunk:
                    raise CampaignError(key, f"{where}: it closed the connection without the Dask handshake")
                got += chunk
                if need == 8 and len(got) == 8:
                    (length,) = struct.unpack("<Q", got)
                    if not 16 <= length <= HANDSHAKE_MAX_BYTES:
                        raise CampaignError(key, f"{where}: its first bytes {got!r} are no Dask frame (a web server "
                                                 "or another service on that port?)")
                    need = 8 + length
    except TimeoutError:
        raise CampaignError(key, f"{where}: nothing answered within {timeout:g} s (connected, but no Dask handshake: "
                                 "another service, or a firewall holding the port)") from None
    except OSError as exc:
        raise CampaignError(key, f"cannot reach a Dask scheduler at {address!r}: {exc.strerror or exc}") from None
    if b"pickle-protocol" not in got:
        raise CampaignError(key, f"{where}: it sent {len(got)} bytes that are no Dask handshake")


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
    if address is not None and client is None:
        probe_scheduler(address, "--scheduler" if scheduler is not None else "scheduler")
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
