"""The state estimator: onset, velocity accuracy on noisy sensors, fallbacks, faults, calibration."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.control import make_controller
from absorber_ros.control.base import ControllerConfig
from absorber_ros.control.estimation import StateEstimator
from absorber_ros.physics import Plant, SensorSample
from absorber_ros.sim import simulate


def closed_loop_errors(s, ctrl="assumed_kinematics"):
    """Run the loop by hand; per step the estimate the command used vs the truth at that instant."""
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    c = make_controller(ctrl, s)
    c.reset()
    res = plant.initial(rng)
    rows, onset = [], None
    for k in range(3000):
        out = c.step(res.sample)
        tr = res.truth
        if onset is None and c.est.phase == "moving":
            onset = k
        if out.stage not in ("stopped", "rest", "safe") and c.x_last is not None:
            x = c.x_last
            rows.append((tr.t - plant.impact_time, x.v - tr.v, x.u - tr.u, x.a - tr.a))
        res = plant.step(res.state, out.command.clipped(s.valve.area_min, s.valve.area_max), rng)
        if tr.impacted and tr.v < 0.0:
            break
    return np.array(rows), onset, plant.impact_step


def test_onset_detected_on_the_first_moving_sample_with_ideal_sensors():
    _, onset, k_imp = closed_loop_errors(scenario("default"))
    assert onset == k_imp + 1  # the impact sample itself still shows u = 0 and no acceleration


@pytest.mark.parametrize("seed", [1, 7])
def test_velocity_error_on_noisy_sensors(seed):
    """Bound: RMS velocity error <= 0.01 m/s after the first 2 ms, max <= 0.04 m/s.

    Why 0.01 m/s: the KOC target scales with v², so a velocity error dv moves it by 2 dv/v; at the
    plateau's 2-4 m/s that is 0.5-1 % of a_opt, the size of the noisy target (ratio <= 1.05) budget
    left after the latency. (The issue reports 1.1-1.2 with +-0.02 m/s.) A 20 µm displacement noise
    at 10 kHz alone would allow sigma_v ~ sqrt(12) 20 µm / (N^1.5 dt) ~ 0.01 m/s for N = 20 samples;
    the pressure-based acceleration input tightens it further.
    """
    rows, onset, k_imp = closed_loop_errors(scenario("noisy", **{"control.seed": seed}))
    assert k_imp < onset <= k_imp + 3  # latency 1 + detection threshold
    late = rows[rows[:, 0] > 2e-3]
    assert np.sqrt(np.mean(late[:, 1] ** 2)) < 0.01
    assert np.max(np.abs(late[:, 1])) < 0.04
    assert np.sqrt(np.mean(late[:, 2] ** 2)) < 20e-6  # better than one raw displacement sample
    assert np.sqrt(np.mean(late[:, 3] ** 2)) < 2.0  # better than the raw accelerometer (2 m/s^2)


@pytest.mark.parametrize("override", [{"sensors.displacement.enabled": False}, {"sensors.displacement.dropout": 0.3}])
def test_displacement_sensor_off_or_dropping_falls_back_to_the_gas_state(override):
    s = scenario("default", **override)
    rows, onset, k_imp = closed_loop_errors(s)
    assert onset <= k_imp + 2
    assert np.max(np.abs(rows[:, 2])) < 0.5e-3
    m = simulate(s, "assumed_kinematics").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= 1.02
    assert abs(m["stop_displacement"] - s.rig.stroke) < 2e-3


def test_gas_state_displacement_formula_is_exact_on_the_truth():
    s = scenario("default")
    est = StateEstimator(ControllerConfig.from_scenario(s))
    from conftest import open_loop

    tr = open_loop(s, 8e-6, n_steps=200)[-1].truth
    assert est.gas_displacement(tr.p1, tr.p2, tr.T1, tr.T2) == pytest.approx(tr.u, abs=1e-9)


def sample(step, p1=3e5, p2=3e5, a=0.0, u=0.0):
    return SensorSample(step * 1e-4, step, p1, p2, 293.15, 293.15, a, u)


@pytest.mark.parametrize("name", ["assumed_kinematics", "two_stage", "constant_valve", "constant_valve_alt", "aia"])
@pytest.mark.parametrize("bad", [dict(p1=math.nan), dict(p2=-5.0), dict(p1=math.inf), dict(p2=1e12), dict(p1=None),
                                 dict(u="garbage")])
def test_garbage_sample_gives_the_safe_area_and_a_fault(name, bad):
    s = scenario("default")
    c = make_controller(name, s)
    c.reset()
    for k in range(6):
        c.step(sample(k))
    out = c.step(sample(6, **bad))
    assert out.fault and out.stage == "safe"
    assert out.command.profile == (s.passive.area,)
    ok = c.step(sample(7))
    assert not ok.fault


def test_garbage_in_the_middle_of_a_stroke_does_not_crash_the_run():
    s = scenario("default", **{"sensors.pressure.dropout": 0.02, "sensors.acceleration.dropout": 0.05})
    m = simulate(s, "assumed_kinematics").metrics
    assert not m["bottomed"] and m["optimality_ratio"] < 1.2


def test_pressure_bias_is_calibrated_at_rest_when_significant():
    s = scenario("default", **{"sensors.pressure.bias": 5000.0, "impact.time": 0.001})
    cfg = ControllerConfig.from_scenario(s)
    est = StateEstimator(cfg)
    plant = Plant(s)
    rng = np.random.default_rng(0)
    res = plant.initial(rng)
    from absorber_ros.physics import ValveCommand

    while est.phase == "rest":
        est.update(res.sample)
        res = plant.step(res.state, ValveCommand.constant(0.0), rng)
    assert est.bias1 == pytest.approx(5000.0, abs=1.0) and est.bias2 == pytest.approx(5000.0, abs=1.0)
    est2 = StateEstimator(ControllerConfig.from_scenario(scenario("noisy")))
    est2.n_rest, est2.sum_p1, est2.sum_p2 = 4, 4 * (3e5 + 100.0), 4 * (3e5 - 100.0)
    est2._calibrate()  # 100 Pa on 4 samples of 0.5 kPa noise is not significant: left alone
    assert est2.bias1 == 0.0 and est2.bias2 == 0.0


def test_nominal_mass_mismatch_is_absorbed_by_the_identification():
    for M in (4.0, 6.5):
        m = simulate(scenario("default", **{"controller.mass": M}), "assumed_kinematics").metrics
        assert not m["bottomed"]
        assert m["optimality_ratio"] < 1.05
        assert abs(m["stop_displacement"] - 0.09) < 1e-3


@pytest.mark.parametrize(("ctrl", "override"), [
    ("assumed_kinematics", {"sensors.displacement.enabled": False}),
    ("two_stage", {"sensors.displacement.enabled": False}),
    ("assumed_kinematics", {"sensors.displacement.dropout": 0.9}),  # no false onset from the gas state at rest
])
def test_noisy_without_displacement_sensor(ctrl, override):
    """Gas-state displacement (chamber 2 isentropic, its mass through the valve law) replaces the sensor."""
    s = scenario("noisy", **override)
    rows, onset, k_imp = closed_loop_errors(s, ctrl)
    assert k_imp < onset <= k_imp + 4
    m = simulate(s, ctrl).metrics
    assert not m["bottomed"]
    assert m["optimality_ratio"] <= 1.05
    assert abs(m["stop_displacement"] - s.rig.stroke) < 1e-3


def test_lost_and_out_of_order_samples():
    s = scenario("default")
    plant = Plant(s)
    rng = np.random.default_rng(0)
    c = make_controller("assumed_kinematics", s)
    c.reset()
    res = plant.initial(rng)
    faults = []
    for k in range(150):
        keep = not (60 <= k < 63)  # three samples lost mid-stroke: the estimator coasts through them
        out = c.step(res.sample) if keep else None
        if out is not None:
            faults.append(out.fault)
            cmd = out.command
        res = plant.step(res.state, cmd, rng)
    assert not any(faults)
    assert c.x_last.v == pytest.approx(res.truth.v, abs=0.02)
    stale = c.step(dataclasses.replace(res.sample, step=res.sample.step - 5))
    assert stale.fault and "out of order" in stale.fault and stale.stage == "safe"


def test_saturated_pressure_sensor_is_bridged_by_the_gas_state():
    """7.5 kg at 6 m/s drives p2 to ~4 MPa, twice the noisy sensor's 2 MPa range: p2 then follows
    from chamber 2's isentropic law with its tracked mass (without that the run bottoms, ratio 1.28)."""
    s = scenario("noisy", **{"impact.mass": 7.5, "impact.velocity": 6.0})
    m = simulate(s, "assumed_kinematics").metrics
    assert not m["bottomed"]
    assert abs(m["stop_displacement"] - s.rig.stroke) < 2e-3
    assert m["optimality_ratio"] < 1.15
