"""The actuator-aware and mass-blind controllers over ROS 2: a lockstep run equals the in-process one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import assert_equals_in_process

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
pytest.importorskip("rclpy")

from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
TIMING_KEYS = {"controller_step_us", "version"}


def _env(domain: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(HERE), env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


def _lockstep_equals_in_process(tmp_path: Path, scenario: str, controller: str, env: dict[str, str],
                                *extra: str) -> dict:
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--scenario", scenario, "--controller",
                        controller, "--json", "--out", str(tmp_path), *extra], env=env, capture_output=True,
                       text=True, timeout=240)
    logs = "\n".join(p.read_text() for p in sorted(tmp_path.glob("*.log")))
    assert r.returncode == 0, r.stderr + logs
    ros = json.loads(r.stdout)
    assert ros["missed_deadlines"] == 0, logs
    assert_equals_in_process(ros, scenario, controller, TIMING_KEYS, logs)
    return ros


@pytest.mark.parametrize(("scenario", "controller"), [
    ("realistic", "assumed_kinematics"),
    pytest.param("realistic", "two_stage", marks=pytest.mark.slow),
    pytest.param("realistic_unknown_mass", "assumed_kinematics", marks=pytest.mark.slow),
])
def test_realistic_lockstep_run_equals_in_process(tmp_path: Path, scenario: str, controller: str) -> None:
    ros = _lockstep_equals_in_process(tmp_path, scenario, controller, _env(next_domain_id()))
    assert ros["optimality_ratio"] <= 1.03 and not ros["bottomed"]
    # the recorded controller/signals carry the predicted actual opening and the mass the controller used
    from absorber_ros.recording.reader import open_recording
    from absorber_ros.topics import NS, SIGNAL_FIELDS

    rec = open_recording(tmp_path / "run.mcap")
    sig = [m for _, m in rec.decoded(f"{NS}/controller/signals")]
    names = list(sig[0]["name"] if isinstance(sig[0], dict) else sig[0].name)
    assert names == list(SIGNAL_FIELDS)
    pos = [list(m["position"] if isinstance(m, dict) else m.position) for m in sig]
    i_a, i_m = names.index("A_act_pred"), names.index("M_eq")
    s = load_scenario(scenario)
    assert all(s.valve.area_min <= p[i_a] <= s.valve.area_max for p in pos)
    assert any(p[i_a] > 0.5 * s.valve.area_max for p in pos)  # the valve is predicted to open
    m_last = pos[len(pos) // 2][i_m]
    assert abs(m_last - s.impact.mass) <= 0.05 * s.impact.mass, m_last


@pytest.mark.slow
def test_plugin_strategy_runs_over_ros(tmp_path: Path) -> None:
    """A strategy registered in a test module is the node's `strategy` through ABSORBER_CONTROLLERS."""
    env = _env(next_domain_id(), ABSORBER_CONTROLLERS="strategy_plugin")
    ros = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--scenario", "default", "--controller",
                          "test_bang_bang", "--json", "--out", str(tmp_path), "--no-record"], env=env,
                         capture_output=True, text=True, timeout=240)
    assert ros.returncode == 0, ros.stderr
    assert json.loads(ros.stdout)["controller"] == "test_bang_bang"
