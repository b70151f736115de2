"""In-process nodes, each test with its own rclpy Context: parameters, descriptors, fallbacks."""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
rclpy = pytest.importorskip("rclpy")

from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from absorber_ros.control import ControllerConfig, StepCommand, register  # noqa: E402
from absorber_ros.physics.plant import ValveCommand  # noqa: E402
from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from absorber_ros.ros.schema import PLANT_PARAMS, param_specs  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _controller(ctx: Context, **params: object):
    from controller_node.node import ControllerNode

    return ControllerNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def test_generated_parameters_have_descriptors_ranges_and_scenario_defaults(context: Context) -> None:
    from plant_node.node import PlantNode

    node = PlantNode(context=context, parameter_overrides=[Parameter("scenario", value="elastic")])
    try:
        s = load_scenario("elastic")
        specs = param_specs(s)
        declared = set(node._parameters)  # noqa: SLF001 - the declared names, as ros2 param list shows them
        assert {sp.name for sp in specs} | {sp.name for sp in PLANT_PARAMS} <= declared
        assert node.get_parameter("disturbance.stiffness").value == s.disturbance.stiffness
        d = node.describe_parameter("impact.mass")
        assert d.type == Parameter.Type.DOUBLE.value and "kg" in d.description
        assert d.floating_point_range[0].from_value == 0.0 and d.floating_point_range[0].to_value == 1e4
        assert node.describe_parameter("control.substeps").integer_range[0].to_value == 10000
        assert node.describe_parameter("scenario").read_only
        assert math.isnan(node.get_parameter("rig.end_stop").value)  # optional: NaN = not set
        assert node.get_parameter("controller.mass").value == ""  # a number or `unknown` as text; '' = not set
        for sp in specs:  # float defaults are float literals, so the ROS type is double
            if sp.kind is float:
                assert node.describe_parameter(sp.name).type == Parameter.Type.DOUBLE.value, sp.name
    finally:
        node.destroy_node()


def test_bad_parameter_values_are_refused_with_a_reason_and_the_old_value_stays(context: Context) -> None:
    node = _controller(context)
    try:
        for name, bad, word in (("strategy", "no_such_strategy", "strategy"),
                                ("impact.mass", -1.0, "impact.mass"),
                                ("passive.area", 0.5, "passive.area"),
                                ("valve.actuator.model", "magic", "valve.actuator.model")):
            old = node.get_parameter(name).value
            r = node.set_parameters([Parameter(name, value=bad)])[0]
            assert not r.successful and word in r.reason, (name, r.reason)
            assert node.get_parameter(name).value == old
        r = node.set_parameters([Parameter("passive.area", value=5e-6)])[0]
        assert r.successful and node.cfg.passive_area == 5e-6
    finally:
        node.destroy_node()


class _Boom:
    name = "boom"

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg

    def reset(self) -> None:
        pass

    def step(self, sample):  # noqa: ANN001
        if sample.step == 1:
            raise RuntimeError("estimator diverged")
        if sample.step == 2:
            return StepCommand(ValveCommand((1e-6, 2e-6, 3e-6), sample.step), "idp")
        return StepCommand(ValveCommand.constant(self.cfg.area_max, sample.step), "open")


def test_controller_that_raises_falls_back_to_the_safe_area(context: Context) -> None:
    register("boom", _Boom)
    node = _controller(context, strategy="boom", **{"controller.safe_area": 4e-6})
    sent, diags = [], []
    node.pub_cmd.publish = lambda m: sent.append((m.header.stamp.nanosec, [p.positions[0] for p in m.points],  # type: ignore[method-assign]
                                                  [p.time_from_start.nanosec for p in m.points]))
    node.pub_diag.publish = lambda m: diags.extend(m.status)  # type: ignore[method-assign]
    try:
        s = load_scenario("default")
        rest = (s.rig.p01, s.rig.p02, s.rig.T01, s.rig.T02, 0.0, 0.0)
        for step in range(4):
            for i, v in enumerate(rest):
                node.asm.add(step * 100_000, i, v, "cafe0001-1", step)  # what the subscription callbacks call
        assert [c[1] for c in sent] == [[20e-6], [4e-6], [1e-6, 2e-6, 3e-6], [20e-6]]
        assert sent[2][2] == [0, 50_000, 100_000]  # points spaced over dt
        warn = [d for d in diags if d.level == b"\x01"]
        assert warn and "estimator diverged" in warn[0].message
        assert node.faults == 1
    finally:
        node.destroy_node()
        from absorber_ros.control import unregister

        unregister("boom")


