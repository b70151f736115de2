"""The plant's sensor models (model.md): first-order lag, latency and the quantiser, against closed forms.

The lag is discretised exactly for an input held over the step: the response to a unit step is
``1 - exp(-k dt / τ)`` at sample k. The quantiser rounds to ``lsb = (max - min) / (2^bits - 1)``
after clipping to ``[min, max]``; the bias is added before it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.physics.plant import SENSOR_CHANNELS, Plant, SensorState

P1, P2, T1, T2, ACC, DISP = range(6)
assert SENSOR_CHANNELS == ("p1", "p2", "T1", "T2", "a", "u")


# ---------------------------------------------------------------- the one place that reaches into the plant
def sensor_state(plant: Plant, values: tuple[float, ...]) -> SensorState:
    """Lag filters settled at `values`, latency buffers full of them."""
    return SensorState(values, tuple(values for _ in range(plant.max_latency + 1)))


def measure(plant: Plant, st: SensorState, values: tuple[float, ...],
            rng: np.random.Generator) -> tuple[SensorState, tuple[float, ...]]:
    return plant._measure(st, values, rng)


def responses(plant: Plant, start: tuple[float, ...], values: tuple[float, ...], n: int) -> np.ndarray:
    """Sensor outputs over `n` samples after the true values jump from `start` to `values`."""
    rng = np.random.default_rng(0)
    st = sensor_state(plant, start)
    out = []
    for _ in range(n):
        st, y = measure(plant, st, values, rng)
        out.append(y)
    return np.array(out)


ZERO, ONE = (0.0,) * 6, (1.0,) * 6


@pytest.mark.parametrize("tau", [1e-4, 3.7e-4, 2e-3])
def test_lag_step_response_is_the_first_order_exponential(tau: float) -> None:
    plant = Plant(scenario("default", **{"sensors.temperature.lag": tau}))
    dt = plant.dt
    y = responses(plant, ZERO, ONE, 60)
    k = np.arange(1, 61)
    expected = 1.0 - np.exp(-k * dt / tau)
    assert np.allclose(y[:, T1], expected, rtol=0.0, atol=1e-13)
    assert np.array_equal(y[:, T1], y[:, T2])
    k_tau = round(tau / dt)
    if math.isclose(k_tau * dt, tau, rel_tol=1e-9):  # the time constant: 63.2 % after tau
        assert y[k_tau - 1, T1] == pytest.approx(1.0 - math.exp(-1.0), abs=1e-12)
    # channels without lag follow at once
    assert np.all(y[:, [P1, P2, ACC, DISP]] == 1.0)


def test_lag_response_to_a_step_down_and_its_scale() -> None:
    tau = 5e-4
    plant = Plant(scenario("default", **{"sensors.pressure.lag": tau}))
    y = responses(plant, (3e5,) * 6, (1e5,) * 6, 20)
    k = np.arange(1, 21)
    assert np.allclose(y[:, P1], 1e5 + 2e5 * np.exp(-k * plant.dt / tau), rtol=1e-14)


@pytest.mark.parametrize("latency", [1, 4])
def test_latency_delays_the_lagged_value_by_whole_steps(latency: int) -> None:
    tau = 3e-4
    lagged = Plant(scenario("default", **{"sensors.displacement.lag": tau}))
    delayed = Plant(scenario("default", **{"sensors.displacement.lag": tau,
                                            "sensors.displacement.latency": latency}))
    y0 = responses(lagged, ZERO, ONE, 30)[:, DISP]
    y = responses(delayed, ZERO, ONE, 30)[:, DISP]
    assert np.all(y[:latency] == 0.0)
    assert np.array_equal(y[latency:], y0[:-latency])
    # the undelayed channels are untouched by another channel's latency
    assert np.all(responses(delayed, ZERO, ONE, 3)[:, P1] == 1.0)


QUANT = {"sensors.pressure.bits": 8, "sensors.pressure.range_min": 1.0e5, "sensors.pressure.range_max": 1.255e5}
"""8 bits over 25.5 kPa: lsb = 25500 / 255 = 100 Pa."""


def quantised(values: list[float], **extra: float) -> np.ndarray:
    plant = Plant(scenario("default", **(QUANT | extra)))
    rng = np.random.default_rng(0)
    out = []
    for x in values:
        _, y = measure(plant, sensor_state(plant, (x,) * 6), (x,) * 6, rng)
        out.append(y[P1])
    return np.array(out)


def test_quantiser_rounds_to_the_nearest_step() -> None:
    x = [1.0e5, 1.0e5 + 49.9, 1.0e5 + 50.1, 1.0e5 + 149.9, 1.0e5 + 150.1, 1.2e5 + 12.0, 1.255e5]
    want = [1.0e5, 1.0e5, 1.001e5, 1.001e5, 1.002e5, 1.2e5, 1.255e5]
    assert quantised(x) == pytest.approx(want, rel=1e-14)


def test_quantiser_clips_to_its_range() -> None:
    y = quantised([0.0, 9.99e4, 1.3e5, 1e9])
    assert y == pytest.approx([1.0e5, 1.0e5, 1.255e5, 1.255e5], rel=1e-14)


def test_quantiser_output_is_on_the_grid_and_within_half_a_step() -> None:
    rng = np.random.default_rng(3)
    x = rng.uniform(1.0e5, 1.255e5, 500)
    y = quantised(list(x))
    steps = (y - 1.0e5) / 100.0
    assert np.allclose(steps, np.round(steps), atol=1e-9)
    assert np.all(np.abs(y - x) <= 50.0 + 1e-9)
    assert len(np.unique(np.round(steps))) > 200  # the grid is 100 Pa, not coarser


def test_bias_is_added_before_quantisation() -> None:
    y = quantised([1.0e5 + 100.0, 1.0e5 + 100.0], **{"sensors.pressure.bias": 30.0})
    assert y == pytest.approx([1.001e5, 1.001e5], rel=1e-14)
    y = quantised([1.0e5 + 100.0], **{"sensors.pressure.bias": 70.0})
    assert y == pytest.approx([1.002e5], rel=1e-14)


def test_no_quantiser_passes_values_through() -> None:
    plant = Plant(scenario("default"))
    v = (1.234567e5, 2.3456789e5, 293.151, 301.7, -123.456, 0.0123456789)
    _, y = measure(plant, sensor_state(plant, v), v, np.random.default_rng(0))
    assert y == v
