"""Signals end things, always (issue 27, principle 5): SIGINT (once or twice), SIGTERM and SIGHUP end every command
within a few seconds with 128 + the signal (130, 143, 129: msgs_doc/protocol.md, "Exit codes"), committing or
labelling what was done; no library (CasADi, multiprocessing's exit handler) swallows or outlives one."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import env, running_plant, wait_for

from absorber_ros.ros.graph import next_domain_id
from absorber_ros.signals import CLEANUP_S, Terminated, kept_through

ROOT = Path(__file__).resolve().parents[2]
SPEC = """\
set: {control.step: 1.0e-4}
axes: {impact.mass: {linspace: [2.5, 7.5, 400]}}
strategies: [passive, assumed_kinematics]
"""


def _start(argv, cwd, domain=None):
    return subprocess.Popen([sys.executable, "-m", "absorber_ros", *argv], cwd=cwd, env=env(domain or next_domain_id()),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _signal_at(p, times, sig):
    """Send `sig` at each of `times` (s after now); the command must still be at work then (else the test is void)."""
    t0 = time.monotonic()
    for i, t in enumerate(times):
        time.sleep(max(0.0, t0 + t - time.monotonic()))
        if i == 0:
            assert p.poll() is None, f"the command ended ({p.returncode}) before the signal at {t} s: give it more work"
        p.send_signal(sig)  # (a later one may find it gone: the first ended it at once, while it imported)
    return time.monotonic()


def _ended(p, since, within):
    try:
        out, err = p.communicate(timeout=within)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"still running {within} s after the signal\n{err[-3000:]}") from None
    return out, err, time.monotonic() - since


@pytest.mark.parametrize("at", [0.4, 1.2, 2.0, 2.8, 4.0])
def test_sweep_ctrl_c_twice_early_exits_130(tmp_path, at):
    """Two Ctrl-C 10 ms apart at moments of a sweep's start (imports, forkserver, the first batches): before, it never
    exited (multiprocessing's exit handler joined workers blocked on their queue) or died by the signal (-2)."""
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    p = _start(["sweep", str(spec), "--out", str(tmp_path / "out"), "--workers", "2", "--quiet"], tmp_path)
    since = _signal_at(p, (at, at + 0.01), signal.SIGINT)
    _, err, took = _ended(p, since, CLEANUP_S + 15)
    assert p.returncode == 130, err[-3000:]
    assert "Traceback" not in err and took < CLEANUP_S + 5, (took, err[-3000:])


def _with_environ(fragment: str) -> list[int]:
    """The processes whose environment holds `fragment`."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if fragment.encode() in (d / "environ").read_bytes():
                    found.append(int(d.name))
            except OSError:
                continue
    return found


def test_sweep_ctrl_c_on_a_first_run_ends_the_compiling_forkserver(tmp_path):
    """A first sweep (numba's cache empty: the forkserver compiles the kernels for ~40 s before it serves). Ctrl-C
    ended the sweep at once, but the forkserver compiled on for ~40 s, holding the terminal's output and a core
    (it notices its parent's end only once loaded). Now the sweep ends it: everything is gone within seconds."""
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    cache = tmp_path / "numba-cache-first-run"
    e = dict(env(next_domain_id()), NUMBA_CACHE_DIR=str(cache))
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "sweep", str(spec), "--out", str(tmp_path / "out"),
                          "--workers", "2", "--quiet"], cwd=tmp_path, env=e, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert wait_for(lambda: len(_with_environ(str(cache))) >= 2 or p.poll() is not None, 60)  # the forkserver is up
    time.sleep(1.0)
    since = _signal_at(p, (0.0, 0.01), signal.SIGINT)
    _, err, took = _ended(p, since, 60)  # (communicate: until every holder of its output closed it)
    assert p.returncode == 130 and "Traceback" not in err, err[-3000:]
    assert took < 10, (took, err[-2000:])
    assert wait_for(lambda: not _with_environ(str(cache)), 10), _with_environ(str(cache))


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_sweep_sigterm_and_sighup(tmp_path, sig, code):
    spec = tmp_path / "spec.yaml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    p = _start(["sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet"], tmp_path)
    assert wait_for(lambda: (out / "journal.jsonl").is_file() and (out / "journal.jsonl").stat().st_size > 0, 60)
    since = _signal_at(p, (0.0,), sig)
    _, err, took = _ended(p, since, 30)
    assert p.returncode == code and "Traceback" not in err, err[-3000:]
    assert took < 10
    from absorber_ros.campaign import read_results

    assert 0 < read_results(out).num_rows < 800  # the finished runs kept in the journal, for --resume


def test_sim_nmpc_ctrl_c_stops_it(tmp_path):
    """CasADi's IPOPT interface turns a KeyboardInterrupt into a warning and runs on; now the sim stops, 130, and
    reports no numbers."""
    p = _start(["sim", "--controller", "nmpc", "--json", "--set", "control.step=2.5e-5"], tmp_path)  # ~4x the solves
    since = _signal_at(p, (5.0,), signal.SIGINT)  # the imports and the first solves
    out, err, took = _ended(p, since, 30)
    assert p.returncode == 130, err[-2000:]
    assert out.strip() == "" and "Traceback" not in err and took < 5, (took, out[:500], err[-2000:])


def test_kept_through_raises_what_a_library_swallowed():
    def swallowing_library():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
        except KeyboardInterrupt:
            pass  # what CasADi does
        return "ran on"

    assert swallowing_library() == "ran on"
    with pytest.raises(KeyboardInterrupt), kept_through("a test call"):
        swallowing_library()

    old = signal.signal(signal.SIGTERM, lambda s, f: (_ for _ in ()).throw(Terminated(s)))
    try:
        def swallow_term():
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.2)
            except Terminated:
                pass

        with pytest.raises(Terminated), kept_through("a test call"):
            swallow_term()

        def term_as_error():  # a library that turns the signal into an error of its own
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.2)
            except Terminated:
                raise RuntimeError("KeyboardInterruptException") from None

        with pytest.raises(Terminated), kept_through("a test call"):
            term_as_error()
        with pytest.raises(RuntimeError, match="its own"), kept_through("a test call"):
            raise RuntimeError("an error of its own, no signal")
    finally:
        signal.signal(signal.SIGTERM, old)


