"""Scenario validation and the `absorber sim` command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from absorber_ros.errors import ScenarioError
from absorber_ros.scenario_file import load_scenario


def absorber(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "absorber_ros", *args], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=300)


@pytest.mark.parametrize("name", ["default", "elastic", "viscous", "noisy"])
def test_shipped_scenarios_load(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.rig.stroke == 0.090 and s.valve.area_max == 20e-6 and s.control.step == 1e-4


def test_noisy_scenario_values():
    s = load_scenario("noisy").sensors
    assert s.pressure.noise >= 500.0 and s.pressure.bias >= 300.0 and s.pressure.bits == 16
    assert s.pressure.range_max == 2e6
    assert s.temperature.noise >= 0.3 and s.temperature.lag >= 5e-3
    assert s.acceleration.noise >= 2.0 and s.displacement.noise >= 20e-6
    assert all(getattr(s, c).latency >= 1 for c in ("pressure", "temperature", "acceleration", "displacement"))


@pytest.mark.parametrize(
    ("text", "key", "needle"),
    [
        ("impact: {mas: 5.0}", "impact.mas", "unknown key"),
        ("impact: {mass: heavy}", "impact.mass", "expected a number"),
        ("impact: {mass: -3.0}", "impact.mass", "(0, 10000]"),
        ("rig: {stroke: 0.1}", "rig.stroke", "<= rig.h02"),
        ("control: {substeps: 2.5}", "control.substeps", "integer"),
        ("valve: {actuator: {model: magic}}", "valve.actuator.model", "ideal, lag, rate"),
        # each in range, together up to 10^8 steps (22 GB of trace): refused before anything runs
        ("control: {step: 1.0e-6, duration_max: 100.0}", "control.step",
         "1e-06 s over impact.time + control.duration_max = 100.001 s is 100000500 steps; a run has at most 10000000"),
    ],
)
def test_bad_scenario_file_names_key_value_and_range(tmp_path, text, key, needle):
    f = tmp_path / "bad.yaml"
    f.write_text("base: default\n" + text + "\n")
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(f))
    assert exc.value.key == key
    assert needle in str(exc.value)
    trace = tmp_path / "trace.csv"
    r = absorber("sim", "--scenario", str(f), "--trace", str(trace))
    assert r.returncode != 0
    assert key in r.stderr and needle in r.stderr
    assert "Traceback" not in r.stderr
    assert not trace.exists()


def test_bad_override_value():
    r = absorber("sim", "--set", "valve.area_max=-1")
    assert r.returncode == 2 and "valve.area_max" in r.stderr and "out of range" in r.stderr


def test_sim_json_and_trace(tmp_path):
    trace = tmp_path / "t.csv"
    r = absorber("sim", "--json", "--trace", str(trace), "--set", "passive.area=7.1e-6",
                 "--set", "disturbance.stiffness=2000", "--controller", "passive")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    for key in ("peak_deceleration", "max_displacement", "stop_time", "stop_displacement", "bottomed",
                "energy_absorbed_fraction", "feasible_optimum_deceleration", "optimality_ratio",
                "valve_total_variation", "scenario", "controller"):
        assert key in m
    assert m["controller"] == "passive" and m["scenario"] == "default"
    assert m["feasible_optimum_deceleration"] == pytest.approx(168.4, rel=5e-3)
    header = trace.read_text().splitlines()[0].split(",")
    assert header[:11] == ["t", "u", "v", "a", "p1", "p2", "T1", "T2", "Av", "F_abs", "a_opt"]


def test_sim_overrides_change_the_run():
    base = json.loads(absorber("sim", "--json").stdout)
    heavy = json.loads(absorber("sim", "--json", "--set", "impact.mass=6.0", "--set", "rig.stroke=0.085",
                                "--set", "control.step=2e-4").stdout)
    assert heavy["peak_deceleration"] != base["peak_deceleration"]
    assert heavy["feasible_optimum_deceleration"] > base["feasible_optimum_deceleration"]


def test_readable_summary():
    r = absorber("sim")
    assert r.returncode == 0
    assert "optimality ratio" in r.stdout and "feasible optimum" in r.stdout


@pytest.mark.parametrize("command", ["sim", "run"])
def test_a_campaign_spec_given_as_the_scenario_is_named_as_one(command):
    spec = ROOT / "campaigns" / "actuator.yaml"
    r = absorber(command, "--scenario", str(spec))
    assert r.returncode == 2, r.stderr
    assert "`set`: unknown key" in r.stderr
    assert f"{spec} looks like a campaign spec: run it with `absorber sweep {spec} --out DIR`" in r.stderr
    assert "Traceback" not in r.stderr


def test_python_and_compiled_kernels_agree():
    """The numba copy and the plain-Python copy of the kernel run the same source: same numbers."""
    import os

    env = dict(os.environ, ABSORBER_JIT="0")
    py = subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--json", "--scenario", "viscous"],
                        capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    jit = absorber("sim", "--json", "--scenario", "viscous")
    a, b = json.loads(py.stdout), json.loads(jit.stdout)
    for key in ("peak_deceleration", "max_displacement", "energy_absorbed_fraction", "stop_displacement"):
        assert a[key] == pytest.approx(b[key], rel=1e-12), key


def test_run_refuses_bad_launch_options_before_starting_anything():
    for opt, val in (("--sched-fifo", "150"), ("--sched-fifo", "-1"), ("--real-time-factor", "0")):
        r = absorber("run", opt, val, "--no-record")
        assert r.returncode == 2, (opt, r.stdout, r.stderr)
        assert opt in r.stderr and "Traceback" not in r.stderr, r.stderr
