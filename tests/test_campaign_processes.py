"""Campaigns across processes: SIGKILL + --resume, a real Dask LocalCluster, and a `dask scheduler` +
`dask worker` started here, all giving the local pool's table."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")
distributed = pytest.importorskip("distributed")

from absorber_ros import cli  # noqa: E402
from absorber_ros.campaign import load_campaign, read_results, run_campaign  # noqa: E402
from absorber_ros.campaign.cluster import dask_env  # noqa: E402
from absorber_ros.campaign.store import iter_journal  # noqa: E402
from absorber_ros.provenance import code_identity  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TIMING = ("controller_step_us.median", "controller_step_us.p99", "controller_step_us.max", "wall_s", "cpu_s")
SPEC = """\
    name: processes
    base: noisy
    set: {control.step: 5.0e-4}
    axes:
      impact.mass: [3.0, 4.5, 6.0]
      impact.velocity: {linspace: [3.5, 5.5, 4]}
    strategies: [assumed_kinematics, passive]
    seeds: 2
    batch: 2
    """
"""48 runs of a coarse noisy scenario in tasks of 2 runs."""


def comparable(table: object) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING} for r in table.to_pylist()]  # type: ignore[attr-defined]


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("spec") / "processes.yaml"
    p.write_text(textwrap.dedent(SPEC))
    return p


@pytest.fixture(scope="module")
def reference(spec_path: Path, tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """The uninterrupted local-pool sweep."""
    return comparable(run_campaign(load_campaign(spec_path), tmp_path_factory.mktemp("ref") / "out", workers=2))


def sweep_argv(spec_path: Path, out: Path) -> list[str]:
    """`absorber sweep` of the module's spec into `out` on 2 local workers, as a separate process runs it."""
    return [sys.executable, "-m", "absorber_ros", "sweep", str(spec_path), "--out", str(out), "--workers", "2",
            "--quiet", "--no-report"]


def wait_for_rows(proc: subprocess.Popen, out: Path, n: int, output: Callable[[], object],
                  timeout_s: float = 120.0, step_s: float = 0.01) -> None:
    """Until `out`'s journal holds `n` rows, the sweep `proc` still running (else fail with its `output`)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and sum(1 for _ in iter_journal(out)) < n:
        assert proc.poll() is None, output()
        time.sleep(step_s)


def test_sigkill_then_resume_gives_the_uninterrupted_table(spec_path: Path, reference: list[dict],
                                                           tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = sweep_argv(spec_path, out)
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env(), start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        wait_for_rows(proc, out, 10, proc.communicate)
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep, its forkserver and its workers, mid-run
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    done = [r["hash"] for r in iter_journal(out)]
    assert 10 <= len(done) < len(reference), "killed too late to test a resume"
    assert not (out / "results.parquet").exists()
    partial = read_results(out)
    assert partial.num_rows == len(done)

    res = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    table = read_results(out)
    hashes = table.column("hash").to_pylist()
    assert len(hashes) == len(set(hashes)) == len(reference)
    assert comparable(table) == reference
    journal = [r["hash"] for r in iter_journal(out)]
    assert len(journal) == len(set(journal)) == len(reference), "resume re-ran finished runs"


def session_processes(sid: int) -> set[int]:
    """Live (not zombie) processes of session `sid`, the sweep's own included."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[3]) == sid:
            out.add(int(d.name))
    return out