def test_a_signal_while_casadi_builds_the_nmpc_solver_ends_the_build():
    """CasADi's Python operators call back into Python (a shape query) and drop an exception raised there: a SIGTERM
    while the NMPC's problem was built (~0.3 s) vanished, and `compare` ran on (exit 0) or hung to the 25 s
    deadline. Now the build is a `kept_through` call: every signal during it ends it."""
    import threading

    pytest.importorskip("casadi")
    from absorber_ros.control.registry import make_controller
    from absorber_ros.scenario_file import load_scenario

    s = load_scenario("default")
    t0 = time.perf_counter()
    make_controller("nmpc", s)
    build_s = time.perf_counter() - t0

    def term(signum, _frame):  # what the command's policy does, without its exit deadline
        raise Terminated(signum)

    old = signal.signal(signal.SIGTERM, term)
    missed = []
    try:
        for i in range(12):
            delay = build_s * (i + 0.5) / 12
            timer = threading.Timer(delay, os.kill, (os.getpid(), signal.SIGTERM))
            timer.start()
            try:
                make_controller("nmpc", s)
                time.sleep(max(0.0, delay - (time.perf_counter() - t0)) + 0.05)  # a late signal still lands here
                missed.append(round(delay, 3))
            except Terminated:
                pass
            finally:
                timer.join()
                t0 = time.perf_counter()
    finally:
        signal.signal(signal.SIGTERM, old)
    assert not missed, f"signals swallowed while building (at s): {missed}"


