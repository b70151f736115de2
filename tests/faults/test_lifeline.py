"""Parent-death watch: a child of a SIGKILLed launcher notices within the poll period and stops."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from absorber_ros.lifeline import PARENT_ENV, parent_pid_from_env, proc_stat, running

ROOT = Path(__file__).resolve().parents[2]

CHILD = """
import sys, time
from absorber_ros.lifeline import watch_parent
flag = sys.argv[1]
def died():
    open(flag, "w").write("parent gone")
    import os; os._exit(0)
assert watch_parent(died, death_signal=None) is not None
time.sleep(60)
"""

PARENT = """
import os, subprocess, sys, time
env = dict(os.environ, ABSORBER_PARENT_PID=str(os.getpid()))
c = subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]], env=env)
print(c.pid, flush=True)
time.sleep(60)
"""


def test_child_stops_when_parent_is_killed(tmp_path):
    flag = tmp_path / "flag"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-c", PARENT, CHILD, str(flag)], env=env, stdout=subprocess.PIPE,
                         text=True)
    child = int(p.stdout.readline())
    time.sleep(0.5)
    assert not flag.exists()  # the parent is alive: nothing fires
    p.send_signal(signal.SIGKILL)
    p.wait(5)
    t_end = time.monotonic() + 5
    while not flag.exists() and time.monotonic() < t_end:
        time.sleep(0.05)
    assert flag.read_text() == "parent gone"
    t_end = time.monotonic() + 5
    while time.monotonic() < t_end:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(child, signal.SIGKILL)
        raise AssertionError("the orphaned child kept running")


def test_parent_pid_from_env_refuses_garbage():
    assert parent_pid_from_env({PARENT_ENV: "1234"}) == 1234
    assert parent_pid_from_env({PARENT_ENV: "x"}) is None
    assert parent_pid_from_env({PARENT_ENV: "1"}) is None  # init: no launcher to watch
    assert parent_pid_from_env({}) is None


def test_proc_stat_reads_state_and_parent_past_a_name_with_parentheses(tmp_path: Path) -> None:
    """`lifeline.proc_stat` (the sweep's worker check and the tests' domain scan): the fields after the name's last
    ``)``, whatever the name holds."""
    odd = tmp_path / "a) R 1 (b"
    odd.symlink_to("/bin/sleep")
    child = subprocess.Popen([str(odd), "30"])
    try:
        deadline = time.monotonic() + 5
        while (st := proc_stat(child.pid)) is not None and st[0] not in "SR" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert st is not None and st[0] in "SR" and st[1] == os.getpid(), st
    finally:
        child.kill()
        child.wait()
    assert proc_stat(child.pid) is None and not running(child.pid)
    me = proc_stat(os.getpid())
    assert me is not None and me[1] == os.getppid() and running(os.getpid())
    zombie = subprocess.Popen(["/bin/true"])
    deadline = time.monotonic() + 5
    while (st := proc_stat(zombie.pid)) is not None and st[0] != "Z" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert st is not None and st[0] == "Z" and not running(zombie.pid), st  # ended, not yet reaped
    zombie.wait()
