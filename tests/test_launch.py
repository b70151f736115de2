"""`ros2 launch absorber_ros absorber.launch.py` as a user runs it: the upstream `ros2 launch`, the installed package.

Every launch argument reaches the nodes typed; a bad one is refused before anything starts; a failed run fails
the launch with its reason as the last error line; killing `ros2 launch` leaves no process behind and a run folder
that `absorber analyze` reads as incomplete.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import answers, assert_equals_in_process
from ros2_tools import Launch, require_current_install, run_launch

from absorber_ros.launcher import LAUNCH_ARGS
from absorber_ros.lifeline import running
from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros
TIMING_KEYS = {"controller_step_us", "version"}
SLOW_RUN = ("timing:=realtime", "real_time_factor:=0.01")
"""A realtime run of about 4 wall seconds (379 steps of 0.1 ms at a hundredth of real time): time to act mid-run."""
RUN_STARTED = r"\]: run \S+ started"


@pytest.fixture(autouse=True)
def _installed() -> None:
    require_current_install()


def _run_folder(cwd: Path) -> Path:
    runs = [p for p in (cwd / "runs").iterdir()]
    assert len(runs) == 1, runs
    return runs[0]


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def _last_error(output: str) -> str:
    errors = [ln for ln in output.splitlines() if "[ERROR]" in ln]
    assert errors, output[-3000:]
    return errors[-1]


def _analyze(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", str(path), "--json"], capture_output=True,
                          text=True, timeout=300, cwd=path.parent)


def test_show_args_lists_every_argument_with_its_default(tmp_path: Path) -> None:
    from ros2_tools import ros2

    r = ros2(next_domain_id(), "launch", "absorber_ros", "absorber.launch.py", "--show-args", cwd=tmp_path,
             check=True)
    for a in LAUNCH_ARGS:
        assert f"'{a.name}':" in r.stdout, (a.name, r.stdout)
        assert f"(default: '{a.default}')" in r.stdout.split(f"'{a.name}':", 1)[1].split("\n\n")[0], a.name
    assert list(tmp_path.iterdir()) == []


BAD = [
    ("scenario:=no_such_file", "`scenario`", "default, elastic, noisy"),
    ("strategy:=fastest", "`strategy`", "assumed_kinematics"),
    ("timing:=fast", "`timing`", "lockstep, realtime"),
    ("real_time_factor:=abc", "`real_time_factor`", "(0, 100]"),
    ("real_time_factor:=0", "`real_time_factor`", "(0, 100]"),
    ("real_time_factor:=nan", "`real_time_factor`", "(0, 100]"),
    ("command_timeout:=-1.0", "`command_timeout`", "(0, 3600]"),
    ("abort_after:=inf", "`abort_after`", "(0, 3600]"),
    ("wait_for_subscribers:=1.5", "`wait_for_subscribers`", "[0, 100]"),
    ("namespace:=1rig", "`namespace`", "must not have a token that starts with a number"),
    ("record:=maybe", "`record`", "true, false"),
    ("overwrite:=2", "`overwrite`", "true, false"),
    ("out_dir:=FILE", "`out_dir`", "is an existing file"),
    ("out_dir:=/proc/absorber_run", "`out_dir`", "out_dir"),
]


@pytest.mark.parametrize(("arg", "names", "allowed"), BAD, ids=[b[0].split(":=")[0] + "=" + b[0].split(":=")[1][:8]
                                                                for b in BAD])
def test_bad_argument_is_refused_before_anything_starts(tmp_path: Path, arg: str, names: str, allowed: str) -> None:
    (tmp_path / "FILE").write_text("not a folder")
    code, out = run_launch(next_domain_id(), tmp_path, arg.replace("FILE", str(tmp_path / "FILE")), timeout=120)
    assert code != 0, out
    last = _last_error(out)
    assert names in last and allowed in last, last
    assert "process started" not in out, out
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".launch-")) == ["FILE"]


def test_a_folder_holding_files_is_refused_unless_overwrite(tmp_path: Path) -> None:
    old = tmp_path / "old"
    old.mkdir()
    (old / "notes.txt").write_text("earlier run")
    code, out = run_launch(next_domain_id(), tmp_path, f"out_dir:={old}", timeout=120)
    assert code != 0 and "process started" not in out, out
    last = _last_error(out)
    assert "`out_dir`" in last and "overwrite:=true" in last, last
    assert [p.name for p in old.iterdir()] == ["notes.txt"] and (old / "notes.txt").read_text() == "earlier run"
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".launch-")) == ["old"]


def test_default_launch_runs_one_recorded_impact_equal_to_in_process(tmp_path: Path) -> None:
    code, out = run_launch(next_domain_id(), tmp_path)
    assert code == 0, out[-4000:]
    folder = _run_folder(tmp_path)
    stamp, rest = folder.name[:19], folder.name[19:]
    time.strptime(stamp, "%Y_%m_%d-%H_%M_%S")  # rosbag2's bag-name format, as `absorber run`
    assert rest == "_default_assumed_kinematics"
    assert {"summary.json", "run.mcap", "trace.csv", "run_metadata.json", "recording.json"} <= \
        {p.name for p in folder.iterdir()}
    s = _summary(folder)
    assert s["complete"] is True and s["timing"] == "lockstep"
    # the plant is activated only once the controller is active: nothing foreign, nothing late on a first run
    assert (s["foreign_messages"], s["late_commands"], s["missed_deadlines"]) == (0, 0, 0)
    assert_equals_in_process(s, "default", "assumed_kinematics", TIMING_KEYS, out[-3000:])
    r = _analyze(folder / "run.mcap")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["complete"] is True
    assert "[ERROR]" not in out, out


def test_every_argument_reaches_the_nodes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """scenario, strategy, timing, real_time_factor, command_timeout, abort_after, namespace, out_dir, overwrite,
    record, wait_for_subscribers (0) and prefix in one run, each seen where it acts. The nodes' parameter files
    are the run folder's, as `absorber run`'s; nothing is left in the temporary folder (launch_ros writes a
    dict of parameters to a file there that it never removes)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setenv("TMPDIR", str(tmp))  # the launch's own, which run_launch hands on
    marker = tmp_path / "prefixed"
    wrap = tmp_path / "wrap.sh"
    wrap.write_text(f'#!/bin/sh\necho "$@" >> {marker}\nexec "$@"\n')
    wrap.chmod(0o755)
    out_dir = tmp_path / "r2"
    out_dir.mkdir()
    (out_dir / "old.txt").write_text("replaced as a whole")
    code, out = run_launch(next_domain_id(), tmp_path, "scenario:=noisy", "strategy:=passive", "timing:=realtime",
                           "real_time_factor:=0.5", "command_timeout:=1.5", "abort_after:=5.0", "namespace:=rig2",
                           f"out_dir:={out_dir}", "overwrite:=true", "record:=false", "wait_for_subscribers:=0",
                           f"prefix:={wrap}")
    assert code == 0, out[-4000:]
    s = _summary(out_dir)
    assert s["complete"] is True and (s["scenario"], s["controller"]) == ("noisy", "passive")
    assert s["timing"] == "realtime" and s["real_time_factor"] == 0.5
    assert sorted(p.name for p in out_dir.iterdir()) == ["controller_params.yaml", "latency_us.csv",
                                                         "plant_params.yaml", "summary.json", "trace.csv"]  # no mcap
    assert "[rig2.plant_node]" in out and "[rig2.controller_node]" in out
    started = marker.read_text().splitlines()
    assert len(started) == 2 and {Path(ln.split()[0]).name for ln in started} == {"plant_node", "controller_node"}
    files = sorted(Path(ln.split()[i + 1]).name for ln in started for i, w in enumerate(ln.split())
                   if w == "--params-file")
    assert files == ["controller_params.yaml", "plant_params.yaml"], started
    params = "\n".join((out_dir / f).read_text() for f in files)
    assert "command_timeout: 1.5" in params and "abort_after: 5.0" in params and "autostart: false" in params
    assert "/rig2/plant_node:" in params and "/rig2/controller_node:" in params
    assert not list(tmp.iterdir()), list(tmp.iterdir())


