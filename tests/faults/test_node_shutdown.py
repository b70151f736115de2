"""A node that does not stop after SIGINT says where it hangs: its threads' stacks reach its log
(`ros.entry.SHUTDOWN_REPORT_S` after the signal), which the launcher shows when it has to kill it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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