@pytest.mark.parametrize(("sigs", "code"), [((signal.SIGHUP,), 129), ((signal.SIGTERM,), 143),
                                            ((signal.SIGINT, signal.SIGINT), 130)])
def test_run_ends_by_signal_committed_and_labelled(tmp_path, sigs, code):
    """SIGHUP (terminal closed) left the run in OUT.partial-PID; SIGTERM exited 130. Now each ends with its code and
    the run folder committed, its summary saying the run was aborted."""
    out = tmp_path / "run"
    p = _start(["run", "--controller", "two_stage", "--timing", "realtime", "--real-time-factor", "0.002",
                "--out", str(out), "--json"], tmp_path)
    try:
        assert wait_for(lambda: running_plant(out), 90), "the run did not start"
        time.sleep(0.5)
        since = time.monotonic()
        for s in sigs:
            p.send_signal(s)
            time.sleep(0.05)
        _, err, took = _ended(p, since, 40)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == code, err[-3000:]
    assert "Traceback" not in err and took < CLEANUP_S, (took, err[-3000:])
    assert out.is_dir() and not list(tmp_path.glob("run.partial-*")), list(tmp_path.iterdir())
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and s["aborted"]
    assert f"the run, marked aborted, is in {out}" in err


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129), (signal.SIGINT, 130)])
def test_compare_ends_by_signal_with_its_code(tmp_path, sig, code):
    out = tmp_path / "fig"
    p = _start(["compare", "--out", str(out), "--controllers", "passive,nmpc", "--set", "control.step=2.5e-5"],
               tmp_path)  # about a minute of work
    since = _signal_at(p, (4.0,), sig)
    _, err, took = _ended(p, since, 30)
    assert p.returncode == code and "Traceback" not in err and took < 10, (took, err[-2000:])
    assert not out.exists()  # staged outputs dropped: nothing half written


def test_the_exit_code_table_has_the_signal_codes():
    """msgs_doc/protocol.md's one exit-code table names the codes `absorber_ros.signals` gives."""
    from absorber_ros.signals import HANDLED, exit_status

    text = (ROOT / "msgs_doc" / "protocol.md").read_text()
    table = text[text.index("| code | meaning |"):]
    for s in HANDLED:
        name = signal.Signals(s).name
        assert f"| {exit_status(s)} | {name}" in table, name


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_ros_replay_ends_by_sigterm_and_sighup(tmp_path, sig, code):
    from faults_support import write_run

    mcap = tmp_path / "run.mcap"
    write_run(mcap)
    p = _start(["replay", str(mcap), "--rate", "0.01", "--loop"], tmp_path)
    since = _signal_at(p, (5.0,), sig)
    _, err, took = _ended(p, since, 30)
    assert p.returncode == code and "Traceback" not in err and took < 5, (took, err[-2000:])


def _maps(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return ""


@pytest.mark.parametrize("after", [0.0, 0.2])
def test_the_console_script_ends_by_ctrl_c_while_it_loads(tmp_path, after):
    """The installed `absorber` script (not `python -m`) printed a KeyboardInterrupt traceback for a Ctrl-C during
    its imports: its entry point is now the module that sets the load-time handlers first. The Ctrl-C comes once
    the command loads its libraries (numpy mapped: past the interpreter's own start-up, which no program controls)."""
    script = Path(sys.executable).with_name("absorber")
    if not script.exists():
        pytest.skip(f"no installed console script beside {sys.executable} (make setup installs it)")
    p = subprocess.Popen([str(script), "sim", "--json"], cwd=tmp_path, env=env(next_domain_id()),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert wait_for(lambda: "numpy" in _maps(p.pid) or p.poll() is not None, 60, step=0.002)
    time.sleep(after)
    assert p.poll() is None, "the command ended before the signal"
    p.send_signal(signal.SIGINT)
    _, err, _ = _ended(p, time.monotonic(), 30)
    assert p.returncode == 130 and "Traceback" not in err, (p.returncode, err[-2000:])
