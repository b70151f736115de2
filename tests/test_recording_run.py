"""The MCAP of a real `absorber run` (plant_node + controller_node + recorder processes over DDS)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_recording_support import decode_with_both_readers

from absorber_ros.recording import definition, open_recording
from absorber_ros.ros.graph import next_domain_id

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.ros,
              pytest.mark.skipif(not (ROOT / "absorber_ros" / "launcher.py").exists(), reason="no launcher yet")]
LIVE_RACE: set[str] = set()
"""Keys allowed to differ between the live and the analysed summary: none (the plant waits for the last
steps' controller signals before it builds the live summary)."""


def cli(domain: int, *argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "absorber_ros", *argv], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    r = cli(next_domain_id(), "run", "--out", str(out), "--json")
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def test_run_records_every_published_message(run):
    out, live = run
    path = out / "run.mcap"
    assert live["recording"]["file"] == str(path) and live["recording"]["lost"] == {}
    published = {t: n for t, n in live["published_counts"].items() if n is not None}
    assert published and all(live["recorded_counts"][t] == n for t, n in published.items())
    rec = open_recording(path)
    assert rec.complete and rec.counts() == live["recorded_counts"]
    n1, n2, defs = decode_with_both_readers(path)
    for typ, text in defs.values():
        assert text == definition(typ).text
    assert n1 == n2 == live["recorded_counts"]
    assert rec.run_metadata()["controller"] == live["controller"] and rec.result_metadata()["summary"]["steps"]


def test_analyze_reproduces_the_live_summary(run, tmp_path):
    out, live = run
    r = cli(next_domain_id(), "analyze", str(out / "run.mcap"), "--json", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout)
    differs = {k for k, v in live.items() if k != "recording" and got.get(k) != v}
    assert differs <= LIVE_RACE, {k: (live[k], got.get(k)) for k in differs}
    assert got["steps"] == live["steps"] and got["peak_deceleration"] == live["peak_deceleration"]
    assert len(list(tmp_path.glob("*.png"))) == 5 and (tmp_path / "report.html").exists()


def test_offline_replay_of_the_run_controller_is_identical(run):
    out, live = run
    r = cli(next_domain_id(), "replay", str(out / "run.mcap"), "--controller", live["controller"], "--json")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["command_diff"]["steps_differing"] == 0 and d["compared_steps"] >= live["steps"] - 2
