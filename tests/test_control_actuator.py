"""The controller's actuator model against the plant's, and the actuator-aware IPC frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.control.actuator import Actuator
from absorber_ros.physics import Plant, ValveCommand


@pytest.mark.parametrize("over", [
    {"valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4, "valve.actuator.dead_time": 2e-4},
    {"valve.actuator.model": "lag", "valve.actuator.time_constant": 3e-4, "valve.actuator.dead_time": 1.5e-4},
    {"valve.actuator.model": "rate", "valve.actuator.rate_limit": 0.01, "valve.actuator.dead_time": 2.5e-4},
    {"valve.actuator.model": "ideal", "valve.actuator.dead_time": 3e-4},
    {"valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4},
])
def test_actuator_window_matches_the_plant(over: dict) -> None:
    """Under random shaped commands the predicted actual opening equals the plant's at every step end."""
    s = scenario("default", **over)
    plant = Plant(s)
    rng = np.random.default_rng(3)
    act = Actuator(s.valve.actuator, s.control.step, s.valve.area_min, s.valve.area_max, s.control.substeps)
    res = plant.initial(rng)
    while not res.state.impacted:  # at rest the plant's valve sits at its command: keep it closed
        act.push(res.state.step, ValveCommand.constant(0.0))
        act.advance(res.state.step)
        res = plant.step(res.state, ValveCommand.constant(0.0), rng)
    errs = []
    for _ in range(60):
        k = res.state.step
        cmd = ValveCommand(tuple(float(x) for x in rng.uniform(-2e-6, 22e-6, size=int(rng.integers(1, 4)))), k)
        # the prediction before the command is known: the part of the step the dead time fixes
        act.push(k, cmd)
        w = act.advance(k)
        res = plant.step(res.state, cmd, rng)
        errs.append(abs(w[-1] - res.truth.area))
    assert max(errs) < 1e-15 * 20e-6 + 1e-18, max(errs)


def test_invert_lag_follows_a_ramp() -> None:
    """With the lag inverted, the actual opening follows a required ramp after the start-up error decays."""
    s = scenario("default", **{"valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4})
    act = Actuator(s.valve.actuator, s.control.step, 0.0, 20e-6, 2)
    slope = 1.1e-6 / 1e-3 * 1e-4  # 1.1 mm²/ms per step
    err = []
    for k in range(60):
        req = (5e-6 + slope * k, 5e-6 + slope * (k + 0.5), 5e-6 + slope * (k + 1))
        cmd = ValveCommand(act.invert(req, act.area, 2.0), k)
        act.push(k, cmd)
        act.advance(k)
        err.append(abs(act.area - req[-1]))
    assert err[0] > 1e-6 and max(err[-20:]) < 0.01e-6
    lazy = Actuator(s.valve.actuator, s.control.step, 0.0, 20e-6, 2)
    for k in range(60):  # the plain required profile as command lags by about tau * slope
        req = (5e-6 + slope * k, 5e-6 + slope * (k + 0.5), 5e-6 + slope * (k + 1))
        lazy.push(k, ValveCommand(req, k))
        lazy.advance(k)
    assert abs(lazy.area - req[-1]) > 0.4 * 5e-4 * slope / 1e-4


def test_lead_time_of_the_lag() -> None:
    s = scenario("default", **{"valve.actuator.model": "lag", "valve.actuator.time_constant": 5e-4})
    act = Actuator(s.valve.actuator, 1e-4, 0.0, 20e-6)
    assert act.lead_time(0.0, 11.3e-6) == pytest.approx(-5e-4 * math.log(1 - 11.3 / 20))
    assert act.lead_time(5e-6, 4e-6) == 0.0
