"""The environment and names a rig runs under, checked up front (issue 27, principle 3): a ROS_DOMAIN_ID that ROS
refuses (233, abc) and a namespace rclpy refuses (non-ASCII, too long for the rig's longest name) end `absorber run`
and the nodes themselves with a clear error, exit 2, no traceback, nothing written."""

from __future__ import annotations

import subprocess

import pytest
from support import PY, ROOT, env

from absorber_ros.ros.graph import next_domain_id
from absorber_ros.ros.names import RosNameError, check_namespace, rig_names

LONG = "a" * 300
NEAR = "a" * 230
"""A namespace rclpy's `validate_namespace` accepts, but with no room for `.../controller_node/set_parameters_...`."""


def _run(argv: list[str], domain: str, tmp_path, timeout: float = 60) -> subprocess.CompletedProcess:
    e = env(0)
    e["ROS_DOMAIN_ID"] = domain
    return subprocess.run([PY, "-m", "absorber_ros", *argv], cwd=tmp_path, env=e, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("domain", ["233", "abc", "-1", "1e3"])
def test_run_refuses_a_bad_domain_in_the_environment(tmp_path, domain):
    r = _run(["run", "--no-record"], domain, tmp_path)
    assert r.returncode == 2, r.stderr
    assert "ROS_DOMAIN_ID" in r.stderr and "[0, 232]" in r.stderr
    assert "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())  # no runs/ folder, no staging folder


def test_the_flag_wins_over_the_environment(tmp_path):
    r = _run(["run", "--domain-id", "233"], str(next_domain_id()), tmp_path)
    assert r.returncode == 2 and "--domain-id" in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("ns", ["über", LONG, NEAR, "rig a", "rig/1x//"])
def test_run_refuses_a_namespace_rclpy_refuses(tmp_path, ns):
    r = _run(["run", "--namespace", ns, "--out", str(tmp_path / "run")], str(next_domain_id()), tmp_path)
    assert r.returncode == 2, r.stderr
    assert "`--namespace`" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr) < 2000  # the 300 characters are not echoed in full
    assert not list(tmp_path.iterdir())


def test_longest_name_fits_for_every_accepted_namespace():
    from rclpy.validate_full_topic_name import validate_full_topic_name

    for n in (1, 100, 190):
        try:
            ns = check_namespace("r" * n)
        except RosNameError:
            continue
        for name in rig_names(ns):
            validate_full_topic_name(name)
    with pytest.raises(RosNameError, match="no room"):
        check_namespace(NEAR)
    assert check_namespace("rig_a/left") == "/rig_a/left"


@pytest.mark.parametrize("module", ["plant_node", "controller_node"])
@pytest.mark.parametrize(("domain", "ns"), [("233", None), ("abc", None), (None, "/über"), (None, "/" + LONG)])
def test_nodes_refuse_cleanly(module, domain, ns):
    e = env(next_domain_id())
    if domain is not None:
        e["ROS_DOMAIN_ID"] = domain
    argv = [PY, "-m", module, "--ros-args", "-p", "scenario:=default"] + (["-r", f"__ns:={ns}"] if ns else [])
    r = subprocess.run(argv, cwd=ROOT, env=e, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert f"{module}: error:" in r.stderr and "Traceback" not in r.stderr
    assert ("ROS_DOMAIN_ID" if domain else "namespace") in r.stderr
