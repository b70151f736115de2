"""The campaign path's shortcuts give the numbers of the long way: oracle cache, tuning verdicts, force laws."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from absorber_ros import oracle, tuning
from absorber_ros.campaign import load_campaign
from absorber_ros.campaign.spec import scenario_for
from absorber_ros.physics import FullModel, Plant
from absorber_ros.physics.model import X_V
from absorber_ros.scenario_file import load_scenario

VERDICT_CASES = [
    ("default", {}),
    ("elastic", {"impact.mass": 6.5, "impact.velocity": 3.2, "control.step": 2.5e-4}),
    ("viscous", {"impact.mass": 2.75, "impact.velocity": 5.8, "control.step": 2.5e-4}),
    ("default", {"valve.actuator.model": "rate", "control.step": 2.5e-4}),
    ("default", {"heat.coefficient": 100.0, "control.step": 2.5e-4}),
]


@pytest.mark.parametrize(("name", "overrides"), VERDICT_CASES)
def test_one_call_verdict_equals_the_closed_loop_verdict(name: str, overrides: dict) -> None:
    """Admissible areas (stops within d, never touches an end stop) from one kernel call and from the
    closed loop agree, on both sides of the tuned area and far from it."""
    s = tuning._ideal(load_scenario(name, overrides))
    assert tuning.fast_path(s)
    area = tuning._bisect(s, 1e-9, fast=True)[0]
    plant = Plant(s)
    buf = np.empty((int(np.ceil(s.control.duration_max / s.control.step)), 4))
    areas = [0.3 * area, area, area + 2e-9, 1.3 * area, s.valve.area_max]
    verdicts = [tuning._admissible(plant, a, buf) for a in areas]
    assert verdicts == [tuning._peak(s, a)[1] for a in areas]
    assert verdicts[1] and not verdicts[2]


@pytest.mark.parametrize("overrides", [{"valve.actuator.dead_time": 2e-4},
                                       {"impact.pulses": [{"time": 0.004, "duration": 0.002, "force": 300.0}]},
                                       {"disturbance.custom": "tests.forces:constant_150N"}])
def test_time_varying_scenarios_take_the_closed_loop(overrides: dict) -> None:
    s = load_scenario("default", {**overrides, "control.step": 5e-4})
    assert not tuning.fast_path(tuning._ideal(s))
    if "disturbance.custom" not in overrides:  # (the Python kernel: slow, and the same branch)
        assert tuning.tuned_area(s) == tuning._bisect(tuning._ideal(s), 1e-9, fast=False)[0]


def test_tuned_area_is_cached_across_seeds_and_sensors() -> None:
    a = load_scenario("noisy", {"control.seed": 3, "control.step": 5e-4})
    b = load_scenario("default", {"control.seed": 8, "control.step": 5e-4})
    assert tuning.tuned_area(a) == tuning.tuned_area(b) == tuning.tune_passive(a).area
    other = load_scenario("default", {"impact.mass": 4.0, "control.step": 5e-4})
    assert tuning.tuned_area(other) != tuning.tuned_area(b)


def test_oracle_cache_is_per_truth() -> None:
    s = load_scenario("default", {"impact.mass": 4.2})
    first = oracle.feasible_optimum(s)
    assert oracle.feasible_optimum(load_scenario("noisy", {"impact.mass": 4.2, "control.seed": 9})) is first
    assert oracle.feasible_optimum(load_scenario("default", {"impact.mass": 4.2, "passive.area": 5e-6})) is first
    other = oracle.feasible_optimum(load_scenario("elastic", {"impact.mass": 4.2}))
    assert other is not first and other.plateau_deceleration != first.plateau_deceleration
    assert oracle._solve(s) == first


def test_each_model_uses_its_own_force_law() -> None:
    """The force law is passed to the kernel, not installed in it: interleaved models keep theirs."""
    with_law = FullModel(load_scenario("default", {"disturbance.custom": "tests.forces:constant_150N"}))
    without = FullModel(load_scenario("default"))
    assert with_law.K is not without.K or with_law.custom is not None
    x = with_law.initial_state()
    x[X_V] = 5.0
    for _ in range(2):
        assert with_law.forces(0.001, x, 5e-6, 5.0, False).F_dist == 150.0
        assert without.forces(0.001, x, 5e-6, 5.0, False).F_dist == 0.0
    py = FullModel(load_scenario("default"), force_law=lambda t, u, v: -2.0 * v)
    assert py.dist_force(0.0, 0.0, 3.0) == -6.0 and with_law.dist_force(0.0, 0.0, 3.0) == 150.0


@pytest.mark.parametrize(("name", "overrides"),
                         [*VERDICT_CASES[:3], ("default", {"impact.mass": 2.5, "impact.velocity": 3.0})])
def test_guided_tuning_ends_on_the_area_of_the_real_search(name: str, overrides: dict) -> None:
    """The search guided by the unrefined kernel gives the area and verdict count of bisection on the
    real arithmetic alone."""
    s = tuning._ideal(load_scenario(name, overrides))
    plant = Plant(s)
    buf = np.empty((int(np.ceil(s.control.duration_max / s.control.step)), 4))
    area, n, _ = tuning._search(lambda a: tuning._admissible(plant, a, buf), s.valve.area_min, s.valve.area_max, 1e-9)
    assert tuning._bisect(s, 1e-9, fast=True) == (area, n)


def test_guided_tuning_falls_back_when_the_rough_bracket_is_wrong(monkeypatch: pytest.MonkeyPatch) -> None:
    """A rough search that ends in the wrong place is caught by its two real verdicts."""
    s = tuning._ideal(load_scenario("default", {"control.step": 2.5e-4}))
    real = tuning._admissible
    calls = {"real": 0}

    def admissible(plant: Plant, area: float, buf: np.ndarray) -> bool:
        calls["real"] += 1
        return real(plant, area, buf)

    monkeypatch.setattr(tuning, "_rough", lambda plant, area, buf, P: (area <= 3e-6, 1e-6 * (area - 3e-6)))
    monkeypatch.setattr(tuning, "_admissible", admissible)
    guided = tuning._bisect(s, 1e-9, fast=True)
    monkeypatch.setattr(tuning, "_admissible", real)
    plant = Plant(s)
    buf = np.empty((int(np.ceil(s.control.duration_max / s.control.step)), 4))
    area, n, _ = tuning._search(lambda a: tuning._admissible(plant, a, buf), s.valve.area_min, s.valve.area_max, 1e-9)
    assert guided == (area, n) and area > 5e-6
    assert calls["real"] > 2


ROOT = Path(__file__).resolve().parent.parent
GRID = json.loads((ROOT / "tests" / "golden" / "robustness_tuned_areas.json").read_text())
GRID_SAMPLE = 24
"""Every 24th of the 1008 points here (42); all of them were compared when the file was written."""


@pytest.mark.parametrize("row", GRID["rows"][::GRID_SAMPLE], ids=lambda r: "m{}-v{}-k{}-c{}".format(*r[:4]))
def test_tuning_on_the_robustness_grid_ends_where_it_did(row: list[float]) -> None:
    """Area and verdict count of passive tuning at robustness-grid points, as computed at 171abf8."""
    base = load_campaign(ROOT / "campaigns" / "robustness.yaml").base_data
    s = scenario_for(base, dict(zip(GRID["columns"][:4], row[:4], strict=True)))
    assert list(tuning._bisect(tuning._ideal(s), 1e-9, fast=True)) == row[4:]


MARGINS = {"none": lambda d: math.nan, "linear": lambda d: d, "curved": lambda d: math.copysign(abs(d) ** 0.5, d)}
"""Synthetic rough margins of an area `d` past the rough boundary: none (the guide bisects), smooth ones."""


@pytest.mark.parametrize("margin", sorted(MARGINS))
@pytest.mark.parametrize("offset", [-40, -3, -2, -1, 0, 1, 2, 3, 40, math.inf, -math.inf])
@pytest.mark.parametrize("boundary", [0.37, 0.0004, 0.9999, 1.5, -0.1])
def test_the_real_search_gallops_past_a_rough_bracket_that_is_off(monkeypatch: pytest.MonkeyPatch, offset: float,
                                                                  boundary: float, margin: str) -> None:
    """Synthetic verdicts (a real boundary, a rough one `offset` cells away, over [0, 2e-5]): the guided
    search ends on the real search's area and count, with two real verdicts when the rough bracket is
    right, at most three when it is a cell off, and about 2 log2 |offset| beyond (a rough search that is wrong
    everywhere costs up to twice the real search's verdicts, but still ends on its area)."""
    s = tuning._ideal(load_scenario("default", {"control.step": 2.5e-4}))
    lo, hi = s.valve.area_min, s.valve.area_max
    cell = (hi - lo) / 2**15
    edge = lo + boundary * (hi - lo)
    real_calls: list[float] = []

    def rough(plant: object, area: float, buf: np.ndarray, P: np.ndarray) -> tuple[bool, float]:
        d = area - (edge + offset * cell)
        return d <= 0.0, MARGINS[margin](d)

    def admissible(plant: object, area: float, buf: np.ndarray) -> bool:
        real_calls.append(area)
        return area <= edge

    monkeypatch.setattr(tuning, "_rough", rough)
    monkeypatch.setattr(tuning, "_admissible", admissible)
    guided = tuning._bisect(s, 1e-9, fast=True)
    real = tuning._search(lambda a: a <= edge, lo, hi, 1e-9)
    assert guided == real[:2]
    assert len(set(real_calls)) == len(real_calls)
    if math.isinf(offset):
        return
    if offset == 0 or not 0.0 < boundary < 1.0:
        assert len(real_calls) <= 2
    elif abs(offset) == 1:
        assert len(real_calls) == (2 if offset > 0 else 3)
    else:
        assert len(real_calls) <= 3 + 2 * math.log2(abs(offset))


@pytest.mark.parametrize("boundary", [0.37, 0.0004, 0.9999, 0.5, 1.5, -0.1])
@pytest.mark.parametrize("margin", sorted(MARGINS))
def test_the_guide_ends_where_bisection_does(margin: str, boundary: float) -> None:
    """On monotone rough verdicts the guide ends on bisection's bracket: with bisection's verdicts when there
    is no margin (or no boundary inside), in at most 6 when the margin is linear, and in fewer than
    bisection's 16 when it is curved (once an admissible area has a margin)."""
    lo, hi, tol = 0.0, 2e-5, 1e-9
    edge = lo + boundary * (hi - lo)
    areas: list[float] = []

    def rough(area: float) -> tuple[bool, float]:
        areas.append(area)
        return area <= edge, MARGINS[margin](area - edge)

    bisected: list[float] = []
    a, _, b = tuning._search(lambda area: bisected.append(area) or area <= edge, lo, hi, tol)
    assert tuning._guide(rough, lo, hi, tol) == (a, b)
    assert len(set(areas)) == len(areas)
    if margin == "none" or not 0.0 < boundary < 1.0:
        assert areas == bisected
    elif boundary < 0.25:  # (bisection until an area is admissible: lo has no margin)
        assert len(areas) <= len(bisected)
    else:
        assert len(areas) <= (6 if margin == "linear" else 15)
