"""A pressure channel at its quantiser's range limit is detected and bridged by the model, and said."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.control import make_controller
from absorber_ros.physics import Plant, SensorSample
from absorber_ros.sim import simulate
from absorber_ros.topics import as_received

HEAVY = {"impact.mass": 7.5, "impact.velocity": 6.0}
"""p2 passes the noisy scenario's 2 MPa pressure range."""


def _closed_loop(s, name: str):  # type: ignore[no-untyped-def]
    c = make_controller(name, s)
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng)
    c.reset()
    rows = []
    for _ in range(plant.impact_step + 400):
        smp = as_received(res.sample)
        out = c.step(smp)
        rows.append((smp.p2, res.truth.p2, out.notes, c.est.last, res.truth.v))
        res = plant.step(res.state, out.command, rng)
    return rows


def test_saturated_p2_is_bridged_and_reported() -> None:
    s = scenario("noisy", **HEAVY)
    rmax = s.sensors.pressure.range_max
    rows = _closed_loop(s, "assumed_kinematics")
    sat = [r for r in rows if r[0] >= rmax - 1.0]
    assert sat, "the scenario no longer saturates p2"
    assert all(any("p2" in n for n in r[2]) for r in sat)  # every saturated sample is reported
    assert not any(r[2] for r in rows if r[0] < rmax * 0.99)  # and none that is not
    # the bridged p2 follows the truth beyond the range (not taken at face value); the sample is one
    # step old (latency 1), so it is compared with the previous step's truth, until the object stops
    errs = [abs(r[3].p2 - prev[1]) / prev[1] for prev, r in zip(rows, rows[1:], strict=False)
            if r[0] >= rmax - 1.0 and r[3] is not None and prev[1] > rmax * 1.05 and r[4] > 0.05 * s.impact.velocity]
    assert len(errs) > 20 and max(errs) < 0.05, max(errs)


def test_saturated_run_holds_the_limit() -> None:
    m = simulate(scenario("noisy", **HEAVY), "assumed_kinematics").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= 1.03


def _estimator_after_onset():  # type: ignore[no-untyped-def]
    """The `noisy` estimator after five rest samples and the impact's onset, valve closed."""
    from absorber_ros.control import ControllerConfig
    from absorber_ros.control.estimation import StateEstimator
    from absorber_ros.physics import ValveCommand

    s = scenario("noisy")
    r = s.rig
    est = StateEstimator(ControllerConfig.from_scenario(s))
    for k in range(5):
        est.update(SensorSample(k * 1e-4, k, r.p01, r.p02, r.T01, r.T02, 0.0, 0.0))
    est.update(SensorSample(5e-4, 5, r.p01, r.p02, r.T01, r.T02, -5.0, 5e-4))
    est.commanded(ValveCommand.constant(0.0))
    return est, r, s.sensors.pressure.range_max


def test_both_channels_saturated_is_a_fault() -> None:
    est, r, rmax = _estimator_after_onset()
    e = est.update(SensorSample(6e-4, 6, rmax, rmax, r.T01, r.T02, -5.0, 1e-3))
    assert e.state is None and "pressure sample unusable" in e.fault


@pytest.mark.parametrize("ch", ["p1"])
def test_saturated_p1_alone_is_bridged(ch: str) -> None:
    est, r, rmax = _estimator_after_onset()
    e = est.update(SensorSample(6e-4, 6, rmax, r.p02 * 1.01, r.T01, r.T02, -5.0, 1e-3))
    assert e.fault == "" and any(ch in n for n in est.notes)  # a usable state, and the note
    # a reading at the limit only says "at least this much": the bridge never goes below it
    assert est.last is not None and est.last.p1 >= rmax - est.bias1
