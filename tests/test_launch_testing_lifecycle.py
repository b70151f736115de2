"""launch_testing: plant_node and controller_node as launch_ros `LifecycleNode`s, driven through their lifecycle
services (what `ros2 lifecycle set` calls): configure, activate, the refusals at the wrong time (activate while
active, deactivate and cleanup mid-run, start_impact while inactive), deactivate, cleanup, a second configure and
run, shutdown.
"""

from __future__ import annotations

import re
import unittest
from pathlib import Path
from typing import Any

import pytest
from ros2_tools import require_current_install, scratch_dir, use_domain_here

require_current_install()  # skips this module (naming ../shared/ros2-tools) without the tools

import launch_testing  # noqa: E402
import launch_testing.asserts  # noqa: E402
from launch_ros.actions import LifecycleNode  # noqa: E402

from absorber_ros.launcher import params_file  # noqa: E402
from absorber_ros.ros.graph import Probe, next_domain_id  # noqa: E402
from launch import LaunchDescription  # noqa: E402

pytestmark = pytest.mark.ros
NS = "/absorber"
SLOW = {"timing": "realtime", "real_time_factor": 0.004}
"""About 10 wall seconds per run (25 ms per step): time for transitions mid-run, which a realtime plant serves
between two steps when the next is due at least 1 ms ahead (msgs_doc/protocol.md)."""


@pytest.mark.launch_test
def generate_test_description() -> tuple[LaunchDescription, dict]:
    domain = next_domain_id()
    use_domain_here(domain)
    out = scratch_dir("absorber-lifecycle-test-")
    common = {"autostart": False}
    # files of our own in the scratch folder: launch_ros writes dict parameters to /tmp/launch_params_* and leaves them
    folder = scratch_dir("absorber-lifecycle-params-")
    ctrl_params = params_file(folder, "controller_node", {**common, "use_sim_time": True}, NS)
    plant_params = params_file(folder, "plant_node", {**common, **SLOW, "out_dir": str(out)}, NS)
    ctrl = LifecycleNode(package="absorber_ros", executable="controller_node", name="controller_node",
                         namespace=NS, output="screen", parameters=[str(ctrl_params)])
    plant = LifecycleNode(package="absorber_ros", executable="plant_node", name="plant_node", namespace=NS,
                          output="screen", parameters=[str(plant_params)])
    return (LaunchDescription([ctrl, plant, launch_testing.actions.ReadyToTest()]),
            {"domain": domain, "out": out, "plant": plant, "ctrl": ctrl})


class Rig:
    """Service calls to the two nodes from a probe node of the test's own."""

    def __init__(self, probe: Probe) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState
        from std_srvs.srv import Trigger

        self.probe = probe
        n = probe.node
        self.change = {k: n.create_client(ChangeState, f"{NS}/{k}/change_state") for k in ("plant_node",
                                                                                            "controller_node")}
        self.get = {k: n.create_client(GetState, f"{NS}/{k}/get_state") for k in ("plant_node", "controller_node")}
        self.start = n.create_client(Trigger, f"{NS}/start_impact")
        for c in (*self.change.values(), *self.get.values(), self.start):
            assert c.wait_for_service(timeout_sec=60.0), c.srv_name

    def call(self, client: Any, req: Any, timeout: float = 120.0) -> Any:
        fut = client.call_async(req)
        assert self.probe.spin_until(fut.done, timeout), f"no answer from {client.srv_name}"
        return fut.result()

    def set(self, node: str, label: str) -> bool:
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        return bool(self.call(self.change[node], ChangeState.Request(transition=Transition(label=label))).success)

    def state(self, node: str) -> str:
        from lifecycle_msgs.srv import GetState

        return str(self.call(self.get[node], GetState.Request()).current_state.label)

    def start_impact(self) -> Any:
        from std_srvs.srv import Trigger

        return self.call(self.start, Trigger.Request())


class TestLifecycle(unittest.TestCase):
    def test_transitions(self, proc_output: launch_testing.ActiveIoHandler,
                         proc_info: launch_testing.ActiveProcInfoHandler, domain: int, out: Path) -> None:
        from rosgraph_msgs.msg import Clock

        with Probe(domain) as probe:
            rig = Rig(probe)
            self.assertEqual((rig.state("plant_node"), rig.state("controller_node")), ("unconfigured", "unconfigured"))
            r = rig.start_impact()
            self.assertFalse(r.success)
            self.assertIn("plant_node is unconfigured", r.message)

            self.assertTrue(rig.set("controller_node", "configure"))
            self.assertTrue(rig.set("controller_node", "activate"))
            self.assertTrue(rig.set("plant_node", "configure"))
            self.assertEqual(rig.state("plant_node"), "inactive")
            r = rig.start_impact()  # an inactive plant refuses, with the way out
            self.assertFalse(r.success)
            self.assertIn("inactive: start_impact needs it active", r.message)
            clocks: list[Any] = []
            probe.node.create_subscription(Clock, "/clock", clocks.append, 10)
            probe.spin_until(lambda: False, 1.0)
            self.assertEqual(clocks, [], "an inactive plant published")

            self.assertTrue(rig.set("plant_node", "activate"))
            self.assertEqual(rig.state("plant_node"), "active")
            self.assertFalse(rig.set("plant_node", "activate"))  # wrong time: refused with a reason, node alive
            proc_output.assertWaitFor("transition activate refused: the node is active", timeout=10)

            self.assertTrue(rig.start_impact().success)
            proc_output.assertWaitFor(re.compile(r"run \S+ started"), timeout=60)
            self.assertFalse(rig.set("plant_node", "deactivate"))  # mid-run: refused, the run goes on
            proc_output.assertWaitFor(re.compile(r"deactivate refused: run \S+ is on"), timeout=10)
            self.assertFalse(rig.set("plant_node", "cleanup"))
            proc_output.assertWaitFor("transition cleanup refused: the node is active", timeout=10)
            self.assertFalse(rig.set("controller_node", "deactivate"))
            proc_output.assertWaitFor("deactivate refused: run", timeout=10)
            self.assertEqual(rig.state("plant_node"), "active")
            proc_output.assertWaitFor(re.compile(r"run complete: \d+ steps"), timeout=120)
            self.assertTrue(clocks, "the active plant published no /clock")

            self.assertTrue(rig.set("plant_node", "deactivate"))
            self.assertFalse(rig.start_impact().success)
            self.assertTrue(rig.set("plant_node", "cleanup"))
            self.assertEqual(rig.state("plant_node"), "unconfigured")
            # configured again (a new session, the scenario parameters kept): another complete run
            (out / "summary.json").unlink()
            self.assertTrue(rig.set("plant_node", "configure"))
            self.assertTrue(rig.set("plant_node", "activate"))
            self.assertTrue(rig.start_impact().success)
            self.assertTrue(probe.spin_until(lambda: (out / "summary.json").exists(), 120))
            self.assertTrue(rig.set("plant_node", "shutdown"))
            self.assertTrue(rig.set("controller_node", "shutdown"))
        for name in ("plant_node", "controller_node"):  # shutdown ends the process
            proc_info.assertWaitForShutdown(process=name, timeout=30)


@launch_testing.post_shutdown_test()
class TestAfter(unittest.TestCase):
    def test_shutdown_ends_both_processes_cleanly(self, proc_info: launch_testing.ProcInfoHandler) -> None:
        launch_testing.asserts.assertExitCodes(proc_info)

    def test_the_second_run_is_complete(self, out: Path) -> None:
        import json

        self.assertTrue(json.loads((out / "summary.json").read_text())["complete"])