def test_collector_is_held_in_the_loop_and_runs_when_idle() -> None:
    import gc

    from absorber_ros.ros import fastwait

    assert gc.isenabled()
    with fastwait.held_collector():
        assert not gc.isenabled()
        junk = [[] for _ in range(2 * fastwait.IDLE_COLLECT_PENDING)]  # margin: the young count also drops on frees
        for a in junk:
            a.append(a)  # cycles: only the collector frees them
        del junk, a
        assert gc.get_count()[0] >= fastwait.IDLE_COLLECT_PENDING
        fastwait.collect_when_idle()
        assert gc.get_count()[0] < fastwait.IDLE_COLLECT_PENDING
    assert gc.isenabled()


def test_a_strategy_change_mid_run_waits_for_the_next_run(context: Context) -> None:
    """msgs_doc: a `strategy` set during an impact is accepted and applies at the plant's next run (sample 0
    of a new run id), never in flight. (rclpy returns a successful result without its reason; the node logs it.)"""
    import time as _time

    node = _controller(context, strategy="assumed_kinematics")
    sent: list[str] = []
    node.pub_cmd.publish = lambda m: sent.append(m.header.frame_id)  # type: ignore[method-assign]
    try:
        s = load_scenario("default")
        rest = (s.rig.p01, s.rig.p02, s.rig.T01, s.rig.T02, 0.0, 0.0)
        tag1 = "cafe0001-1-1000"

        def sample(step: int, tag: str) -> None:
            for i, v in enumerate(rest):
                node.asm.add(step * 100_000, i, v, tag, _time.perf_counter_ns())

        sample(0, tag1)
        sample(1, tag1)
        assert node.set_parameters([Parameter("strategy", value="passive")])[0].successful
        assert node.controller.name == "assumed_kinematics"  # the run in flight keeps its controller
        sample(2, tag1)
        assert node.controller.name == "assumed_kinematics"
        sample(0, "cafe0001-2-2000")  # the same plant's next run
        assert node.controller.name == "passive" and node.run_tag == "cafe0001-2-2000"
        assert sent == [f"{tag1}/valve"] * 3 + ["cafe0001-2-2000/valve"]  # every answer in its run
    finally:
        node.destroy_node()


def test_plant_parameters_set_mid_run_apply_at_the_next_start(context: Context) -> None:
    from plant_node.node import PlantNode

    node = PlantNode(context=context, parameter_overrides=[Parameter("timing", value="lockstep")])
    try:
        node._begin()  # noqa: SLF001 - a run is on (nothing subscribes: the samples go nowhere)
        res = node.set_parameters([Parameter("real_time_factor", value=0.5), Parameter("impact.mass", value=4.0)])
        assert all(r.successful for r in res)
        assert node.cfg.session.real_time_factor == 1.0 and node.s.impact.mass == 5.0  # not in flight
        node.session.abort("test over")
        node._begin()  # noqa: SLF001 - what start_impact leads to
        assert node.cfg.session.real_time_factor == 0.5 and node.s.impact.mass == 4.0
    finally:
        node.destroy_node()


@pytest.mark.parametrize(("module", "name", "params"), [
    ("controller_node.node.ControllerNode", "controller_node", {"strategy": "no_such_strategy"}),
    ("plant_node.node.PlantNode", "plant_node", {"scenario": "no_such_scenario"}),
    ("plant_node.node.PlantNode", "plant_node", {"impact.mass": -1.0}),
])
def test_a_node_that_refuses_its_parameters_is_gone_before_the_error_leaves_it(
        context: Context, module: str, name: str, params: dict) -> None:
    """The refusal (exit 2 in a process) destroys the partly built node at once, also while the error is held
    (here by `ei`; a handler or a log record holds its traceback, and with it the node): its ROS entities do
    not wait for the last reference to go, or for the cyclic collector, to be torn down then, maybe after the
    context's shutdown or inside another rcl call."""
    import gc
    import importlib

    from rclpy.node import Node

    from absorber_ros.errors import AbsorberError

    mod, _, cls = module.rpartition(".")
    make = getattr(importlib.import_module(mod), cls)
    gc.disable()  # only the refusal's own cleanup may remove it
    try:
        with pytest.raises(AbsorberError) as ei:
            make(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        assert f"`{next(iter(params))}`" in str(ei.value)
        probe = Node("probe", context=context)
        try:
            assert (name, "/absorber") not in probe.get_node_names_and_namespaces()
        finally:
            probe.destroy_node()
    finally:
        gc.enable()
