"""A `disturbance.custom` force law that raises, has the wrong signature or returns a non-finite or
absurd value stops the run at once with exit 2, naming the function and the simulated time."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from conftest import ROOT

from absorber_ros.forcelaw import FORCE_LIMIT, ForceLawError
from absorber_ros.oracle import feasible_optimum
from absorber_ros.scenario_file import load_scenario
from absorber_ros.sim import simulate

LAWS = '''
import math
def nan_late(t, u, v):
    return math.nan if t > 1e-3 else 0.0
def huge(t, u, v):
    return 1e300
def inf_late(t, u, v):
    return math.inf if t > 2e-3 else 10.0
def boom(t, u, v):
    return 1.0 / (t - t)
def two_args(t, u):
    return 0.0
def text(t, u, v):
    return "ten"
def fine(t, u, v):
    return 0.0 * u
'''


@pytest.fixture
def laws(tmp_path, monkeypatch):
    (tmp_path / "userlaws.py").write_text(LAWS)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("userlaws", None)
    return tmp_path


def _scenario(name: str):
    return load_scenario("default", {"disturbance.custom": f"userlaws:{name}"})


@pytest.mark.parametrize(("name", "expect", "t_ms"), [
    ("nan_late", "returned nan", 1.0), ("huge", "returned 1e+300", 0.0), ("inf_late", "returned inf", 2.0),
    ("boom", "raised ZeroDivisionError", 0.0), ("text", "returned 'ten'", 0.0),
])
def test_bad_values_stop_plant_and_oracle_naming_function_and_time(laws, name, expect, t_ms):
    s = _scenario(name)
    for run in (feasible_optimum, lambda sc: simulate(sc, "passive")):
        t0 = time.perf_counter()
        with pytest.raises(ForceLawError) as ei:
            run(s)
        assert time.perf_counter() - t0 < 10.0
        msg = str(ei.value)
        assert f"userlaws:{name}" in msg and expect in msg and "disturbance.custom" in msg
        assert ei.value.t is not None and t_ms * 1e-3 <= ei.value.t < t_ms * 1e-3 + 1e-3, msg
        assert f"t = {ei.value.t * 1e3:.6g} ms" in msg


def test_wrong_signature_is_refused_at_load(laws):
    with pytest.raises(ForceLawError, match=r"userlaws:two_args.*signature \(t, u\).*f\(t, u, v\)"):
        simulate(_scenario("two_args"), "passive")


def test_good_law_still_runs(laws):
    m = simulate(_scenario("fine"), "passive").metrics
    assert m["optimality_ratio"] > 1.0
    assert FORCE_LIMIT == 1e9


@pytest.mark.parametrize("name", ["nan_late", "boom"])
def test_cli_sim_exits_2_within_seconds(tmp_path, name):
    (tmp_path / "userlaws.py").write_text(LAWS)
    (tmp_path / "s.yaml").write_text(f"base: default\ndisturbance:\n  custom: userlaws:{name}\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--scenario", str(tmp_path / "s.yaml")],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=60)
    assert r.returncode == 2, r.stderr
    assert time.perf_counter() - t0 < 30.0
    assert "Traceback" not in r.stderr
    assert f"userlaws:{name}" in r.stderr and "ms from the impact" in r.stderr