def processes_left(sid: int, timeout_s: float) -> set[int]:
    """Session `sid`'s live processes once none is left or after `timeout_s`, whichever comes first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and session_processes(sid):
        time.sleep(0.1)
    return session_processes(sid)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_sweep_leaves_no_worker_behind(spec_path: Path, reference: list[dict], tmp_path: Path,
                                                sig: signal.Signals) -> None:
    """Only the sweep process is signalled (as a batch system's limit or `kill PID` does): its pool workers and
    forkserver end too (a pool worker would wait on its task queue for ever), SIGTERM leaves through the sweep's
    cleanup with status 143, and --resume completes the table either way."""
    out = tmp_path / "out"
    cmd = sweep_argv(spec_path, out)
    log = tmp_path / "stderr.txt"
    # the sweep's own TMPDIR, so that another test's pool (in parallel) makes its folder elsewhere; a short path, as
    # the forkserver's socket in it must fit AF_UNIX's 108 bytes (tmp_path does not)
    tmp = Path(tempfile.mkdtemp(prefix="absorber-t-"))
    with log.open("wb") as fh:  # a file, not a pipe: processes left behind would hold a pipe open
        proc = subprocess.Popen(cmd, cwd=ROOT, env={**env(), "TMPDIR": str(tmp)}, start_new_session=True, stdout=fh,
                                stderr=fh)
    try:
        wait_for_rows(proc, out, 6, log.read_text)
        helpers = session_processes(proc.pid) - {proc.pid}
        assert len(helpers) >= 3, "expected a forkserver and 2 workers"
        os.kill(proc.pid, sig)
        proc.wait(timeout=60)
        err = log.read_bytes()
        left = processes_left(proc.pid, 15)
    finally:
        if session_processes(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    assert not left, f"left running after the sweep's {sig.name}: {sorted(left)}"
    left_dirs = list(tmp.glob("absorber-pool-*"))
    shutil.rmtree(tmp, ignore_errors=True)
    assert not left_dirs, "the pool's directory was left"
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and b"Traceback" not in err, err.decode()[-2000:]
    else:
        assert proc.returncode == -signal.SIGKILL
    res = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert comparable(read_results(out)) == reference


def _signal_mask(pid: int) -> tuple[int, int]:
    """(blocked, ignored) signal bit masks of process `pid` (/proc/PID/status)."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    fields = dict(line.split(":\t", 1) for line in lines if ":\t" in line)
    return int(fields["SigBlk"], 16), int(fields["SigIgn"], 16)


SIGNAL_MASKS = """\
import multiprocessing.forkserver, os, sys
from absorber_ros.campaign.executors import LocalPool
if __name__ == "__main__":
    pool = LocalPool(2)
    workers = {pool.pool.schedule(os.getpid).result() for _ in range(8)}
    print(multiprocessing.forkserver._forkserver._forkserver_pid, *sorted(workers), flush=True)
    sys.stdin.read()
    pool.close()
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_forkserver_blocks_ctrl_c_and_the_workers_ignore_it(tmp_path: Path) -> None:
    """A Ctrl-C of the terminal goes to the whole process group: the forkserver, which would print a traceback
    from its start-up and preload, has it blocked; the pool's workers ignore it (the sweep ends them)."""
    script = tmp_path / "masks.py"
    script.write_text(SIGNAL_MASKS)
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=env(), stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdin is not None
        pids = [int(x) for x in proc.stdout.readline().split()]
        assert len(pids) >= 2, proc.stderr.read() if proc.stderr else ""
        masks = {pid: _signal_mask(pid) for pid in pids}
        proc.stdin.close()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    bit = 1 << (signal.SIGINT - 1)
    server, *workers = pids
    assert masks[server][0] & bit, "the forkserver does not block SIGINT"
    for w in workers:
        assert masks[w][1] & bit, f"worker {w} does not ignore SIGINT"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("delay", [0.2, 0.6, 1.0, 1.5, 2.5])
def test_ctrl_c_at_any_moment_of_the_start_ends_the_sweep_without_a_traceback(tmp_path: Path, delay: float) -> None:
    """SIGINT to the sweep's process group (what Ctrl-C in its terminal sends) while it imports, while its
    forkserver imports the preload, while the workers start, or once they run: it ends (130, or killed by the
    signal before Python handles it), prints no traceback from any of its processes, and leaves none running."""
    out = tmp_path / "out"
    log = tmp_path / "log.txt"
    cmd = [sys.executable, "-m", "absorber_ros", "sweep", str(ROOT / "campaigns" / "robustness.yaml"), "--out",
           str(out), "--workers", "2", "--quiet", "--no-report"]
    with log.open("wb") as fh:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env(), start_new_session=True, stdout=fh, stderr=fh,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(delay)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout=60)
        left = processes_left(proc.pid, 60)  # a forkserver compiling the kernels (a cold cache) ends after that
    finally:
        if session_processes(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    text = log.read_text()
    assert proc.returncode in (130, -signal.SIGINT), text[-2000:]
    assert "Traceback" not in text, text[-3000:]
    assert not left, f"left running after Ctrl-C: {sorted(left)}"


def test_a_second_sweep_on_a_running_sweeps_directory_is_refused(spec_path: Path, reference: list[dict],
                                                                 tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """Two sweeps on one --out would both run the missing runs and interleave their journal lines: the second is
    refused while the first holds the directory, and the first's table is whole."""
    out = tmp_path / "out"
    proc = subprocess.Popen(sweep_argv(spec_path, out), cwd=ROOT, env=env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for_rows(proc, out, 2, proc.communicate)
        capsys.readouterr()
        second = cli.main(["sweep", str(spec_path), "--out", str(out), "--workers", "0", "--quiet", "--resume"])
        running = proc.poll() is None
        err = capsys.readouterr().err
        _, first_err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert running, "the first sweep ended before the second tried: nothing tested"
    assert second == 2 and f"is in use by another sweep (process {proc.pid})" in err, err
    assert proc.returncode == 0, first_err
    journal = [r["hash"] for r in iter_journal(out)]
    assert len(journal) == len(set(journal)) == len(reference)
    assert comparable(read_results(out)) == reference


def test_dask_local_cluster_gives_the_local_pool_table(spec_path: Path, reference: list[dict],
                                                       tmp_path: Path) -> None:
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        table = run_campaign(load_campaign(spec_path), tmp_path / "out", client=client)
        pids = client.run(os.getpid)
        # the same campaign again on the same client, at once (test_many_sweeps_on_one_client_... does it 24 times)
        again = run_campaign(load_campaign(spec_path), tmp_path / "again", client=client)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    assert comparable(table) == reference == comparable(again)


def test_a_run_that_kills_its_dask_workers_becomes_an_error_row(tmp_path: Path) -> None:
    """On a Dask cluster a run that ends every worker that runs it (distributed's `KilledWorker`, the nannies
    restarting them) has its task's other runs run again one a task, and is an error row; the sweep goes on."""
    velocities = [3.0, 3.5, 5.0, 3.2, 3.7, 3.3]
    spec = law_spec(tmp_path, "kills_the_process_above_4_mps", velocities)
    spec.write_text(spec.read_text().replace("batch: 1", "batch: 3"))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cl, distributed.Client(cl) as client:
        rows = run_campaign(load_campaign(spec), tmp_path / "out", client=client).to_pylist()
    assert sorted(r["impact.velocity"] for r in rows) == sorted(velocities)
    bad = [r for r in rows if r["error"]]
    assert [r["impact.velocity"] for r in bad] == [5.0]
    assert bad[0]["error"].startswith("WorkerLost: the run ended every Dask worker process that ran it")
    assert all(r["max_displacement"] > 0 for r in rows if not r["error"])


def test_runs_queued_behind_a_killer_on_its_dask_worker_are_not_lost_with_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A worker's death counts against every task it held, the ones queued behind the running one too: on one
    worker with saturation "inf" (every task sent at once) and one allowed failure, the runs queued behind the
    killer are `KilledWorker` with it. Each runs again alone once the rest have ended; only the killer is an
    error row."""
    import dask

    velocities = [3.0, 5.0, 3.5, 3.2]
    spec = law_spec(tmp_path, "kills_the_process_above_4_mps", velocities)
    with dask.config.set({"distributed.scheduler.worker-saturation": "inf",
                          "distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                     silence_logs=50) as cl, distributed.Client(cl) as client:
        rows = run_campaign(load_campaign(spec), tmp_path / "out", client=client, quiet=False).to_pylist()
    assert sorted(r["impact.velocity"] for r in rows) == sorted(velocities)
    assert [r["impact.velocity"] for r in rows if r["error"]] == [5.0], [(r["impact.velocity"], r["error"])
                                                                          for r in rows if r["error"]]
    assert "runs again alone" in capsys.readouterr().err


def test_the_guide_gives_the_cluster_settings_the_code_uses() -> None:
    """The guide's `export DASK_...` block for `dask scheduler` and `dask worker` (docs/campaigns.md) is
    `dask_env()`, line for line."""
    readme = (ROOT / "docs" / "campaigns.md").read_text()
    block = readme[readme.index("export DASK_DISTRIBUTED__"):readme.index("dask scheduler --host")]
    given = dict(kv.split("=", 1) for kv in block.replace("\\\n", " ").split("#")[0].split()[1:])
    assert given == dask_env()


def test_a_stopped_dask_worker_does_not_hang_the_sweep(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A worker stopped in a run (SIGSTOP: a frozen machine) stops its heartbeats: with `WORKER_CONFIG`'s worker
    TTL (here 5 s instead of its 60 s) the scheduler drops it, its nanny starts it again, its task runs
    elsewhere, and the sweep finishes with every row and no error instead of waiting 5 minutes (Dask's TTL)."""
    import dask

    from absorber_ros.campaign.cluster import WORKER_CONFIG

    marker = tmp_path / "stopped"
    monkeypatch.setenv("ABSORBER_TEST_ONCE", str(marker))  # the cluster's workers inherit it
    spec = law_spec(tmp_path, "stops_the_process_once_above_4_mps", [3.0, 5.0, 3.5, 4.5])
    t0 = time.monotonic()
    with dask.config.set({**WORKER_CONFIG, "distributed.scheduler.worker-ttl": "5s"}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                     silence_logs=50) as cl, distributed.Client(cl) as client:
        try:
            table = run_campaign(load_campaign(spec), tmp_path / "out", client=client)
        finally:
            with contextlib.suppress(ProcessLookupError, ValueError, FileNotFoundError):
                os.kill(int(marker.read_text()), signal.SIGCONT)
    elapsed = time.monotonic() - t0
    assert marker.exists(), "no worker was stopped"
    assert table.num_rows == 4 and not any(table.column("error").to_pylist())
    assert 5.0 < elapsed < 120.0, f"{elapsed:.1f} s"


def test_a_dask_run_stuck_in_c_past_the_timeout_ends_its_workers_and_becomes_an_error_row(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]) -> None:
    """A run stuck in C that released the interpreter: the timeout's exception waits for the call's return and the
    worker's heartbeats go on, so neither stops it. `STALL_S` past the timeout (here 1 s past 2 s) the worker's
    watchdog ends the process, its nanny starts it again, and after the scheduler's allowed failures (here 1)
    the run is an error row saying it was stuck past the timeout; every other run has its row once."""
    import dask

    from absorber_ros.campaign import cluster, worker

    monkeypatch.setattr(worker, "STALL_S", 1.0)  # read by the sweep, which hands the limit to its tasks
    velocities = [3.0, 5.0, 3.5, 3.2, 3.7]
    spec = law_spec(tmp_path, "sleeps_in_c_above_4_mps", velocities)
    t0 = time.monotonic()
    with dask.config.set({**cluster.WORKER_CONFIG, "distributed.scheduler.allowed-failures": 1}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                     silence_logs=50) as cl, distributed.Client(cl) as client:
        rows = run_campaign(load_campaign(spec), tmp_path / "out", client=client, timeout=2.0).to_pylist()
    elapsed = time.monotonic() - t0
    assert sorted(r["impact.velocity"] for r in rows) == sorted(velocities)
    assert len({r["hash"] for r in rows}) == len(rows)
    bad = [r for r in rows if r["error"]]
    assert [r["impact.velocity"] for r in bad] == [5.0]
    assert bad[0]["error"].startswith("WorkerLost: the run was "), bad[0]["error"]
    assert ("s in one run, past the campaign's timeout of 2 s (stuck in compiled code, which the timeout cannot "
            "stop), and every Dask worker process that ran it ended itself") in bad[0]["error"], bad[0]["error"]
    assert all(r["max_displacement"] > 0 for r in rows if not r["error"])
    assert f"in run {bad[0]['run']}: it ends itself, and its nanny starts it again" in capfd.readouterr().err
    assert elapsed < 60, f"{elapsed:.1f} s"


def _watches(index: int) -> bool | None:
    """Whether an `OverrunWatch` called with `index` here would end this process for a stuck run."""
    from absorber_ros.campaign.cluster import OverrunWatch

    w = OverrunWatch(1.0, "test")
    w(index)
    w(-1)
    return w.active


def test_the_overrun_watch_never_ends_the_sweeps_own_process() -> None:
    """The watchdog ends only a worker process that a nanny starts again: not the sweep's process (outside a task,
    or a LocalCluster of threads in it), where it would end the sweep."""
    assert _watches(0) is False
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=50) as cl, distributed.Client(cl) as client:
        assert client.submit(_watches, 0, pure=False).result() is False


REPEATED = """\
import sys, tempfile
from pathlib import Path
import distributed
from absorber_ros.campaign import parse_spec, run_campaign

if __name__ == "__main__":
    spec = parse_spec({"set": {"control.step": 1.0e-3}, "axes": {"passive.area": [6.0e-6, 9.0e-6]},
                       "strategies": ["passive"], "seeds": 2})
    tables = []
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \\
            distributed.Client(cl) as client, tempfile.TemporaryDirectory() as d:
        for i in range(int(sys.argv[1])):
            if i % 3 == 2:
                run_campaign(spec, Path(d) / f"pool{i}", workers=2)
            t = run_campaign(spec, Path(d) / f"dask{i}", client=client)
            tables.append([(r["run"], r["peak_deceleration"]) for r in t.to_pylist()])
            print("sweep", i, flush=True)
    assert all(t == tables[0] for t in tables) and len(tables[0]) == 4
    print("same tables")
"""


@pytest.mark.slow  # a soak study: 24 sweeps, 35-42 s on this 2-core machine
def test_many_sweeps_on_one_client_finish_with_the_same_table(tmp_path: Path) -> None:
    """A long-lived client sweeps again and again (the Python API's way), with local-pool sweeps in between: a
    base scenario scattered to every worker made one hang in the workers' gather loop (18th sweep) or fail
    with "lost dependencies" (2nd, after a pool sweep)."""
    script = tmp_path / "repeated.py"
    script.write_text(REPEATED)
    n = 24
    try:
        out = subprocess.run([sys.executable, str(script), str(n)], env=env(), cwd=ROOT, capture_output=True,
                             text=True, timeout=150)
    except subprocess.TimeoutExpired as exc:
        done = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        pytest.fail(f"hung after {done.count('sweep')} of {n} sweeps on one client")
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("sweep") == n and "same tables" in out.stdout


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def dask_processes(tmp_path: Path, worker_pythonpath: str | None = None, worker_env: dict[str, str] | None = None
                   ) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """A `dask scheduler` and one `dask worker` (1 process, 1 thread) as separate processes, with the settings
    the guide gives for a campaign's cluster; the scheduler's address and the worker's process.
    `worker_pythonpath`: where the worker imports absorber_ros from (default: this checkout); `worker_env`: more
    of the worker's environment."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.is_file():
        pytest.skip("the `dask` command is not installed next to this Python")
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "logs"
    logs.mkdir()
    cpu_bound = {**env(), **dask_env()}
    worker_env = {**cpu_bound, **({"PYTHONPATH": worker_pythonpath} if worker_pythonpath else {}),
                  **(worker_env or {})}
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=cpu_bound, cwd=ROOT, stdout=subprocess.DEVNULL,
                              stderr=open(logs / "scheduler.log", "w"))]  # noqa: SIM115
    try:
        procs.append(subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard"], env=worker_env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                                      stderr=open(logs / "worker.log", "w")))  # noqa: SIM115
        with distributed.Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=120)
        yield address, procs[1]
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_dask_scheduler_and_worker_processes(spec_path: Path, reference: list[dict], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    with dask_processes(tmp_path) as (address, _):
        out = tmp_path / "out"
        assert cli.main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--quiet",
                         "--no-report"]) == 0
        assert comparable(read_results(out)) == reference
    capsys.readouterr()


def test_a_worker_running_other_code_is_refused_with_nothing_run(spec_path: Path, tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    """A worker with another absorber_ros (here: this one with one source line changed) would put its numbers
    in the table unnoticed; the sweep refuses the cluster, naming the worker and both codes."""
    other = tmp_path / "other"
    shutil.copytree(ROOT / "absorber_ros", other / "absorber_ros", ignore=shutil.ignore_patterns("__pycache__"))
    with open(other / "absorber_ros" / "metrics.py", "a") as f:
        f.write("\n# a worker's local edit\n")
    out = tmp_path / "out"
    with dask_processes(tmp_path, str(other)) as (address, _):
        assert cli.main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--quiet"]) == 2
    err = capsys.readouterr().err
    mine = code_identity()
    assert f"1 of the cluster's 1 workers run other code than this sweep (absorber_ros {mine})" in err, err
    assert "tcp://127.0.0.1:" in err and f"runs {mine.split('+')[0]}+" in err and "Nothing was run" in err
    assert not out.exists()


def test_a_worker_with_another_numerical_stack_is_refused(spec_path: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """The same absorber_ros source on a worker whose kernels run as Python (no numba there, or ABSORBER_JIT=0),
    or with another NumPy or Python, is another code: refused, naming what it runs."""
    mine = code_identity()
    if "numba off" in mine:
        pytest.skip("this process runs the Python kernels itself")
    out = tmp_path / "out"
    with dask_processes(tmp_path, worker_env={"ABSORBER_JIT": "0"}) as (address, _):
        assert cli.main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--quiet"]) == 2
    err = capsys.readouterr().err
    theirs = mine.split(", numba ")[0] + ", numba off)"
    assert f"other code than this sweep (absorber_ros {mine})" in err and f"runs {theirs}" in err, err
    assert not out.exists()


def test_a_cluster_left_without_workers_exits_2_and_keeps_the_finished_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """The cluster's only worker stops mid-sweep: its tasks would wait for ever; the sweep gives up after
    `NO_WORKERS_LIMIT_S` (3 s here) with the finished runs in its journal."""
    from absorber_ros.campaign import cluster

    monkeypatch.setattr(cluster, "NO_WORKERS_LIMIT_S", 3.0)
    monkeypatch.setattr(cluster, "NO_WORKERS_CHECK_S", 0.2)
    spec = tmp_path / "long.yaml"
    spec.write_text(textwrap.dedent("""\
        axes: {impact.mass: {linspace: [3.0, 7.0, 600]}}
        strategies: [assumed_kinematics]
        batch: 4
        """))
    out = tmp_path / "out"
    with dask_processes(tmp_path) as (address, worker):
        def stop_the_worker() -> None:
            t_end = time.monotonic() + 120
            while time.monotonic() < t_end and not (out / "journal.jsonl").is_file():
                time.sleep(0.05)
            worker.terminate()

        killer = threading.Thread(target=stop_the_worker, daemon=True)
        killer.start()
        t0 = time.monotonic()
        code = cli.main(["sweep", str(spec), "--out", str(out), "--scheduler", address, "--quiet", "--no-report"])
        waited = time.monotonic() - t0
        killer.join(5)
    err = capsys.readouterr().err
    assert code == 2, err
    assert f"`--scheduler`: the cluster at {address} has had no workers for 3 s" in err, err
    assert "rerun with --resume" in err and waited < 90
    done = list(iter_journal(out))
    assert 0 < len(done) < 600 and len({r["hash"] for r in done}) == len(done)
    assert all(r["error"] is None for r in done)


def test_a_task_on_a_worker_with_other_code_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    """The check a worker joining after the start meets: its first task refuses to run."""
    from absorber_ros.campaign import worker

    assert worker.check_identity(code_identity()) == code_identity()
    with pytest.raises(worker.WorkerMismatch, match=r"this worker runs absorber_ros .*, the sweep 0\.0\.9\+other"):
        worker.run_batch({}, [], None, "0.0.9+other")


def test_unreachable_scheduler_exits_2_with_nothing_run(spec_path: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    address = f"tcp://127.0.0.1:{free_port()}"
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert cli.main(["sweep", str(spec_path), "--out", str(out), "--scheduler", address, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"`--scheduler`: cannot reach a Dask scheduler at '{address}'" in err
    assert time.monotonic() - t0 < 60
    assert not out.exists()


def law_spec(tmp_path: Path, law: str, velocities: list[float]) -> Path:
    """A passive sweep over `velocities` with the user force law `tests.campaign_laws:<law>`, a run a task."""
    spec = tmp_path / f"{law}.yaml"
    spec.write_text(textwrap.dedent(f"""\
        set: {{control.step: 5.0e-4, disturbance.custom: "tests.campaign_laws:{law}"}}
        axes: {{impact.velocity: {velocities}}}
        strategies: [passive]
        batch: 1
        """))
    return spec


@pytest.mark.parametrize("workers", [1, 2])
def test_a_run_that_kills_its_worker_becomes_an_error_row_and_the_sweep_goes_on(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], workers: int) -> None:
    """A run that ends its worker process (here `os._exit`, as a crashing extension module or the out-of-memory
    killer would): the pool starts again, the runs that were running are run again alone, and the one that ends
    its worker alone too is an error row; every other run has its row, once."""
    velocities = [3.0, 3.5, 5.0, 3.2, 3.7]
    out = tmp_path / "out"
    argv = ["sweep", str(law_spec(tmp_path, "kills_the_process_above_4_mps", velocities)), "--out", str(out),
            "--workers", str(workers), "--no-report"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    rows = read_results(out).to_pylist()
    assert sorted(r["impact.velocity"] for r in rows) == sorted(velocities)
    bad = [r for r in rows if r["error"]]
    assert [r["impact.velocity"] for r in bad] == [5.0]
    assert bad[0]["error"].startswith("WorkerLost: the run ended its worker process (a crash")
    assert bad[0]["error"].endswith("also when run alone") and bad[0]["max_displacement"] is None
    assert all(r["max_displacement"] > 0 for r in rows if not r["error"])
    assert "a worker process died while these runs ran: " in err and "each of them runs again alone" in err
    assert f"run {bad[0]['run']} ended its worker process" in err


def test_a_worker_that_dies_once_costs_no_row(tmp_path: Path) -> None:
    """A worker that dies once (the out-of-memory killer picking it, a user's kill) and not again: the runs it
    and the other worker were running run again alone and succeed, so the table is the one of a sweep where
    nothing died: every row once, no error."""
    velocities = [3.0, 5.0, 3.5, 4.5, 3.2, 3.7]
    spec = law_spec(tmp_path, "kills_the_process_once_above_4_mps", velocities)
    marker = tmp_path / "died"
    tables = []
    for out in (tmp_path / "dies", tmp_path / "clean"):
        p = subprocess.run([*sweep_argv(spec, out)[:-2], "--no-report"], cwd=ROOT, capture_output=True, text=True,
                           env={**env(), "ABSORBER_TEST_ONCE": str(marker)}, timeout=300)
        assert p.returncode == 0, p.stderr
        assert ("a worker process died while these runs ran" in p.stderr) == (out.name == "dies"), p.stderr
        tables.append(comparable(read_results(out)))
        assert marker.exists()
    assert tables[0] == tables[1]
    assert len(tables[0]) == len(velocities) and not any(r["error"] for r in tables[0])


def test_a_sweep_whose_runs_all_kill_their_worker_ends_with_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """When run after run ends its worker (a machine where every run crashes), the pool is not started again for
    ever: after `MAX_BREAKS` failures with no batch finished between them the sweep ends, exit 2, rows kept."""
    from absorber_ros.campaign import executors

    monkeypatch.setattr(executors, "MAX_BREAKS", 3)
    out = tmp_path / "out"
    argv = ["sweep", str(law_spec(tmp_path, "kills_the_process_above_4_mps", [4.5, 5.0, 5.5, 6.0])), "--out",
            str(out), "--workers", "1", "--quiet", "--no-report"]
    assert cli.main(argv) == 2
    assert ("`--workers`: worker processes died or stalled 4 times with no batch finished in between; the finished "
            "runs are kept: rerun with --resume") in capsys.readouterr().err
    rows = list(iter_journal(out))
    assert [r["impact.velocity"] for r in rows] == [4.5] and rows[0]["error"].startswith("WorkerLost: ")


@pytest.mark.parametrize(("law", "timeout", "why"), [
    ("stops_the_process_above_4_mps", None, "showed no sign of life for"),
    ("holds_the_interpreter_above_4_mps", None, "is stuck in a call that holds the interpreter"),
    # 8 s: the other runs (0.2 s alone) took 3-4 s with the suite's parallel workers, past a 1 s timeout
    ("sleeps_in_c_above_4_mps", 8.0, "past the campaign's timeout of 8 s (stuck in compiled code"),
], ids=["SIGSTOP", "holds-GIL", "past-timeout"])
def test_a_run_that_stalls_its_worker_is_killed_and_becomes_an_error_row(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, law: str,
        timeout: float | None, why: str) -> None:
    """A worker that shows no sign of life (stopped, or a call holding the interpreter stops its heartbeat), or
    sits in one run past the timeout (C that the timeout's exception cannot interrupt), is killed after
    `STALL_S`; its run, stalling alone too, is an error row, and the sweep finishes instead of waiting for ever."""
    from absorber_ros.campaign import worker

    monkeypatch.setattr(worker, "STALL_S", 2.0)
    velocities = [3.0, 5.0, 3.5, 3.2]
    out = tmp_path / "out"
    argv = ["sweep", str(law_spec(tmp_path, law, velocities)), "--out", str(out), "--workers", "2", "--no-report"]
    if timeout is not None:
        argv += ["--timeout", str(timeout)]
    t0 = time.monotonic()
    assert cli.main(argv) == 0
    elapsed = time.monotonic() - t0
    err = capsys.readouterr().err
    rows = read_results(out).to_pylist()
    assert sorted(r["impact.velocity"] for r in rows) == sorted(velocities)
    bad = [r for r in rows if r["error"]]
    assert [r["impact.velocity"] for r in bad] == [5.0], err
    assert bad[0]["error"].startswith("WorkerLost: the run ") and why in bad[0]["error"], bad[0]["error"]
    assert err.count(": killed") == 2, err
    assert elapsed < 120, f"took {elapsed:.0f} s"
    assert not _stopped_workers(), "a stopped worker was left"


def _stopped_workers() -> list[int]:
    """Stopped processes that this test's sweep left: this process's descendants, and forkserver children that lost
    their parent. (Not every stopped process of the session: a test running beside this one on another pytest-xdist
    worker stops its own, e.g. a controller node, and one was counted here.)"""
    from absorber_ros.lifeline import proc_stat

    stats = {int(d.name): proc_stat(int(d.name)) for d in Path("/proc").iterdir() if d.name.isdigit()}
    parent = {pid: st[1] for pid, st in stats.items() if st is not None}
    mine, frontier = set(), {os.getpid()}
    while frontier:
        frontier = {pid for pid, pp in parent.items() if pp in frontier} - mine
        mine |= frontier

    def orphan_worker(pid: int) -> bool:
        try:
            return (parent.get(pid) == 1 and b"multiprocessing.forkserver" in Path(f"/proc/{pid}/cmdline").read_bytes()
                    and os.getsid(pid) == os.getsid(0))
        except OSError:  # gone meanwhile
            return False

    return [pid for pid, st in stats.items() if st is not None and st[0] == "T" and (pid in mine or orphan_worker(pid))]


SCRIPT = """\
import faulthandler
faulthandler.dump_traceback_later(150, exit=True)  # a hang (seen once, under a loaded test run) shows its stacks
from absorber_ros.campaign import parse_spec, run_campaign
spec = parse_spec({{"set": {{"control.step": 5.0e-4}}, "axes": {{"impact.velocity": [3.0, 4.0]}},
                   "strategies": ["passive"]}}, "script")
{call}
"""


@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_without_the_main_guard_is_told_what_to_write(tmp_path: Path, guarded: bool) -> None:
    """The local pool's workers import the main script (multiprocessing's rule): one that starts a sweep outside
    ``if __name__ == "__main__":`` gets the sweep refused in each worker, and a parent error that names the fix,
    not a bare "worker died"; with the guard the same script runs."""
    call = f'run_campaign(spec, {str(tmp_path / "out")!r}, workers=2)'
    if guarded:
        call = f'if __name__ == "__main__":\n    print("rows", {call}.num_rows)'
    script = tmp_path / "study.py"
    script.write_text(SCRIPT.format(call=call))
    p = subprocess.run([sys.executable, str(script)], env=env(), capture_output=True, text=True, timeout=240,
                       cwd=tmp_path)
    if guarded:
        assert p.returncode == 0, p.stderr
        assert "rows 2" in p.stdout
        return
    assert p.returncode == 1
    assert "`run_campaign`: called as a worker process imports the main script" in p.stderr
    assert "`--workers`: a worker process died" in p.stderr
    assert ('no run had finished: a script that calls `run_campaign` with the local pool must make the call under '
            '`if __name__ == "__main__":`') in p.stderr
    assert not list(iter_journal(tmp_path / "out"))


def scheduler_tasks(address: str) -> int:
    """How many tasks the scheduler at `address` holds (every client's; this one's own hold none)."""
    with distributed.Client(address, timeout=60) as c:
        return int(c.run_on_scheduler(lambda dask_scheduler: len(dask_scheduler.tasks)))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_dask_sweep_stopped_by_a_signal_exits_cleanly_and_leaves_the_cluster_idle(
        spec_path: Path, reference: list[dict], tmp_path: Path, sig: signal.Signals) -> None:
    """A batch system's SIGTERM (or Ctrl-C) of a sweep on a cluster: status 143 (130), no traceback, the finished
    runs in the journal, the directory's lock released, none of its tasks left on the scheduler (the cluster is
    not kept busy for a sweep that is gone), and --resume on the same cluster completes the table."""
    with dask_processes(tmp_path) as (address, _):
        out = tmp_path / "out"
        cmd = [sys.executable, "-m", "absorber_ros", "sweep", str(spec_path), "--out", str(out), "--scheduler",
               address, "--quiet", "--no-report"]
        log = tmp_path / "stderr.txt"
        with log.open("wb") as fh:
            proc = subprocess.Popen(cmd, cwd=ROOT, env=env(), stdout=fh, stderr=fh)
        try:
            wait_for_rows(proc, out, 4, log.read_text)
            proc.send_signal(sig)
            proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        err = log.read_text()
        assert proc.returncode == 128 + sig and "Traceback" not in err, err[-2000:]
        done = [r["hash"] for r in iter_journal(out)]
        assert 4 <= len(done) < len(reference), "stopped too late to test a resume"
        with (out / "sweep.lock").open() as lock:  # released: another process takes it at once
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        deadline = time.monotonic() + 30
        while (left := scheduler_tasks(address)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert left == 0, f"{left} tasks of the stopped sweep left on the scheduler"
        res = subprocess.run([*cmd, "--resume"], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr
        assert comparable(read_results(out)) == reference


def test_a_result_lost_with_the_last_worker_ends_the_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    """A task finished, then its worker went before the rows were fetched: `Future.result()` waited for ever (a serial
    test run hung 10 min in it). The wait is taken in slices, each checking for workers: with none left it ends with
    the no-workers refusal; with a worker back the rows come (stand-ins for the future and the client)."""
    from absorber_ros.campaign import cluster
    from absorber_ros.campaign.spec import CampaignError

    monkeypatch.setattr(cluster, "NO_WORKERS_CHECK_S", 0.01)
    monkeypatch.setattr(cluster, "NO_WORKERS_LIMIT_S", 0.05)

    class Lost:
        def __init__(self, after: int | None) -> None:
            self.calls, self.after = 0, after

        def result(self, timeout: float | None = None) -> list:
            assert timeout == cluster.NO_WORKERS_CHECK_S  # never an unbounded wait
            self.calls += 1
            if self.after is not None and self.calls > self.after:
                return ["rows"]
            time.sleep(timeout)
            raise TimeoutError

    class Client:
        workers = 0

        def nthreads(self) -> dict:
            return {"w": 1} if self.workers else {}

        class scheduler:  # noqa: N801 - the client's attribute
            address = "tcp://127.0.0.1:1"

    ex = object.__new__(cluster.DaskExecutor)  # (its constructor asks the workers which code they run)
    ex.client = Client()
    with pytest.raises(CampaignError, match="has had no workers for 0.05 s"):
        ex._result(Lost(None))
    ex.client.workers = 1
    assert ex._result(Lost(3)) == ["rows"]
