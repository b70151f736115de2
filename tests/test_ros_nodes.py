"""Real node processes over DDS (unique ROS_DOMAIN_ID per test, localhost-only discovery)."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import assert_equals_in_process

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
rclpy = pytest.importorskip("rclpy")

from absorber_ros.control import ControllerConfig, controller_names, make_controller  # noqa: E402
from absorber_ros.launcher import RunConfig, RunRefused, run_nodes  # noqa: E402
from absorber_ros.physics.plant import SensorSample  # noqa: E402
from absorber_ros.ros.graph import Probe, next_domain_id, ros_internal, wait_for_topics  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402
from absorber_ros.topics import NS, TOPICS, as_received  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
TIMING_KEYS = {"controller_step_us", "version"}


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    return env


def _node(module: str, domain: int, *params: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", module, "--ros-args"]
    for p in params:
        argv += ["-p", p]
    return subprocess.Popen(argv, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _stop(*procs: subprocess.Popen[str]) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(2)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _documented() -> dict[str, str]:
    """name -> type from msgs_doc/topics.md (the contract as users read it)."""
    rows = re.findall(r"^\| `(/[^`]+)` \| `([^`]+)` \|", (ROOT / "msgs_doc" / "topics.md").read_text(), re.M)
    return dict(rows)


def test_nodes_create_exactly_the_documented_topics() -> None:
    dom = next_domain_id()
    plant = _node("plant_node", dom, "use_sim_time:=true")
    ctrl = _node("controller_node", dom, "use_sim_time:=true")
    try:
        with Probe(dom) as probe:
            documented = _documented()
            assert documented == {t.name: t.type for t in TOPICS}, "msgs_doc/topics.md differs from topics.py"
            missing = wait_for_topics(probe.node, documented, timeout=20.0)
            assert not missing, f"documented topics not created (or with another type): {missing}"
            # the negative case: a topic nobody publishes, and a documented one with the wrong type
            t0 = time.monotonic()
            miss = wait_for_topics(probe.node, {f"{NS}/sensors/p3": "sensor_msgs/msg/FluidPressure",
                                                f"{NS}/sensors/p1": "sensor_msgs/msg/Temperature"}, timeout=1.0)
            assert set(miss) == {f"{NS}/sensors/p3", f"{NS}/sensors/p1"} and time.monotonic() - t0 < 5.0
            live = {n: ts for n, ts in probe.node.get_topic_names_and_types() if not ros_internal(n)}
            by_nodes: dict[str, list[str]] = {}
            for n, ts in live.items():
                pubs = probe.node.get_publishers_info_by_topic(n)
                subs = probe.node.get_subscriptions_info_by_topic(n)
                if any(e.node_name in ("plant_node", "controller_node") for e in pubs + subs):
                    by_nodes[n] = ts
            assert {n: ts[0] for n, ts in by_nodes.items()} == documented
            srv = dict(probe.node.get_service_names_and_types())
            assert srv.get(f"{NS}/start_impact") == ["std_srvs/srv/Trigger"]
            assert srv.get(f"{NS}/reset") == ["std_srvs/srv/Trigger"]

            # the start service runs one impact; the plant reports it on /diagnostics
            from diagnostic_msgs.msg import DiagnosticArray
            from std_srvs.srv import Trigger

            seen: list[str] = []
            probe.node.create_subscription(DiagnosticArray, "/diagnostics",
                                           lambda m: seen.extend(s.message for s in m.status), 100)
            cli = probe.node.create_client(Trigger, f"{NS}/start_impact")
            assert cli.wait_for_service(timeout_sec=10.0)
            fut = cli.call_async(Trigger.Request())
            assert probe.spin_until(fut.done, 10.0) and fut.result().success, fut.result()
            assert probe.spin_until(lambda: any(m.startswith("run complete") for m in seen), 30.0), seen
    finally:
        _stop(plant, ctrl)
    assert plant.returncode == 0 and ctrl.returncode == 0, (plant.stdout.read(), ctrl.stdout.read())


FAST = ("passive", "assumed_kinematics", "aia")
"""Controllers run in the fast suite; the others are `slow` (each run starts two processes, ~5 s)."""
CASES = [("default", "passive"), ("noisy", "passive")] + [
    pytest.param("default", c, marks=() if c in FAST else pytest.mark.slow)
    for c in controller_names() if c != "passive"
] + [pytest.param("noisy", c) for c in ("assumed_kinematics",) if c in controller_names()]


@pytest.mark.parametrize(("scenario", "controller"), CASES)
def test_lockstep_run_equals_in_process(tmp_path: Path, scenario: str, controller: str) -> None:
    _run_equals_in_process(tmp_path, scenario, controller)


def _fifo_allowed() -> bool:
    import shutil

    return shutil.which("chrt") is not None and subprocess.run(["chrt", "-f", "10", "true"]).returncode == 0


@pytest.mark.skipif(not _fifo_allowed(), reason="SCHED_FIFO not permitted here")
def test_lockstep_run_under_sched_fifo_equals_in_process(tmp_path: Path) -> None:
    _run_equals_in_process(tmp_path, "default", "assumed_kinematics", "--sched-fifo", "10", "--no-record")
    for node in ("plant_node", "controller_node"):
        assert "scheduler SCHED_FIFO 10" in (tmp_path / f"{node}.log").read_text(), node


def _run_equals_in_process(tmp_path: Path, scenario: str, controller: str, *extra: str) -> None:
    dom = next_domain_id()
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--scenario", scenario, "--controller",
                        controller, "--json", "--out", str(tmp_path), *extra], env=_env(dom), capture_output=True,
                       text=True, timeout=180)
    logs = "\n".join(p.read_text() for p in sorted(tmp_path.glob("*.log")))
    assert r.returncode == 0, r.stderr
    ros = json.loads(r.stdout)
    assert ros["missed_deadlines"] == 0, (ros["missed_steps"], logs)
    assert {"missed_deadlines", "latency_us"} <= set(ros)
    assert ros["latency_us"]["median"] > 0.0 and ros["latency_us"]["p99"] >= ros["latency_us"]["median"]
    assert_equals_in_process(ros, scenario, controller, TIMING_KEYS, logs)
    assert (tmp_path / "trace.csv").is_file() and (tmp_path / "summary.json").is_file()


def test_realtime_run_completes(tmp_path: Path) -> None:
    cfg = RunConfig(scenario="default", timing="realtime", real_time_factor=0.2, out_dir=tmp_path, timeout=60.0)
    os.environ["ROS_DOMAIN_ID"] = str(next_domain_id())
    res = run_nodes(cfg)
    s = res.summary
    # a whole impact; missed deadlines (held valve) on a busy machine may move the stop by a step or two,
    # and many in a row put the valve at the safe area (then the run ends like a passive one, still stopped)
    n_sim = simulate(load_scenario("default")).metrics["steps"]
    assert s["timing"] == "realtime" and s["complete"] and s["stop_time"] is not None, s
    if s["safe_fallback_steps"] == 0:
        assert abs(s["steps"] - n_sim) <= 0.05 * n_sim, (s["steps"], n_sim)
    # the miss count, the listed steps and the share agree, and a missed step held the last opening
    missed, listed = s["missed_deadlines"], s["missed_steps"]
    assert len(listed) == min(missed, 100) and listed == sorted(set(listed)), (missed, listed)
    assert all(0 < k < s["steps"] for k in listed), listed
    # `steps` counts the trace rows, the final state (no command) included; the share is per command
    assert s["missed_deadline_share"] == pytest.approx(missed / (s["steps"] - 1), rel=1e-12)
    import csv

    with open(tmp_path / "trace.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    from absorber_ros.safety import safe_area_for

    safe = safe_area_for(load_scenario("default"))
    for k in listed:  # the watchdog: the last opening held, or (after hold_steps misses) the safe area
        held = float(rows[k - 1]["cmd_end"])
        got = float(rows[k]["cmd_start"])
        assert got == float(rows[k]["cmd_end"]), (k, rows[k])
        assert got == held or got == pytest.approx(safe, rel=1e-9), (k, rows[k])  # (the CSV keeps 10 digits)
    assert 0.0 < s["latency_us"]["median"] <= s["latency_us"]["p99"] <= s["latency_us"]["max"]
    assert s["period_us"] == pytest.approx(1e-4 / 0.2 * 1e6)
    # with real_time_factor 0.2 a step takes 0.5 ms of wall time: the run cannot be faster than that
    assert s["wall_time_s"] >= 0.9 * (s["steps"] - 1) * 1e-4 / 0.2


def test_bad_scenario_or_parameter_exits_nonzero_naming_it() -> None:
    dom = next_domain_id()
    cases = [
        (_node("plant_node", dom, "scenario:=no_such_scenario"), "`scenario`", "no_such_scenario"),
        (_node("plant_node", dom, "impact.mass:=-1.0"), "`impact.mass`", "range"),
        (_node("plant_node", dom, "impact.mass:=4"), "`impact.mass`", "double"),
        (_node("plant_node", dom, "passive.area:=0.5"), "`passive.area`", "valve range"),
        (_node("plant_node", dom, "timing:=sometimes"), "`timing`", "sometimes"),
        (_node("controller_node", dom, "strategy:=no_such_strategy"), "`strategy`", "passive"),
    ]
    for p, key, word in cases:
        out, _ = p.communicate(timeout=30)
        assert p.returncode == 2, (key, p.returncode, out)
        assert key in out and word in out, (key, out)
        assert "Traceback" not in out, out
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--set", "impact.velocity=-3.0"],
                       env=_env(dom), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "`impact.velocity`" in r.stderr


def test_launcher_refuses_what_a_node_refuses_and_writes_nothing(tmp_path: Path) -> None:
    os.environ["ROS_DOMAIN_ID"] = str(next_domain_id())
    out = tmp_path / "run"
    cfg = RunConfig(out_dir=out, timeout=30.0, controller_params={"strategy": "no_such_strategy"})
    with pytest.raises(RunRefused) as ei:
        run_nodes(cfg)
    msg = str(ei.value)
    assert "`strategy`" in msg and "nothing was written" in msg
    assert list(tmp_path.iterdir()) == []  # no run folder, no staging folder


def _sensor_msgs(ns: int, vals: tuple[float, ...]) -> list[tuple[str, object]]:
    from geometry_msgs.msg import AccelStamped
    from sensor_msgs.msg import FluidPressure, JointState, Temperature

    from absorber_ros.ros.convert import set_stamp
    from absorber_ros.topics import kelvin_to_celsius

    p1, p2, T1, T2, a, u = vals
    msgs: list[tuple[str, object]] = [
        ("sensors/p1", FluidPressure(fluid_pressure=p1)), ("sensors/p2", FluidPressure(fluid_pressure=p2)),
        ("sensors/T1", Temperature(temperature=kelvin_to_celsius(T1))),
        ("sensors/T2", Temperature(temperature=kelvin_to_celsius(T2))),
        ("sensors/acceleration", AccelStamped()), ("sensors/displacement", JointState(name=["piston"], position=[u])),
    ]
    msgs[4][1].accel.linear.x = a  # type: ignore[attr-defined]
    for _, m in msgs:
        set_stamp(m.header.stamp, ns)  # type: ignore[attr-defined]
    return msgs


@pytest.mark.parametrize("controller", controller_names())
def test_controller_keeps_running_on_nan_and_commands_safe_area(controller: str) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import AccelStamped
    from sensor_msgs.msg import FluidPressure, JointState, Temperature
    from trajectory_msgs.msg import JointTrajectory

    from absorber_ros.ros.convert import qos, spec, stamp_ns

    dom = next_domain_id()
    s = load_scenario("default")
    cfg = ControllerConfig.from_scenario(s)
    ctrl = _node("controller_node", dom, f"strategy:={controller}")
    types = {"sensors/p1": FluidPressure, "sensors/p2": FluidPressure, "sensors/T1": Temperature,
             "sensors/T2": Temperature, "sensors/acceleration": AccelStamped, "sensors/displacement": JointState}
    try:
        with Probe(dom, "plant_node", NS) as probe:  # plays the plant: its writers are the partner's
            n = probe.node
            pubs = {k: n.create_publisher(t, f"{NS}/{k}", qos(spec(k).qos)) for k, t in types.items()}
            cmds: dict[int, float] = {}
            diags: list[DiagnosticStatus] = []
            cmd_sub = n.create_subscription(
                JointTrajectory, f"{NS}/valve/command",
                lambda m: cmds.__setitem__(stamp_ns(m.header.stamp), m.points[0].positions[0]),
                qos(spec("valve/command").qos))
            diag_sub = n.create_subscription(DiagnosticArray, "/diagnostics", lambda m: diags.extend(m.status), 100)
            assert probe.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()) and
                                    cmd_sub.get_publisher_count() > 0 and diag_sub.get_publisher_count() > 0, 20.0)
            dt_ns = 100_000
            rest = (s.rig.p01, s.rig.p02, s.rig.T01, s.rig.T02, 0.0, 0.0)

            def send(step: int, vals: tuple[float, ...], skip: str = "") -> None:
                for k, m in _sensor_msgs(step * dt_ns, vals):
                    if k != skip:
                        pubs[k].publish(m)

            send(0, rest)
            assert probe.spin_until(lambda: 0 in cmds, 10.0), "no command for a valid sample"
            send(1, (math.nan, *rest[1:]))                        # NaN pressure
            assert probe.spin_until(lambda: dt_ns in cmds, 10.0), "controller stopped answering on NaN"
            assert cmds[dt_ns] == pytest.approx(cfg.safe_area, rel=0, abs=0)
            assert probe.spin_until(lambda: any(d.level == DiagnosticStatus.WARN and "p1" in d.message
                                                for d in diags), 5.0), [d.message for d in diags]
            send(2, rest, skip="sensors/T1")                       # a missing message ...
            send(3, rest)                                          # ... flushed by the next complete sample
            assert probe.spin_until(lambda: 3 * dt_ns in cmds, 10.0)
            # the node passes the gap on as NaN: the answer is the in-process controller's for that sample
            ref = make_controller(controller, s)
            ref.reset()
            nan = math.nan
            seq = [rest, (nan, *rest[1:]), (*rest[:2], nan, *rest[3:]), rest]
            want = [ref.step(as_received(SensorSample(k * 1e-4, k, *v))).command.profile[0] for k, v in enumerate(seq)]
            assert [cmds[k * dt_ns] for k in range(4)] == want
            assert probe.spin_until(lambda: any("T1" in d.message or any(kv.key == "incomplete_samples" and
                                                                         kv.value != "0" for kv in d.values)
                                                for d in diags), 5.0)
        assert ctrl.poll() is None, "controller_node died"
    finally:
        _stop(ctrl)
    assert ctrl.returncode == 0, ctrl.stdout.read()


def test_plant_refuses_malformed_commands_and_keeps_running(tmp_path: Path) -> None:
    """A valve command without points, or with a point without positions, is counted and treated as missing
    (the valve holds, a missed deadline); the run goes on to its end."""
    from geometry_msgs.msg import AccelStamped
    from sensor_msgs.msg import FluidPressure, JointState, Temperature
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from absorber_ros.ros.convert import CommandMessage, qos, spec, stamp_ns

    dom = next_domain_id()
    plant = _node("plant_node", dom, "scenario:=default", "command_timeout:=0.05", f"out_dir:={tmp_path}",
                  "record_signals:=false", "exit_when_done:=true", "auto_start:=true")
    types = {"sensors/p1": FluidPressure, "sensors/p2": FluidPressure, "sensors/T1": Temperature,
             "sensors/T2": Temperature, "sensors/acceleration": AccelStamped, "sensors/displacement": JointState}
    try:
        with Probe(dom, "controller_node", NS) as probe:  # plays the controller
            n = probe.node
            pub = n.create_publisher(JointTrajectory, f"{NS}/valve/command", qos(spec("valve/command").qos))
            cm = CommandMessage(1e-4)
            bad = {2: JointTrajectory(joint_names=["valve"]),
                   3: JointTrajectory(points=[JointTrajectoryPoint(positions=[])])}

            def answer(m: FluidPressure) -> None:
                ns = stamp_ns(m.header.stamp)
                k = ns // 100_000
                run_id = m.header.frame_id.split("/")[0]  # the contract: answer in the sample's run
                if k in bad:
                    bad[k].header.stamp = m.header.stamp
                    bad[k].header.frame_id = f"{run_id}/valve"
                    pub.publish(bad[k])
                else:
                    pub.publish(cm.fill(ns, (5e-6,), run_id))

            subs = [n.create_subscription(t, f"{NS}/{k}", answer if k == "sensors/p1" else (lambda m: None),
                                          qos(spec(k).qos)) for k, t in types.items()]
            assert subs
            assert probe.spin_until(lambda: plant.poll() is not None, 60.0), "plant did not finish"
    finally:
        _stop(plant)
    out = plant.stdout.read() if plant.stdout else ""
    assert plant.returncode == 0, out
    m = json.loads((tmp_path / "summary.json").read_text())
    assert m["bad_commands"] == 2 and m["missed_deadlines"] == 2 and m["missed_steps"] == [2, 3], m
    assert m["steps"] > 100 and not m["bottomed"]
