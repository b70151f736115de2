"""`absorber analyze` on the recording of a real `absorber run` killed (SIGKILL, whole group) mid-impact:
exit 3, `complete: false`, and the reason."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT

from absorber_ros.ros.graph import next_domain_id


@pytest.mark.ros
def test_analyze_of_a_run_killed_mid_impact_exits_3(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(ROOT))
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--timing", "realtime",
                          "--real-time-factor", "0.005"], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    mcap = None  # the run is written into its staging folder OUT.partial-<pid>/ until it ends
    try:
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and p.poll() is None:
            logs = list(tmp_path.glob("run.partial-*/plant_node.log"))
            if logs and " started" in logs[0].read_text():
                time.sleep(2.0)  # 2 s at real_time_factor 0.005: 0.4 ms into the stroke, a few chunks on disk
                mcap = logs[0].parent / "run.mcap"
                break
            time.sleep(0.1)
        assert p.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    assert mcap is not None
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", str(mcap), "--json"], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    got = json.loads(r.stdout)
    assert got["complete"] is False and got["recording"]["complete"] is False
    assert "did not finish" in got["incomplete_reason"] or "cut short" in got["incomplete_reason"]
    assert "the run did not complete" in r.stderr
