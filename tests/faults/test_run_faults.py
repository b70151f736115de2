"""Issue 9, the ROS-process half: runs never mix, fail safe, nothing lost (real processes, own domains)."""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import time
from pathlib import Path

import pytest
from conftest import answers
from support import absorber, pids_with, start, started, summary, wait_for

from absorber_ros.ros.graph import next_domain_id
from absorber_ros.scenario_file import load_scenario
from absorber_ros.sim import simulate

pytestmark = pytest.mark.ros


def realtime_run(dom: int, out: Path, rtf: str, during, *extra: str) -> tuple[int, str, str]:
    """`absorber run` in realtime at `rtf` into `out`; `during()` once its impact has started; (code, out, err)."""
    p = start(dom, "run", "--timing", "realtime", "--real-time-factor", rtf, "--out", str(out), *extra)
    try:
        started(p, out)
        during()
        o, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, o, err


def _tree_digest(d: Path) -> dict[str, str]:
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("earlier") / "run"
    r = absorber(next_domain_id(), "run", "--controller", "passive", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    return out


def test_out_holding_a_run_is_refused_untouched(earlier_run, tmp_path):
    before = _tree_digest(earlier_run)
    for extra in ((), ("--command-timeout", "-1"), ("--timeout", "nan")):
        r = absorber(next_domain_id(), "run", "--out", str(earlier_run), *extra)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert _tree_digest(earlier_run) == before, extra
    assert "--overwrite" in absorber(next_domain_id(), "run", "--out", str(earlier_run)).stderr
    assert sorted(p.name for p in earlier_run.parent.iterdir()) == ["run"]  # no staging folder left behind


def test_overwrite_replaces_the_run_as_a_whole(earlier_run, tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes_from_an_old_run.txt").write_text("old")
    r = absorber(next_domain_id(), "run", "--controller", "passive", "--out", str(out), "--overwrite", "--json",
                 "--no-record")
    assert r.returncode == 0, r.stderr
    assert not (out / "notes_from_an_old_run.txt").exists() and (out / "summary.json").is_file()
    assert summary(out)["complete"] is True
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


@pytest.mark.parametrize("flags, word", [
    (("--timeout", "nan"), "--timeout"), (("--timeout", "-1"), "--timeout"),
    (("--real-time-factor", "1000"), "--real-time-factor"), (("--real-time-factor", "inf"), "--real-time-factor"),
    (("--command-timeout", "0"), "--command-timeout"), (("--abort-after", "nan"), "--abort-after"),
    (("--domain-id", "300"), "--domain-id"), (("--namespace", "2bad-ns"), "--namespace"),
    (("--set", "impact.mass=-1.0"), "impact.mass"),
])
def test_bad_flags_are_refused_before_anything_is_written(tmp_path, flags, word):
    out = tmp_path / "new_run"
    r = absorber(next_domain_id(), "run", "--out", str(out), *flags, cwd=tmp_path)
    assert r.returncode == 2 and word in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_wrong_kind_of_output_path_is_refused(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    for out in (f, f / "sub"):
        r = absorber(next_domain_id(), "run", "--out", str(out))
        assert r.returncode == 2 and "Traceback" not in r.stderr and str(f) in r.stderr, r.stderr
    assert f.read_text() == "x"


def test_without_out_the_run_goes_to_runs_in_the_current_folder(tmp_path):
    """Also: the current folder's packages named like the nodes are not what runs (`launcher.same_copy`: `python -m`
    put the folder first on the nodes' path, which ran a checkout's nodes under an installed launcher)."""
    for node in ("plant_node", "controller_node"):
        (tmp_path / node).mkdir()
        (tmp_path / node / "__init__.py").write_text("")
        (tmp_path / node / "__main__.py").write_text(f"print('a decoy {node}', flush=True)\nraise SystemExit(3)\n")
    r = absorber(next_domain_id(), "run", "--controller", "passive", "--no-record", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (run,) = (tmp_path / "runs").iterdir()
    assert run.name.endswith("_default_passive") and (run / "summary.json").is_file()
    assert str(run) in r.stdout
    assert "a decoy" not in "".join(p.read_text() for p in run.glob("*.log"))


def test_second_run_on_the_same_domain_is_refused_and_the_first_is_unharmed(tmp_path):
    dom = next_domain_id()
    a_out, b_out = tmp_path / "a", tmp_path / "b"
    a = start(dom, "run", "--controller", "two_stage", "--timing", "realtime", "--real-time-factor", "0.002",
              "--out", str(a_out), "--json", "--no-record")
    try:
        started(a, a_out)
        r = absorber(dom, "run", "--set", "impact.mass=4.0", "--controller", "two_stage", "--out", str(b_out))
        assert r.returncode == 2, (r.stdout, r.stderr)
        assert f"ROS_DOMAIN_ID {dom}" in r.stderr and "/absorber" in r.stderr
        assert "--domain-id" in r.stderr and "--namespace" in r.stderr
        assert not b_out.exists() and not list(tmp_path.glob("b.partial-*"))
        out, err = a.communicate(timeout=120)
    finally:
        if a.poll() is None:
            a.kill()
    assert a.returncode == 0, err
    ref = simulate(load_scenario("default"), "two_stage").metrics
    got = json.loads(out)
    assert got["foreign_messages"] == 0 and got["steps"] == pytest.approx(ref["steps"], abs=3)
    assert got["peak_deceleration"] == pytest.approx(ref["peak_deceleration"], rel=0.02)


def test_two_namespaces_share_a_domain_without_mixing(tmp_path):
    dom = next_domain_id()
    runs = {ns: start(dom, "run", "--namespace", ns, "--controller", c, "--set", f"impact.mass={m}",
                      "--out", str(tmp_path / ns), "--json")
            for ns, c, m in (("rig_a", "two_stage", 5.0), ("rig_b", "assumed_kinematics", 4.0))}
    docs = {}
    for ns, p in runs.items():
        out, err = p.communicate(timeout=180)
        assert p.returncode == 0, err
        docs[ns] = json.loads(out)
    for ns, c, m in (("rig_a", "two_stage", 5.0), ("rig_b", "assumed_kinematics", 4.0)):
        ref = simulate(load_scenario("default", {"impact.mass": m}), c).metrics
        assert docs[ns]["steps"] == ref["steps"] and docs[ns]["peak_deceleration"] == pytest.approx(
            ref["peak_deceleration"], rel=1e-9), ns
        rec = docs[ns]["recorded_counts"]
        assert f"/{ns}/clock" in rec and all(t.startswith(f"/{ns}/") for t in rec), rec


def _probe_publish_foreign_p1(dom: int, out: Path) -> int:
    """Publish one FluidPressure stamped 0 (no run id) on the rig's p1 while the run is mid-impact."""
    from sensor_msgs.msg import FluidPressure

    from absorber_ros.ros.convert import qos, spec
    from absorber_ros.ros.graph import Probe

    with Probe(dom, "stray_publisher") as probe:
        pub = probe.node.create_publisher(FluidPressure, "/absorber/sensors/p1", qos(spec("sensors/p1").qos))
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, 20)
        time.sleep(0.5)  # mid-impact at real_time_factor 0.005 (the run takes ~8 s of wall time)
        pub.publish(FluidPressure(fluid_pressure=3.0e5))
        probe.spin_until(lambda: False, 0.3)
    return 1


def test_a_stray_stamp_zero_message_does_not_reset_the_controller(tmp_path):
    dom = next_domain_id()
    out = tmp_path / "run"
    code, o, err = realtime_run(dom, out, "0.005", lambda: _probe_publish_foreign_p1(dom, out), "--json",
                                "--no-record")
    assert code == 0, err
    d = json.loads(o)
    # a controller reset mid-stroke would restart its estimator at rest and re-detect the onset with a
    # velocity of u/dt; 1.10 leaves room for the deadlines this VM misses even at 20 ms (1.052 once in CI)
    assert d["foreign_messages"] >= 1 and not d["bottomed"] and d["optimality_ratio"] < 1.10, json.dumps(d)


@pytest.mark.timing
def test_foreign_commands_are_dropped_and_counted(tmp_path):
    """A foreign node answers every sample with a well-formed but absurd command (no run id): each is dropped
    and counted, none is applied (every one is outside the valve's range, so one applied would count as
    clamped), and the run ends normally. How close to the optimum it ends is not asserted here: on a VM whose
    CPUs are taken away for milliseconds at a time, a share of the 5 ms deadlines is missed with or without
    the foreign node (2026-12-21: 61 and 87 of 380 without it, ratio 1.005 and 1.015; 120 with it, 1.10)."""
    import threading

    from sensor_msgs.msg import FluidPressure
    from trajectory_msgs.msg import JointTrajectory

    from absorber_ros.ros.convert import CommandMessage, qos, spec, stamp_ns
    from absorber_ros.ros.graph import Probe

    dom = next_domain_id()
    out = tmp_path / "run"
    with Probe(dom, "foreign_controller") as probe:
        n = probe.node
        pub = n.create_publisher(JointTrajectory, "/absorber/valve/command", qos(spec("valve/command").qos))
        cm = CommandMessage(1e-4)
        sent = [0]

        def answer(m: FluidPressure) -> None:
            sent[0] += 1
            pub.publish(cm.fill(stamp_ns(m.header.stamp), (-1.0 if sent[0] % 2 else 1e30,)))

        sub = n.create_subscription(FluidPressure, "/absorber/sensors/p1", answer, qos(spec("sensors/p1").qos))
        p = start(dom, "run", "--out", str(out), "--json", "--no-record", "--timing", "realtime",
                  "--real-time-factor", "0.02")  # ~2 s of wall time: the foreign node is matched by then;
        # a slow pace, so that what is measured is the dropped foreign commands, not the deadlines of a
        # loaded 2-core machine (at 0.05 a CI run once missed enough of them to reach 1.025)
        assert probe.spin_until(lambda: sub.get_publisher_count() > 0, 60)
        stop = threading.Event()
        th = threading.Thread(target=lambda: probe.spin_until(stop.is_set, 120), daemon=True)
        th.start()
        try:
            o, err = p.communicate(timeout=120)
        finally:
            stop.set()
            th.join(5)
    assert p.returncode == 0, err
    d = json.loads(o)
    assert sent[0] > 100 and d["foreign_messages"] >= 100 and d["clamped_commands"] == 0, json.dumps(d)
    assert d["complete"] and d["bad_commands"] == 0, json.dumps(d)
    # a foreign command applied would be clamped (counted above); a bottomed run here is the deadlines' doing: on a
    # 2-core machine running 3 test workers, 260 of 399 were missed and the safe opening held 131 steps (twice)
    assert not d["bottomed"] or d["missed_deadlines"] > 0.1 * d["steps"], json.dumps(d)


def test_controller_stall_mid_impact_falls_back_to_the_safe_area(tmp_path):
    dom = next_domain_id()
    out = tmp_path / "run"
    with answers(dom) as answered:
        def stall() -> None:
            # stopped before its first answer (under load), it left nothing to fall back from
            assert answered(), "the controller never answered"
            time.sleep(0.5)  # 0.5 s of wall = 5 ms simulated at 0.01, of a ~32 ms stroke: under way
            (ctrl,) = [pid for pid in pids_with(str(out)) if pid in pids_with("controller_node")]
            os.kill(ctrl, signal.SIGSTOP)
            time.sleep(1.0)
            os.kill(ctrl, signal.SIGCONT)

        code, o, err = realtime_run(dom, out, "0.01", stall, "--json", "--no-record")
    assert code == 0, err
    d = json.loads(o)
    assert d["missed_deadlines"] >= 50 and d["safe_fallback_steps"] >= 40, d
    assert not d["bottomed"], d  # the end stop is not reached (the stroke itself may be, by µm, under a loaded VM)


def test_killed_launcher_takes_its_nodes_and_recorder_with_it(tmp_path):
    dom = next_domain_id()
    out = tmp_path / "run"
    p = start(dom, "run", "--timing", "realtime", "--real-time-factor", "0.01", "--out", str(out))
    started(p, out)
    time.sleep(1.0)  # ~100 steps in (the run lasts ~40 s): right at the start, under load, nothing was recorded yet
    kids = pids_with(str(out))
    assert len(kids) >= 3, kids  # controller, recorder, plant
    p.send_signal(signal.SIGKILL)
    p.wait(5)
    assert wait_for(lambda: not pids_with(str(out)), 5.0), f"orphans: {pids_with(str(out))}"
    (staged,) = tmp_path.glob("run.partial-*")
    s = summary(staged)
    assert s["complete"] is False and "launching process died" in s["aborted"]
    from absorber_ros.recording import open_recording

    rec = open_recording(staged / "run.mcap")
    assert sum(rec.counts().values()) > 0


def test_reset_mid_run_ends_the_launcher_at_once(tmp_path):
    from std_srvs.srv import Trigger

    from absorber_ros.ros.graph import Probe

    dom = next_domain_id()
    out = tmp_path / "run"
    t0 = [0.0]

    def reset() -> None:
        with Probe(dom, "resetter") as probe:
            cli = probe.node.create_client(Trigger, "/absorber/reset")
            assert cli.wait_for_service(timeout_sec=20)
            fut = cli.call_async(Trigger.Request())
            assert probe.spin_until(fut.done, 20)
        t0[0] = time.monotonic()

    code, o, err = realtime_run(dom, out, "0.003", reset, "--no-record")
    assert code == 1 and "run aborted by reset" in err, err
    assert time.monotonic() - t0[0] < 15
    s = summary(out)
    assert s["complete"] is False and s["aborted"] == "run aborted by reset"


def _two_terminals(tmp_path: Path, *plant_params: str, dom: int | None = None):
    """The README's two-terminal way: controller_node, then plant_node (realtime 0.01) once its impact started."""
    import subprocess

    from support import PY, env

    e = env(next_domain_id() if dom is None else dom)
    ctrl = subprocess.Popen([PY, "-m", "controller_node", "--ros-args", "-p", "use_sim_time:=true"], env=e,
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    params = [x for kv in (f"out_dir:={tmp_path}", "auto_start:=true", "timing:=realtime", "real_time_factor:=0.01",
                           *plant_params) for x in ("-p", kv)]
    plant = subprocess.Popen([PY, "-m", "plant_node", "--ros-args", *params], env=e, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    line = ""
    t_end = time.monotonic() + 60
    while " started" not in line and time.monotonic() < t_end and plant.poll() is None:
        line = plant.stdout.readline()
    return ctrl, plant


def _stop_all(*procs) -> None:
    for q in procs:
        if q.poll() is None:
            q.send_signal(signal.SIGINT)
            try:
                q.wait(10)
            except Exception:
                q.kill()


def test_standalone_plant_aborts_when_its_controller_dies(tmp_path):
    """The README's two-terminal way, controller killed mid-run: the plant aborts after abort_after. Killed once it
    has answered (killed before, under load, the plant had nothing to fall back from: no safe-area step)."""
    dom = next_domain_id()
    with answers(dom) as answered:
        ctrl, plant = _two_terminals(tmp_path, "exit_when_done:=true", "abort_after:=1.0", dom=dom)
        came = answered()
    try:
        assert came, "the controller never answered"
        ctrl.kill()
        plant.wait(60)  # under load the plant's end took over 30 s once (a killed reader is in the graph for 20 s)
    finally:
        _stop_all(ctrl, plant)
    log = plant.stdout.read() if plant.stdout else ""  # what the plant said after it started (for a failure)
    assert plant.returncode == 1, log
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and "abort_after" in s["aborted"] and s["safe_fallback_steps"] > 0, (
        json.dumps(s) + "\n" + log)
    assert (tmp_path / "trace.csv").is_file()
    assert not math.isnan(s["max_displacement"])


def test_sigint_mid_run_writes_the_run_as_aborted(tmp_path):
    """The README's two-terminal way stopped with Ctrl-C mid-impact: the plant still writes trace and summary."""
    ctrl, plant = _two_terminals(tmp_path)
    try:
        time.sleep(0.5)
        plant.send_signal(signal.SIGINT)
        plant.wait(30)
    finally:
        _stop_all(ctrl, plant)
    assert plant.returncode == 1
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and "stopped mid-run" in s["aborted"] and 0 < s["steps"] < 300
    assert (tmp_path / "trace.csv").read_text().count("\n") == s["steps"] + 1
