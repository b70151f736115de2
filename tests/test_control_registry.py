"""The registry is the one list of strategies: a strategy registered from another module is picked up
by the CLI, `compare` and the node processes (ABSORBER_CONTROLLERS); tunables are parameters."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import scenario

from absorber_ros import cli
from absorber_ros.control import STAGES, Stage, controller_names, make_controller, register, unregister
from absorber_ros.control.base import ControllerConfig
from absorber_ros.errors import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(HERE), env.get("PYTHONPATH", "")])
    env.update(extra)
    return env


def test_strategy_from_a_test_module_is_selectable_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    import strategy_plugin  # noqa: F401  (registers test_bang_bang)

    try:
        assert "test_bang_bang" in controller_names() and "test_bang_bang" in controller_names("variant")
        c = make_controller("test_bang_bang", scenario("default"))
        assert c.name == "test_bang_bang"
        assert cli.main(["sim", "--controller", "test_bang_bang", "--json"]) == 0
        m = json.loads(capsys.readouterr().out)
        assert m["controller"] == "test_bang_bang" and 1.0 < m["optimality_ratio"] < 1.5
        assert cli.main(["compare", "--controllers", "assumed_kinematics,test_bang_bang", "--json"]) == 0
        assert "test_bang_bang" in capsys.readouterr().out
    finally:
        unregister("test_bang_bang")
        sys.modules.pop("strategy_plugin", None)
    assert "test_bang_bang" not in controller_names()


@pytest.mark.parametrize("scen", ["default", "realistic"])
def test_a_plain_python_strategy_runs_without_kernel_work(scen: str) -> None:
    """A user's strategy with its own `correct` in Python (no kernel correction) runs on the general path: its
    correction is called every moving step, no one-call step or span stands in for it, `warm_up` has nothing of
    its own to build; and a subclass of a kernel strategy that overrides `correct` gets the same treatment."""
    import strategy_plugin  # noqa: F401  (registers test_bang_bang)

    from absorber_ros.control import kernel as kmod
    from absorber_ros.control.strategies import AssumedKinematics
    from absorber_ros.sim import simulate

    class Halved(AssumedKinematics):
        """The kernel's GIDP plan, every opening halved: a Python `correct` on top of a kernel strategy."""

        def correct(self, x, a_opt):  # type: ignore[no-untyped-def]
            prof, stage, a_pred = super().correct(x, a_opt)
            return tuple(0.5 * a for a in prof), stage, a_pred

    try:
        s = scenario(scen)
        assert "test_bang_bang" not in kmod.warm_strategies().values()
        for ctrl in (make_controller("test_bang_bang", s), Halved(ControllerConfig.from_scenario(s))):
            calls = [0]
            inner = ctrl.correct

            def counted(x, a_opt, inner=inner, calls=calls):  # type: ignore[no-untyped-def]
                calls[0] += 1
                return inner(x, a_opt)

            ctrl.correct = counted  # type: ignore[method-assign]
            assert not ctrl.kernel_work()
            res = simulate(s, ctrl)
            moving = int(((res.trace["ctrl_stage"] >= 0) & (res.trace.t_rel >= 0.0)).sum())
            assert ctrl._fast is False and calls[0] > 100 and calls[0] >= 0.5 * moving
            assert 1.0 < res.metrics["optimality_ratio"] < 3.0
    finally:
        unregister("test_bang_bang")
        sys.modules.pop("strategy_plugin", None)


def test_strategy_module_named_in_the_environment_reaches_a_new_process() -> None:
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--controller", "test_bang_bang", "--json"],
                       env=_env(ABSORBER_CONTROLLERS="strategy_plugin"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["controller"] == "test_bang_bang"


def test_broken_strategy_module_is_a_clear_error_not_a_traceback() -> None:
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "sim", "--controller", "test_bang_bang"],
                       env=_env(ABSORBER_CONTROLLERS="no_such_module_here"), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "ABSORBER_CONTROLLERS" in r.stderr and "no_such_module_here" in r.stderr


def test_register_rejects_bad_names_and_tags() -> None:
    with pytest.raises(ValueError, match="name"):
        register("two words", lambda cfg: None)  # type: ignore[arg-type,return-value]
    with pytest.raises(ValueError, match="tags"):
        register("fine", lambda cfg: None, tags=("favourite",))  # type: ignore[arg-type,return-value]
    assert "fine" not in controller_names()


def test_registry_tags_group_the_strategies() -> None:
    assert controller_names("paper") == ("two_stage", "constant_valve", "constant_valve_alt", "assumed_kinematics")
    assert set(controller_names("baseline")) == {"passive", "aia"}
    assert set(controller_names()) >= set(controller_names("paper")) | set(controller_names("variant"))


def test_unknown_strategy_is_named() -> None:
    with pytest.raises(ScenarioError, match="controller.strategy"):
        make_controller("nope", scenario("default"))


def test_stage_is_a_str_enum_and_indexes_as_before() -> None:
    assert STAGES.index("gidp") == STAGES.index(Stage.GIDP) == 5 and STAGES[:3] == ("rest", "closed", "sdp")
    assert STAGES[-1] == "lead" and isinstance(Stage.LEAD, str)


def test_tunables_are_scenario_parameters() -> None:
    c = make_controller("assumed_kinematics", scenario("default", **{"controller.tuning.horizon": 2.0}))
    assert c.horizon == 2.0  # type: ignore[attr-defined]
    with pytest.raises(ScenarioError, match="controller.tuning.horizon"):
        scenario("default", **{"controller.tuning.horizon": 0.0})
    with pytest.raises(ScenarioError, match="controller.tuning.observer_gain"):
        scenario("default", **{"controller.tuning.observer_gain": 1.5})


def test_controller_actuator_defaults_to_the_rigs_field_by_field() -> None:
    s = scenario("realistic", **{"controller.actuator.time_constant": 6e-4})
    a = s.nominal_actuator
    assert (a.model, a.time_constant, a.dead_time) == ("lag", 6e-4, 2e-4)
    assert scenario("realistic").nominal_actuator == scenario("realistic").valve.actuator
    with pytest.raises(ScenarioError, match="controller.actuator.model"):
        scenario("default", **{"controller.actuator.model": "pneumatic"})
    with pytest.raises(ScenarioError, match="controller.actuator.dead_time"):
        scenario("default", **{"controller.actuator.dead_time": -1e-4})


@pytest.mark.parametrize("mod", ["base", "blocks", "actuator", "estimation", "registry", "strategies"])
def test_control_modules_import_alone_in_a_fresh_process(mod: str) -> None:
    """No import cycle papered over by a lazy import: each module imports first, on its own."""
    r = subprocess.run([sys.executable, "-c", f"import absorber_ros.control.{mod}"], env=_env(), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
