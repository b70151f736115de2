"""Mass-blind operation (`controller.mass: unknown`): M_eq identified online (EPPC), docs/control.md."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.control import ControllerConfig, make_controller
from absorber_ros.control.estimation import DECISION_Z, StateEstimator
from absorber_ros.errors import ScenarioError
from absorber_ros.physics import Plant, SensorSample, ValveCommand
from absorber_ros.topics import as_received


def _synthetic(M: float, dF: float, sigma_a: float, n: int, seed: int = 0,
               rise: int | None = None) -> list[SensorSample]:
    """Rest samples, then an impact whose pneumatic force ramps (for `rise` samples, then holds) while
    M a = ΔF - F_pneu holds exactly, ΔF = `dF` + the rest's pneumatic force (a = 0 at rest)."""
    s = scenario("noisy", **{"controller.mass": "unknown"})
    r, dt = s.rig, s.control.step
    rng = np.random.default_rng(seed)
    out = [SensorSample(k * dt, k, r.p01, r.p02, r.T01, r.T02, 0.0, 0.0) for k in range(5)]
    u, v = 0.0, 4.0
    F_rest = r.p02 * r.A2 - r.p01 * r.A1
    for j in range(n):
        k = 5 + j
        p2 = r.p02 * (1.0 + 0.02 * min(j + 1, n if rise is None else rise))  # chamber 2 compressed, chamber 1 held
        Fp = p2 * r.A2 - r.p01 * r.A1
        a = (F_rest + dF - Fp) / M
        u += v * dt
        v += a * dt
        out.append(SensorSample(k * dt, k, r.p01, p2, r.T01, r.T02, a + sigma_a * rng.standard_normal(), u))
    return out


def _feed(samples: list[SensorSample], area: float = 0.0) -> StateEstimator:
    est = StateEstimator(ControllerConfig.from_scenario(scenario("noisy", **{"controller.mass": "unknown"})))
    for smp in samples:
        est.update(smp)
        est.commanded(ValveCommand.constant(area))
    return est


@pytest.mark.parametrize(("M", "dF"), [(3.7, 0.0), (6.2, 40.0), (2.5, -15.0), (5.0, -120.0)])
def test_mass_identified_from_synthetic_samples(M: float, dF: float) -> None:
    """The least-squares fit of the measured acceleration on the pneumatic force, a = (ΔF - F_pneu)/M,
    recovers a known mass and ΔF from noisy accelerations (ΔF = 0: the fit with ΔF at rest; else the free one)."""
    cfg = ControllerConfig.from_scenario(scenario("noisy", **{"controller.mass": "unknown"}))
    assert not cfg.mass_known and math.isnan(cfg.mass)
    est = _feed(_synthetic(M, dF, 2.0, 30))
    assert est.mass_ready
    assert est.M == pytest.approx(M, rel=0.03)
    assert est.F == pytest.approx(dF, abs=0.05 * M * 100.0)
    fit = est.mass_fit()
    assert fit is not None and fit[2] == pytest.approx(dF, abs=0.05 * M * 100.0)


def test_fit_from_the_first_sample_and_decision_mass_on_the_light_side() -> None:
    """Noise-free samples without disturbance: one sample of the impact gives the mass (ΔF at its rest
    value), the decision mass is lighter by `DECISION_Z` standard errors of 1/M (2 m/s² over the force)."""
    M = 4.0
    est = _feed(_synthetic(M, 0.0, 0.0, 1))  # the impact's first sample, its accelerometer noise-free
    assert est.phase == "moving" and not est.mass_ready
    theta, sig, dF = est.mass_fit()
    assert 1.0 / theta == pytest.approx(M, rel=1e-9) and dF == pytest.approx(est.F_rest, abs=1e-9)
    assert est.M == pytest.approx(M, rel=1e-9)  # the filter runs on the pending fit's mass
    last = _synthetic(M, 0.0, 0.0, 1)[-1]
    assert sig == pytest.approx(2.0 / (last.p2 * est.cfg.A2 - last.p1 * est.cfg.A1 - est.F_rest), rel=1e-9)
    assert sig > 0.0 and est.decision_mass() == pytest.approx(1.0 / (theta + DECISION_Z * sig), rel=1e-12)
    assert est.decision_mass() < M