def test_a_node_that_dies_fails_the_launch_with_its_reason(tmp_path: Path) -> None:
    la = Launch(next_domain_id(), tmp_path, *SLOW_RUN)
    assert la.wait_for(RUN_STARTED, 240), la.output[-3000:]
    os.kill(la.pids()["controller_node"], signal.SIGKILL)
    code = la.wait(120)
    assert code == 1, la.output[-3000:]
    last = _last_error(la.output)
    assert "controller_node exited with code -9 during the run" in last, last
    s = _summary(_run_folder(tmp_path))
    assert s["complete"] is False and s["aborted"], s


def test_a_run_that_does_not_complete_fails_the_launch(tmp_path: Path) -> None:
    """A controller that stops answering (SIGSTOP) once it has answered: the plant aborts the run after
    `abort_after`. (Stopped before its first answer, the plant would wait `start_timeout`, 60 s: seen under load.)"""
    dom = next_domain_id()
    with answers(dom) as answered:
        la = Launch(dom, tmp_path, *SLOW_RUN, "abort_after:=1.0")
        assert answered(240), la.output[-3000:]
    pid = la.pids()["controller_node"]
    os.kill(pid, signal.SIGSTOP)
    try:
        assert la.wait_for("run aborted", 60), la.output[-3000:]
    finally:
        os.kill(pid, signal.SIGCONT)
    code = la.wait(120)
    assert code == 1
    last = _last_error(la.output)
    assert "run aborted" in last and "no valve command" in last, last
    s = _summary(_run_folder(tmp_path))
    assert s["complete"] is False and "no valve command" in s["aborted"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_killing_ros2_launch_leaves_no_orphan_and_an_incomplete_run(tmp_path: Path, sig: signal.Signals) -> None:
    la = Launch(next_domain_id(), tmp_path, *SLOW_RUN)
    assert la.wait_for(RUN_STARTED, 240), la.output[-3000:]
    pids = la.pids()
    assert set(pids) == {"plant_node", "controller_node", "recorder"}, pids
    time.sleep(1.0)  # mid-run (~4 s), a chunk recorded (flushed every 0.5 s): a signal at the first step left none
    la.proc.send_signal(sig)
    la.wait(60)
    t_end = time.monotonic() + 15
    while any(running(p) for p in pids.values()) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert not [n for n, p in pids.items() if running(p)], f"orphans after {sig.name}: {pids}\n{la.output[-3000:]}"
    # SIGINT: the launch stops its processes and renames the run folder. SIGTERM: upstream launch cancels itself
    # without stopping them ("can result in orphaned processes"), SIGKILL: it cannot; the nodes stop by the
    # parent-death watch and the run stays in the staging folder OUT.partial-<pid>, as `absorber run` leaves it
    folder = _run_folder(tmp_path)
    assert folder.name.endswith(f".partial-{la.proc.pid}") == (sig is not signal.SIGINT), folder
    s = _summary(folder)
    assert s["complete"] is False and s["aborted"], s
    r = _analyze(folder / "run.mcap")
    assert r.returncode == 3, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert json.loads(r.stdout)["complete"] is False
    if sig is signal.SIGINT:
        assert la.proc.returncode == 1, la.output[-3000:]
        assert "the run failed" in _last_error(la.output)
