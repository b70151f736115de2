"""The NMPC reference strategy (extra [nmpc]): same closed loop, estimator included."""

from __future__ import annotations

import pytest
from conftest import scenario

pytest.importorskip("casadi")

from absorber_ros.control import controller_names, make_controller  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402


def test_nmpc_is_registered_as_the_reference() -> None:
    assert controller_names("reference") == ("nmpc",)


def test_nmpc_solves_warm_started_within_the_valve_bounds() -> None:
    s = scenario("realistic")
    c = make_controller("nmpc", s)
    import numpy as np

    from absorber_ros.physics import Plant
    from absorber_ros.topics import as_received

    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng)
    c.reset()
    iters = []
    for _ in range(plant.impact_step + 120):
        out = c.step(as_received(res.sample))
        assert out.fault == ""
        assert all(s.valve.area_min <= a <= s.valve.area_max for a in out.command.profile)
        if out.stage not in ("rest", "closed", "stopped"):
            iters.append(c.iterations)  # type: ignore[attr-defined]
        res = plant.step(res.state, out.command, rng)
    assert iters and c.solver_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")  # type: ignore[attr-defined]


@pytest.mark.slow
@pytest.mark.parametrize(("scen", "limit"), [("default", 1.01), ("realistic", 1.05)])
def test_nmpc_closed_loop(scen: str, limit: float) -> None:
    m = simulate(scenario(scen), "nmpc").metrics
    assert not m["bottomed"] and m["optimality_ratio"] <= limit
