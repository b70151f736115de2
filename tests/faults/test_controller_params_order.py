"""Issue 27, row 2: a long-lived controller_node's parameters follow the last word (in-process node)."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.context import Context  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from absorber_ros.ros.graph import next_domain_id  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.fixture
def node():
    from controller_node.node import ControllerNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    n = ControllerNode(context=ctx, parameter_overrides=[Parameter("strategy", value="constant_valve")])
    yield n
    n.destroy_node()
    rclpy.try_shutdown(context=ctx)


def _mid_run(n, on: bool) -> None:
    """What the assembler shows during an impact (bound to a run, a message in the last second) or after."""
    n.asm.tag = "cafe0001-1-1" if on else n.asm.tag
    n.asm.last_seen = time.perf_counter_ns() if on else 0


def test_a_deferred_scenario_change_never_overrides_a_later_strategy(node):
    """During a run `impact.mass` is set (deferred); after it `strategy` := two_stage ("controller rebuilt:
    two_stage"). The next run used to be rebuilt from the deferred snapshot: constant_valve, silently. Now
    it runs what the parameters say at its start: two_stage with the new mass, as `ros2 param get` tells."""
    _mid_run(node, True)
    r = node.set_parameters([Parameter("impact.mass", value=4.0)])[0]
    assert r.successful
    _mid_run(node, False)
    assert node.set_parameters([Parameter("strategy", value="two_stage")])[0].successful
    assert node.controller.name == "two_stage"
    node._on_new_run("cafe0001-2-2")  # sample 0 of the plant's next run
    assert node.controller.name == "two_stage" == node.get_parameter("strategy").value
    assert node.s.impact.mass == 4.0 == node.get_parameter("impact.mass").value


def test_changes_during_a_run_apply_in_the_order_received(node):
    """Two changes during one run (strategy, then mass, then strategy back): the next run has the last of each."""
    _mid_run(node, True)
    for p in (Parameter("strategy", value="two_stage"), Parameter("impact.mass", value=4.5),
              Parameter("strategy", value="passive")):
        assert node.set_parameters([p])[0].successful
    assert node.controller.name == "constant_valve"  # never rebuilt in flight
    _mid_run(node, False)
    node._on_new_run("cafe0001-2-2")
    assert node.controller.name == "passive" and node.s.impact.mass == 4.5
