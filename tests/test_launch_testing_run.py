"""launch_testing with the real launch file: one lockstep run equal to the in-process run, every process exit 0.

Run by launch_testing's pytest plugin (``@pytest.mark.launch_test``), as `colcon test` would run a ROS package's
launch tests.
"""

from __future__ import annotations

import json
import unittest
from pathlib import Path

import pytest
from ros2_tools import require_current_install, scratch_dir, use_domain_here

INSTALLED = require_current_install()  # skips this module (naming ../shared/ros2-tools) without the tools

import launch_testing  # noqa: E402
import launch_testing.asserts  # noqa: E402
from conftest import assert_equals_in_process  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402

from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from launch import LaunchDescription  # noqa: E402

pytestmark = pytest.mark.ros
TIMING_KEYS = {"controller_step_us", "version"}


@pytest.mark.launch_test
def generate_test_description() -> tuple[LaunchDescription, dict]:
    use_domain_here(next_domain_id())
    out = scratch_dir("absorber-launch-test-") / "run"
    include = IncludeLaunchDescription(PythonLaunchDescriptionSource(str(INSTALLED)),
                                       launch_arguments={"out_dir": str(out), "scenario": "default",
                                                         "strategy": "assumed_kinematics"}.items())
    return LaunchDescription([include, launch_testing.actions.ReadyToTest()]), {"out": out}


class TestTheRun(unittest.TestCase):
    def test_the_plant_completes_its_run_and_the_launch_ends(self, proc_output: launch_testing.ActiveIoHandler,
                                                            proc_info: launch_testing.ActiveProcInfoHandler) -> None:
        proc_output.assertWaitFor("run complete: ", timeout=240)
        # The plant's exit is the run's normal end: the launch file then stops the others and ends the launch
        # itself. Waiting here for those too would race that end ("Launch stopped before the active tests
        # finished"); their exit codes are checked after the shutdown below.
        proc_info.assertWaitForShutdown(process="plant_node", timeout=60)


@launch_testing.post_shutdown_test()
class TestAfterTheRun(unittest.TestCase):
    def test_every_process_exited_cleanly(self, proc_info: launch_testing.ProcInfoHandler) -> None:
        launch_testing.asserts.assertExitCodes(proc_info)
        self.assertEqual(sorted(n.rsplit("-", 1)[0] for n in proc_info.process_names()),
                         ["controller_node", "plant_node", "recorder"])

    def test_the_summary_equals_the_in_process_run(self, out: Path) -> None:
        s = json.loads((out / "summary.json").read_text())
        self.assertTrue(s["complete"])
        self.assertEqual((s["foreign_messages"], s["late_commands"]), (0, 0))
        assert_equals_in_process(s, "default", "assumed_kinematics", TIMING_KEYS)
        self.assertTrue((out / "run.mcap").stat().st_size > 0)