def test_resisting_disturbance_reads_lighter_until_the_free_fit_takes_over() -> None:
    """A damping-like constant ΔF = -120 N: with ΔF taken at rest the first samples read a lighter mass
    (the early side of the lead decision); once its intercept is significant the free fit gives M."""
    M = 5.0
    early = _feed(_synthetic(M, -120.0, 2.0, 1, seed=3))
    assert early.decision_mass() < 0.5 * M
    late = _feed(_synthetic(M, -120.0, 2.0, 30, seed=3))
    assert late.mass_ready and late.M == pytest.approx(M, rel=0.05)


def test_identification_goes_on_after_the_valve_opens() -> None:
    """Newton's law holds whatever the valve does: with the valve commanded open from the impact on,
    M_eq is still fitted and adopted."""
    est = _feed(_synthetic(3.0, 0.0, 2.0, 30), area=20e-6)
    assert est.mass_ready and est.M == pytest.approx(3.0, rel=0.03)


def test_identification_ends_when_the_pneumatic_force_stops_rising() -> None:
    """After the rise the force holds; samples whose acceleration then drifts (a ΔF ramp the constant-ΔF
    model does not hold) no longer enter the fit."""
    M = 3.0
    samples = _synthetic(M, 0.0, 2.0, 30, rise=25)
    est = _feed(samples)
    assert est.mass_ready and not est.identifying
    m_end = est.M
    for j, smp in enumerate(samples[-5:]):  # more plateau samples, the reading drifting by 40 m/s² more each
        est.update(dataclasses.replace(smp, step=smp.step + 5, t=smp.t + 5e-4, a=smp.a - 40.0 * (j + 1)))
    assert est.M == m_end and est.M == pytest.approx(M, rel=0.03)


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


def _stages(scen: str, controller: str, n: int, **overrides: object) -> list[str]:
    """The stages of the first `n` steps of the impact (the step the impact is detected on first)."""
    s = scenario(scen, **overrides)
    c = make_controller(controller, s)
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng)
    c.reset()
    out: list[str] = []
    while len(out) < n:
        cmd = c.step(as_received(res.sample))
        if cmd.stage != "rest":
            out.append(str(cmd.stage))
        res = plant.step(res.state, cmd.command, rng)
    return out


SLOW = {"impact.mass": 2.5, "impact.velocity": 3.0}
"""The slow, light corner of the grid: the deceleration reaches the KOC level 0.6 ms after the impact."""


def test_slow_corner_opens_at_the_first_step_like_the_mass_known_controller() -> None:
    """Closed, the valve would pass the KOC level before the lag catches up: the mass-known controller
    opens at once, and so does the mass-blind one, on its light-side decision mass from one sample."""
    known = _stages("realistic", "assumed_kinematics", 3, **SLOW)
    blind = _stages("realistic_unknown_mass", "assumed_kinematics", 3, **SLOW)
    assert known[0] == "lead" and blind[0] == "lead", (known, blind)


@pytest.mark.parametrize(("controller", "overrides"), [
    ("assumed_kinematics", SLOW),
    ("two_stage", SLOW),
    ("constant_valve", SLOW),
    # a damping force reads as a far lighter mass at first: the early lead must be withdrawn in time
    ("assumed_kinematics", {"impact.mass": 7.5, "impact.velocity": 6.0, "disturbance.damping": 40.0}),
])
def test_mass_blind_realistic_corners_hold_the_limit(controller: str, overrides: dict) -> None:
    from absorber_ros.sim import simulate

    m = simulate(scenario("realistic_unknown_mass", **overrides), controller).metrics
    assert m["feasible"] and not m["bottomed"] and m["optimality_ratio"] <= 1.06, m["optimality_ratio"]


@pytest.mark.parametrize("scen", ["default", "elastic", "viscous"])
def test_mass_blind_ideal_rig_within_one_percent(scen: str) -> None:
    """Ideal sensors and valve: the fit stops at the end of the rise (on the viscous plateau the force
    still creeps up, by 0.6 N per step, which must not count as excitation)."""
    from absorber_ros.sim import simulate

    m = simulate(scenario(scen, **{"controller.mass": "unknown"}), "constant_valve").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= 1.01, m["optimality_ratio"]
