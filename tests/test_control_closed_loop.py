"""Closed-loop targets of issue 3 on representative cases (the full grid is in the slow test)."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, scenario

from absorber_ros.control import STAGES, controller_names
from absorber_ros.sim import simulate

IPC = controller_names("paper")
TIGHT = {"two_stage": 1.01, "assumed_kinematics": 1.01}


def test_all_strategies_are_registered():
    names = controller_names()
    for n in (*IPC, "aia", "passive"):
        assert n in names


@pytest.mark.parametrize(("name", "ctrl"), list(itertools.product(("default", "elastic", "viscous"), IPC)))
def test_ideal_sensors_reach_the_feasible_optimum(name, ctrl):
    s = scenario(name)
    m = simulate(s, ctrl).metrics
    assert not m["bottomed"]
    assert abs(m["stop_displacement"] - s.rig.stroke) <= 0.5e-3
    assert m["max_displacement"] <= s.rig.stroke + 0.5e-3
    assert m["energy_absorbed_fraction"] >= 0.995
    assert m["optimality_ratio"] <= TIGHT.get(ctrl, 1.02)
    assert m["feasible"]


@pytest.mark.parametrize(("dist", "ctrl"), list(itertools.product(
    ({}, {"disturbance.stiffness": 2000.0}, {"disturbance.damping": 40.0}), IPC)))
def test_noisy_sensors(dist, ctrl):
    s = scenario("noisy", **dist)
    m = simulate(s, ctrl).metrics
    assert not m["bottomed"]
    assert abs(m["stop_displacement"] - s.rig.stroke) <= 2e-3
    assert m["optimality_ratio"] <= 1.05


@pytest.mark.parametrize(("M", "v0", "dist", "ctrl"), [
    (2.5, 3.0, {}, "assumed_kinematics"),
    (2.5, 6.0, {}, "two_stage"),
    (7.5, 6.0, {"disturbance.stiffness": 2000.0}, "assumed_kinematics"),
    (4.0, 3.0, {"disturbance.damping": 40.0}, "constant_valve"),
    (7.5, 3.0, {"disturbance.damping": 40.0}, "two_stage"),
    # heavy and slow: the quadratic plan cannot start (the closed valve builds the force too slowly) and
    # relaxes later in the step; it used to open fully at the end of every step and bottom (ratio 84.6, 56.6)
    (7.5, 3.0, {}, "assumed_kinematics_quadratic"),
    (7.5, 3.4, {"disturbance.damping": 40.0}, "assumed_kinematics_quadratic"),
])
def test_robustness_corners(M, v0, dist, ctrl):
    s = scenario("default", **{"impact.mass": M, "impact.velocity": v0, **dist})
    m = simulate(s, ctrl).metrics
    assert not m["bottomed"]
    assert m["optimality_ratio"] <= 1.03
    assert abs(m["stop_displacement"] - s.rig.stroke) <= 0.5e-3


@pytest.mark.slow
@pytest.mark.parametrize("ctrl", IPC)
def test_robustness_grid(ctrl):
    """Issue 3: mass 4-7.5 kg x v0 3-6 m/s x {none, elastic, viscous}, and 2.5 kg without disturbance."""
    worst = 0.0
    for M, v0 in itertools.product((2.5, 4.0, 5.0, 6.0, 7.5), (3.0, 4.0, 5.0, 6.0)):
        for dist in ({}, {"disturbance.stiffness": 2000.0}, {"disturbance.damping": 40.0}):
            if M < 4.0 and dist:
                continue
            s = scenario("default", **{"impact.mass": M, "impact.velocity": v0, **dist})
            m = simulate(s, ctrl).metrics
            assert not m["bottomed"], (M, v0, dist)
            assert m["optimality_ratio"] <= 1.03, (M, v0, dist, m["optimality_ratio"])
            worst = max(worst, m["optimality_ratio"])
    assert worst > 1.0


def test_baselines():
    p = simulate(scenario("default"), "passive").metrics
    assert p["optimality_ratio"] == pytest.approx(2.0, abs=0.05)
    a0 = simulate(scenario("default"), "aia").metrics
    assert a0["optimality_ratio"] <= 1.01 and not a0["bottomed"]
    for name in ("elastic", "viscous"):
        a = simulate(scenario(name), "aia").metrics
        ak = simulate(scenario(name), "assumed_kinematics").metrics
        assert a["optimality_ratio"] > 1.05 > ak["optimality_ratio"]  # open-loop AIA is not robust


def test_infeasible_plateau_is_reported():
    s = scenario("default", **{"impact.mass": 2.5, "impact.velocity": 3.0, "disturbance.damping": 40.0})
    m = simulate(s, "assumed_kinematics").metrics
    assert m["feasible"] is False
    assert "not reachable" in m["feasibility_note"]
    assert not m["bottomed"]


def test_trace_carries_the_controller_signals():
    r = simulate(scenario("default"), "assumed_kinematics")
    c = r.trace.columns
    moving = (r.trace.t_rel > 1e-3) & (r.trace.t_rel < 0.02)
    for col in ("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage"):
        assert np.all(np.isfinite(c[col][moving])), col
    stages = {STAGES[int(i)] for i in c["ctrl_stage"][np.isfinite(c["ctrl_stage"])]}
    assert {"rest", "closed", "gidp", "stopped"} <= stages
    # the command shapes the opening inside a step on the plateau
    gidp = c["ctrl_stage"] == STAGES.index("gidp")
    assert np.any(np.abs(c["cmd_end"][gidp] - c["cmd_start"][gidp]) > 1e-9)
    # the KOC target the controller used matches the truth's KOC on the plateau (ideal sensors)
    plateau = gidp & (r.trace.t_rel > 0.012) & (r.trace.t_rel < 0.025)
    assert np.allclose(c["ctrl_a_opt"][plateau], c["a_opt"][plateau], rtol=1e-3)


def test_deterministic_on_noisy():
    a = simulate(scenario("noisy"), "two_stage")
    b = simulate(scenario("noisy"), "two_stage")
    for col in ("u", "v", "Av", "ctrl_a_opt"):
        x, y = a.trace[col], b.trace[col]
        assert np.array_equal(np.nan_to_num(x, nan=-1.0), np.nan_to_num(y, nan=-1.0)), col


def absorber(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "absorber_ros", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, env={"MPLBACKEND": "Agg", "PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})


def test_sim_cli_reports_controller_metrics():
    """`absorber sim --json` reports the numbers of the in-process run, and they say the controller works."""
    r = absorber("sim", "--controller", "assumed_kinematics", "--json")
    assert r.returncode == 0, r.stderr
    m = json.loads(r.stdout)
    ref = simulate(scenario("default"), "assumed_kinematics").metrics
    for k in ("tracking_rms", "tracking_integral", "plateau_flatness", "rebound_velocity", "valve_total_variation",
              "peak_deceleration", "optimality_ratio", "energy_absorbed_fraction", "stop_time"):
        assert m[k] == pytest.approx(ref[k], rel=1e-12, abs=0.0), k
    assert m["valve_switches"] == ref["valve_switches"] and type(m["valve_switches"]) is int
    us = m["controller_step_us"]
    assert 0.0 < us["median"] <= us["p99"] <= us["max"]
    # the KOC is tracked: error within 0.1 % of the plateau level, force flat to 2 %, little rebound
    assert m["tracking_rms"] < 1e-3 * m["feasible_optimum_deceleration"]
    assert m["plateau_flatness"] < 0.02
    assert 0.0 < m["rebound_velocity"] < 0.01 * scenario("default").impact.velocity
    assert m["optimality_ratio"] < 1.01


def test_compare_cli_table_json_and_figures(tmp_path):
    r = absorber("compare", "--scenario", "elastic", "--controllers", "assumed_kinematics,aia,passive",
                 "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out["runs"]) == {"assumed_kinematics", "aia", "passive"}
    assert out["runs"]["assumed_kinematics"]["optimality_ratio"] < out["runs"]["aia"]["optimality_ratio"]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["deceleration.png", "force_displacement.png", "force_time.png", "valve_opening.png"]
    assert all((tmp_path / p).stat().st_size > 20_000 for p in pngs)
    r = absorber("compare", "--controllers", "two_stage,passive")
    assert r.returncode == 0 and "two_stage" in r.stdout and "ratio" in r.stdout
    bad = absorber("compare", "--controllers", "nonesuch")
    assert bad.returncode == 2 and "nonesuch" in bad.stderr and "Traceback" not in bad.stderr
    assert math.isfinite(out["feasible_optimum_deceleration"])


@pytest.mark.parametrize("name", ["default", "noisy"])
def test_horizon_variant(name):
    """The receding horizon is a tunable (`controller.tuning.horizon`), not a strategy name."""
    m = simulate(scenario(name, **{"controller.tuning.horizon": 2.0}), "assumed_kinematics").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= (1.01 if name == "default" else 1.02)
