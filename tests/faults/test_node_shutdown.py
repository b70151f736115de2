"""A node that does not stop after SIGINT says where it hangs: its threads' stacks reach its log
(`ros.entry.SHUTDOWN_REPORT_S` after the signal), which the launcher shows when it has to kill it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from absorber_ros.launcher import ros_env
from absorber_ros.ros.entry import SHUTDOWN_REPORT_S

ROOT = Path(__file__).resolve().parents[2]

HANGS = """
import time
from absorber_ros.ros import entry

class Hangs:
    exit_code = 0
    def spin(self, executor):
        print("spinning", flush=True)
        while True:
            time.sleep(0.05)
    def destroy_node(self):
        pass

entry.rp.make_executor = lambda node: None
entry.run_node(Hangs, "hangs")
"""


def test_a_node_hanging_after_sigint_writes_its_stacks(tmp_path):
    err = tmp_path / "err.log"
    env = ros_env(dict(os.environ, PYTHONPATH=str(ROOT)))
    with open(err, "w") as fh:
        p = subprocess.Popen([sys.executable, "-c", HANGS], env=env, stdout=subprocess.PIPE, stderr=fh, text=True)
    try:
        assert p.stdout is not None and p.stdout.readline().strip() == "spinning"
        p.send_signal(signal.SIGINT)
        t_end = time.monotonic() + SHUTDOWN_REPORT_S + 10.0
        while time.monotonic() < t_end and "in spin" not in err.read_text():
            time.sleep(0.1)
        text = err.read_text()
        assert "in spin" in text and ("Thread" in text or "thread" in text), text
        assert p.poll() is None  # a report, not an exit: the launcher decides when to kill
    finally:
        p.kill()
        p.wait(10)


BUSY = """
import os, signal, sys
import rclpy
from absorber_ros.ros import entry

class Busy:
    exit_code = 0
    def __init__(self):
        self.context = rclpy.get_default_context()
        assert hasattr(self.context, "_lock"), "rclpy's Context changed: this test needs its lock"
    def spin(self, executor):
        print("spinning", flush=True)
        while entry.running(self.context):
            with self.context._lock:  # what Context.ok() holds on every wait of the loops
                os.kill(os.getpid(), signal.SIG%s)  # its handler runs here, with that lock held
                sum(range(1000))
        print("stopped by", entry.STOP.reason, flush=True)
    def destroy_node(self):
        print("destroyed", flush=True)

entry.rp.make_executor = lambda node: None
sys.exit(entry.run_node(Busy, "busy"))
"""


@pytest.mark.parametrize("sig", ["TERM", "INT"])
def test_a_stop_signal_landing_inside_the_contexts_lock_still_stops_the_node(sig):
    """The handler must not shut the context down itself: with the lock held it waited for ever
    (a controller_node outlived its killed launcher so, CI 2026-12-21)."""
    env = ros_env(dict(os.environ, PYTHONPATH=str(ROOT)))
    p = subprocess.Popen([sys.executable, "-c", BUSY % sig], env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        out, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        raise AssertionError(f"the node hung after SIG{sig} inside the context's lock:\n{out}\n{err}") from None
    assert p.returncode == 0, err
    assert out.split("\n")[:3] == ["spinning", f"stopped by SIG{sig}", "destroyed"], out


@pytest.mark.parametrize("node", ["plant", "controller"])
def test_the_launchers_death_only_asks_the_loop_to_stop(node, monkeypatch):
    """The death callback runs in a signal handler or the watch thread: it records, it touches nothing
    else (no session, no context), so it cannot wait on a lock the interrupted main thread holds."""
    from types import SimpleNamespace

    from absorber_ros.ros import entry

    monkeypatch.setattr(entry, "STOP", entry.StopRequest())
    if node == "plant":
        from plant_node.node import PlantNode as cls
        monkeypatch.setattr("plant_node.node.STOP", entry.STOP)
    else:
        from controller_node.node import ControllerNode as cls
        monkeypatch.setattr("controller_node.node.STOP", entry.STOP)
    bare = SimpleNamespace(_parent_gone=False)  # a node without session or context: any use raises
    cls._on_parent_death(bare)  # type: ignore[arg-type]
    assert entry.STOP.reason == "the launching process died"
    assert bare._parent_gone == (node == "plant")
