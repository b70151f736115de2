"""Issue 27: long-lived nodes — reset served at once, a start that cannot happen reported and retried."""

from __future__ import annotations

import json
import time

import pytest
from support import start, started, summary, wait_for

from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros


@pytest.mark.timing
def test_reset_mid_run_is_served_at_once_even_without_slack(tmp_path):
    """Realtime at a period (0.5 ms) shorter than an executor round plus margin: `has_slack` never holds,
    so `reset` used to wait for the end of the stroke and the finished run was labelled aborted. Now the
    loop's wait set wakes on the request: it is served at once, long before the impact at 1 s
    of simulated time (5 s of wall time here), and the run is written as aborted by the reset. The answer
    comes once the run is written and the rig set up again (measured 2.6 s on a loaded 2-core machine,
    most of it letting the subscribers acknowledge the tail); the run itself stops at the request."""
    from std_srvs.srv import Trigger

    from absorber_ros.ros.graph import Probe

    dom = next_domain_id()
    out = tmp_path / "run"
    p = start(dom, "run", "--timing", "realtime", "--real-time-factor", "0.2", "--set", "impact.time=1.0",
              "--out", str(out), "--no-record", "--json")
    try:
        started(p, out)
        with Probe(dom, "resetter") as probe:
            cli = probe.node.create_client(Trigger, "/absorber/reset")
            assert cli.wait_for_service(timeout_sec=20)
            t0 = time.monotonic()
            fut = cli.call_async(Trigger.Request())
            assert probe.spin_until(fut.done, 20)
            took = time.monotonic() - t0
        o, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert fut.result().success, fut.result()
    assert took < 8.0, took
    assert p.returncode == 1 and "run aborted by reset" in err, err
    s = summary(out)
    assert s["complete"] is False and s["aborted"] == "run aborted by reset", json.dumps(s)
    assert s["steps"] < 10_000, s["steps"]  # aborted before the impact step (1.0 s / 0.1 ms)


@pytest.mark.slow  # the plant exited 2 once on a loaded fresh clone (cause not found yet): under investigation
def test_a_start_that_cannot_happen_is_reported_and_retried_when_the_controller_appears(tmp_path):
    """A plant alone, `start_impact`, the controller started after `start_timeout`: the impact used to
    never start, silently. Now the plant says at `start_timeout` what it waits for (WARN, log and
    /diagnostics), keeps waiting, and runs the impact as soon as the controller is there."""
    import subprocess
    import threading

    from std_srvs.srv import Trigger
    from support import PY, env

    from absorber_ros.ros.graph import Probe

    dom = next_domain_id()
    e = env(dom)
    params = [x for kv in (f"out_dir:={tmp_path}", "start_timeout:=2.0", "exit_when_done:=true")
              for x in ("-p", kv)]
    plant = subprocess.Popen([PY, "-m", "plant_node", "--ros-args", *params], env=e, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    ctrl = None
    try:
        with Probe(dom, "starter") as probe:
            cli = probe.node.create_client(Trigger, "/absorber/start_impact")
            assert cli.wait_for_service(timeout_sec=30)
            fut = cli.call_async(Trigger.Request())
            assert probe.spin_until(fut.done, 20) and fut.result().success, fut.result()
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(iter(plant.stdout.readline, "")), daemon=True).start()
        wait_for(lambda: any("start_impact waits" in x for x in lines), 30)
        said = [x for x in lines if "start_impact waits" in x]
        assert said and "WARN" in said[0] and "/absorber/sensors/p1" in said[0], "".join(lines)
        ctrl = subprocess.Popen([PY, "-m", "controller_node", "--ros-args", "-p", "use_sim_time:=true"], env=e,
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
        code = plant.wait(120)
        assert code == 0, f"plant exit {code}:\n" + "".join(lines)
    finally:
        for q in (plant, ctrl):
            if q is not None and q.poll() is None:
                q.kill()
                q.wait(10)
    s = summary(tmp_path)
    assert s["complete"] is True and s["steps"] > 100, json.dumps(s)


def _cpu_s(pid: int) -> float:
    import os

    f = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.parametrize("module", ["plant_node", "controller_node"])
def test_an_idle_node_waits_on_events_and_still_stops_at_once(module):
    """An idle node used to poll (plant: a 5 ms timer and 5 ms spins, 0.13 s of CPU per second measured; the
    controller 10 ms polls, 0.05 s/s). Now it waits on events: a CPU-time budget of 0.02 s per idle second
    (measured 0.001-0.002), and a SIGINT still ends it within a few seconds (the `Waker` ends the long wait)."""
    import signal
    import subprocess

    from support import PY, env

    p = subprocess.Popen([PY, "-m", module], env=env(next_domain_id()), stdout=subprocess.DEVNULL,
                         stderr=subprocess.STDOUT)
    try:
        time.sleep(10)  # construction, kernel warm-up, discovery settled
        c0 = _cpu_s(p.pid)
        time.sleep(10)
        idle = (_cpu_s(p.pid) - c0) / 10
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        code = p.wait(20)
        took = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert idle < 0.02, f"{module} idle: {idle:.4f} s CPU per s"
    assert code == 0 and took < 3.0, (code, took)


@pytest.mark.slow  # a soak study: 20 impacts on one node pair, 50-75 s (benchmarks/bench_soak.py runs 100)
def test_twenty_impacts_in_a_row_on_one_node_pair_repeat_exactly_in_bounded_memory(tmp_path):
    """A long-lived pair (reset, start_impact, 20 times; assumed_kinematics, lockstep): every impact gives
    the same numbers, the nodes' memory does not grow (last ten within 10 % of the first ten) and the run
    time stays bounded: the CPU time both nodes spend per impact (the load of a shared machine makes the
    wall time vary 0.5-3.5 s, measured at load 10 on 2 cores), the cheapest of the last ten within 25 % of the
    cheapest of the first ten, and no impact over a minute."""
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_soak import flatness, soak

    records = soak(20, tmp_path / "soak", next_domain_id())
    ref = records[0]["numbers"]
    assert ref["complete"] and not ref["bottomed"] and ref["steps"] > 100, ref
    assert [r["run"] for r in records if r["numbers"] != ref] == []
    for who in ("plant_node", "controller_node"):
        _, _, grew = flatness(records, lambda r, w=who: r["rss_kib"][w])
        assert grew < 0.10, (who, grew, [r["rss_kib"][who] for r in records])
    cpu = [r["cpu_s"] for r in records]
    # the cheapest impact of the last ten against the first ten's: what a run costs without the neighbours' load
    # (with the suite's parallel workers a ten's mean rose 44 % from the load alone); a leak raises the cheapest too
    costlier = min(cpu[-10:]) / min(cpu[:10]) - 1
    assert costlier < 0.25, [round(c, 3) for c in cpu]
    assert max(r["wall_s"] for r in records) < 60
