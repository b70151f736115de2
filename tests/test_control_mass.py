"""Mass-blind operation (`controller.mass: unknown`): M_eq identified online (EPPC), docs/control.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.control import ControllerConfig, make_controller
from absorber_ros.control.estimation import StateEstimator
from absorber_ros.errors import ScenarioError
from absorber_ros.physics import Plant, SensorSample, ValveCommand
from absorber_ros.topics import as_received


def _synthetic(M: float, dF: float, sigma_a: float, n: int, seed: int = 0) -> list[SensorSample]:
    """Rest samples, then an impact whose pneumatic force ramps while M a = ΔF - F_pneu holds exactly."""
    s = scenario("noisy", **{"controller.mass": "unknown"})
    r, dt = s.rig, s.control.step
    rng = np.random.default_rng(seed)
    out = [SensorSample(k * dt, k, r.p01, r.p02, r.T01, r.T02, 0.0, 0.0) for k in range(5)]
    u, v = 0.0, 4.0
    for j in range(n):
        k = 5 + j
        p2 = r.p02 * (1.0 + 0.02 * j)  # chamber 2 compressed, chamber 1 held
        Fp = p2 * r.A2 - r.p01 * r.A1
        a = (dF - Fp) / M
        u += v * dt
        v += a * dt
        out.append(SensorSample(k * dt, k, r.p01, p2, r.T01, r.T02, a + sigma_a * rng.standard_normal(), u))
    return out


@pytest.mark.parametrize(("M", "dF"), [(3.7, 0.0), (6.2, 40.0), (2.5, -15.0)])
def test_mass_identified_from_synthetic_samples(M: float, dF: float) -> None:
    """The least-squares M_eq of F_pneu = -M a + ΔF recovers a known mass and ΔF from noisy accelerations."""
    cfg = ControllerConfig.from_scenario(scenario("noisy", **{"controller.mass": "unknown"}))
    assert not cfg.mass_known and math.isnan(cfg.mass)
    est = StateEstimator(cfg)
    samples = _synthetic(M, dF, 2.0, 30)
    for smp in samples:
        est.update(smp)
        est.commanded(ValveCommand.constant(0.0))
    assert est.mass_ready
    assert est.M == pytest.approx(M, rel=0.03)
    assert est.F == pytest.approx(dF, abs=0.05 * M * 100.0)  # ΔF restarted at the fit's intercept


def test_mass_stays_provisional_without_excitation() -> None:
    """No spread in the acceleration, no M_eq: the estimator keeps its provisional mass and says so."""
    cfg = ControllerConfig.from_scenario(scenario("noisy", **{"controller.mass": "unknown"}))
    est = StateEstimator(cfg)
    r = scenario("noisy").rig
    for k in range(5):
        est.update(SensorSample(k * 1e-4, k, r.p01, r.p02, r.T01, r.T02, 0.0, 0.0))
    for j in range(20):  # constant force: a constant, nothing to regress on
        est.update(SensorSample((5 + j) * 1e-4, 5 + j, r.p01, r.p02, r.T01, r.T02, -10.0, 1e-3 * (j + 1)))
        est.commanded(ValveCommand.constant(0.0))
    assert not est.mass_ready


def test_meq_within_5_percent_by_3_ms_on_noisy() -> None:
    s = scenario("noisy", **{"controller.mass": "unknown"})
    c = make_controller("assumed_kinematics", s)
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng)
    c.reset()
    seen = []
    for _ in range(plant.impact_step + 31):
        out = c.step(as_received(res.sample))
        seen.append((res.truth.t - plant.impact_time, out.M_eq))
        res = plant.step(res.state, out.command, rng)
    t3 = [m for t, m in seen if 2.95e-3 <= t <= 3.05e-3]
    assert t3 and abs(t3[0] - s.impact.mass) <= 0.05 * s.impact.mass, seen[-5:]
    assert any(m == 1.0 for t, m in seen if t > 0)  # it did start from the provisional mass


@pytest.mark.parametrize("scen", ["noisy", "realistic"])
def test_mass_blind_closed_loop_holds_the_limit(scen: str) -> None:
    from absorber_ros.sim import simulate

    m = simulate(scenario(scen, **{"controller.mass": "unknown"}), "assumed_kinematics").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= 1.03 and abs(m["stop_displacement"] - 0.09) < 2e-3


@pytest.mark.parametrize("value", ["heavy", -1.0, 0.0, "5 kg"])
def test_bad_controller_mass_is_named(value: object) -> None:
    with pytest.raises(ScenarioError, match="controller.mass"):
        scenario("default", **{"controller.mass": value})
