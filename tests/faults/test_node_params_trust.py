"""Issue 27: parameters that name code, and parameters that follow the last word (real nodes, real `ros2`)."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from support import PY, env

from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros
ROS2 = str(Path(sys.executable).with_name("ros2"))

SNEAKY = '''
import pathlib, os
pathlib.Path(os.environ["SNEAKY_MARK"]).write_text("imported")
def law(t, u, v):
    return 0.0
'''


def ros2(e: dict[str, str], *argv: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *argv], env=e, capture_output=True, text=True, timeout=timeout)


def _wait_node(e: dict[str, str], name: str, timeout: float = 60) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        r = ros2(e, "param", "get", "--no-daemon", "--spin-time", "2", name, "diagnostics_period")
        if r.returncode == 0:
            return
        time.sleep(0.5)
    raise AssertionError(f"{name} did not come up")


def test_a_force_law_cannot_be_set_over_ros_at_run_time(tmp_path):
    """`ros2 param set /absorber/plant_node disturbance.custom M:F` on a waiting plant used to be accepted
    and the next `reset` imported M (its top level ran on the rig). Now it is refused naming the key and
    where to set it instead; a reset imports nothing and the plant stays up. Both a module of the standard
    library and one of the user's, one after the other on one plant."""
    (tmp_path / "sneaky.py").write_text(SNEAKY)
    mark = tmp_path / "imported.txt"
    e = env(next_domain_id(), SNEAKY_MARK=str(mark))
    e["PYTHONPATH"] = f"{e['PYTHONPATH']}:{tmp_path}"
    plant = subprocess.Popen([PY, "-m", "plant_node", "--ros-args", "-p", f"out_dir:={tmp_path}"], env=e,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _wait_node(e, "/absorber/plant_node")
        values = ("os:getcwd", "sneaky:law")  # the user's last: a reset would import it were it taken
        for value in values:
            r = ros2(e, "param", "set", "--no-daemon", "--spin-time", "5", "/absorber/plant_node",
                     "disturbance.custom", value)
            assert "names code" in r.stdout + r.stderr and "disturbance.custom" in r.stdout + r.stderr, (value, r)
        g = ros2(e, "param", "get", "--no-daemon", "--spin-time", "5", "/absorber/plant_node", "disturbance.custom")
        assert g.returncode == 0 and not any(v in g.stdout for v in values), g
        c = ros2(e, "service", "call", "/absorber/reset", "std_srvs/srv/Trigger")
        assert c.returncode == 0 and "success=True" in c.stdout, c
        assert not mark.exists()
        assert plant.poll() is None
    finally:
        plant.terminate()
        out, _ = plant.communicate(timeout=20)
    assert not mark.exists(), out


def test_runtime_refusal_lets_registered_and_unchanged_laws_through(monkeypatch):
    from absorber_ros import forcelaw

    monkeypatch.setattr(forcelaw, "registered_force_laws", lambda: {"gust": "rigpkg.laws:gust"})
    assert forcelaw.runtime_change_refusal("rigpkg.laws:gust", "") is None
    assert forcelaw.runtime_change_refusal("a:b", "a:b") is None  # unchanged (as launched)
    assert forcelaw.runtime_change_refusal("", "a:b") is None  # unset: no code
    why = forcelaw.runtime_change_refusal("os:getcwd", "")
    assert why is not None and "gust (rigpkg.laws:gust)" in why and "--set disturbance.custom" in why
