"""Numbers checked by what the model can compute, and integers of any length (issue 27, principle 3)."""

from __future__ import annotations

import pytest
from faults_support import cli

from absorber_ros.errors import ScenarioError
from absorber_ros.params import min_mass
from absorber_ros.scenario_file import load_scenario, parse_overrides

BIG = "1" * 5000
"""An integer longer than Python's int/str conversion limit (4300 digits)."""


@pytest.mark.parametrize("argv", [
    ("sim",), ("tune-passive",), ("compare", "--controllers", "passive"),
])
def test_tiny_mass_is_refused_with_the_smallest_that_works(capsys, argv):
    rc, out, err = cli(capsys, *argv, "--set", "impact.mass=1e-300")
    assert rc == 2, err
    assert "Traceback" not in err and "`impact.mass`" in err
    floor = min_mass(load_scenario("default"))
    assert f"{floor:.3g}" in err and "control.substeps" in err
    assert not out


def test_the_smallest_mass_runs_and_just_below_is_refused():
    s = load_scenario("default")
    floor = min_mass(s)
    assert 1e-6 < floor < 1e-2  # the closed gas spring of Table 2 at h = 50 µs, not an arbitrary constant
    from absorber_ros.oracle import feasible_optimum
    from absorber_ros.sim import simulate

    t = load_scenario("default", {"impact.mass": floor * 1.0001})
    assert simulate(t, "passive").metrics["peak_deceleration"] is not None
    assert feasible_optimum(t).plateau_deceleration > 0
    with pytest.raises(ScenarioError, match="impact.mass"):
        load_scenario("default", {"impact.mass": floor * 0.99})
    # more sub-steps resolve a lighter object: the message's advice works
    assert min_mass(load_scenario("default", {"control.substeps": 20})) < floor / 50


def test_tiny_controller_mass_is_refused_too():
    with pytest.raises(ScenarioError, match="controller.mass"):
        load_scenario("default", {"controller.mass": 1e-300})


def test_run_refuses_a_tiny_mass_before_anything_is_written(capsys, tmp_path):
    out = tmp_path / "run"
    rc, _, err = cli(capsys, "run", "--set", "impact.mass=1e-300", "--out", str(out))
    assert rc == 2 and "`impact.mass`" in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("value", [BIG, "-" + BIG, "1" * 400, "1" * 400 + ".0"])
def test_integers_of_any_length_are_refused_clearly(capsys, value):
    rc, out, err = cli(capsys, "sim", "--set", f"impact.mass={value}")
    assert rc == 2, err
    assert "Traceback" not in err and "`impact.mass`" in err
    assert "out of range" in err or "digits" in err or "not a finite number" in err


@pytest.mark.parametrize("key", ["control.seed", "control.substeps", "sensors.pressure.bits"])
def test_long_integers_for_integer_keys(key):
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("default", parse_overrides([f"{key}={BIG}"]))
    with pytest.raises(ScenarioError, match=key.replace(".", r"\.")):
        load_scenario("default", parse_overrides([f"{key}={'9' * 400}"]))


def test_long_integer_in_a_scenario_file(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text(f"impact: {{mass: {BIG}}}\n")
    with pytest.raises(ScenarioError, match="impact.mass"):
        load_scenario(str(f))


def test_ros_parameter_path_uses_the_same_check():
    """`ros2 param set ... impact.mass 1e-300` reaches the scenario through `overrides_from_values` and
    `load_scenario`, the same check as `--set` (the descriptor's range alone would accept it)."""
    from absorber_ros.ros.schema import overrides_from_values, param_specs

    s = load_scenario("default")
    specs = param_specs(s)
    vals = {sp.name: sp.default for sp in specs}
    vals["impact.mass"] = 1e-300
    with pytest.raises(ScenarioError, match=r"`impact\.mass`: 1e-300 kg is lighter than"):
        load_scenario("default", overrides_from_values(specs, vals))
