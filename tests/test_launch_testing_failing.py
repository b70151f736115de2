"""launch_testing: a node that dies mid-run under the real launch file. The controller is killed (SIGKILL) while
the impact runs; the launch stops the rest, the plant writes the run as aborted (exit 1) and the run folder holds a
summary with ``complete: false``. (`ros2 launch` then exits 1 with the reason: tests/test_launch.py.)
"""

from __future__ import annotations

import json
import os
import re
import signal
import unittest
from pathlib import Path

import pytest
from ros2_tools import require_current_install, scratch_dir, use_domain_here

INSTALLED = require_current_install()  # skips this module (naming ../shared/ros2-tools) without the tools

import launch_testing  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402

from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from launch import LaunchDescription  # noqa: E402

pytestmark = pytest.mark.ros


@pytest.mark.launch_test
def generate_test_description() -> tuple[LaunchDescription, dict]:
    use_domain_here(next_domain_id())
    out = scratch_dir("absorber-launch-fail-") / "run"
    include = IncludeLaunchDescription(PythonLaunchDescriptionSource(str(INSTALLED)), launch_arguments={
        "out_dir": str(out), "timing": "realtime", "real_time_factor": "0.01"}.items())
    return LaunchDescription([include, launch_testing.actions.ReadyToTest()]), {"out": out}


class TestKillTheController(unittest.TestCase):
    def test_kill_it_mid_run(self, proc_output: launch_testing.ActiveIoHandler,
                             proc_info: launch_testing.ActiveProcInfoHandler) -> None:
        proc_output.assertWaitFor(re.compile(r"run \S+ started"), timeout=240)
        (ctrl,) = [p for p in proc_info.processes() if "controller_node" in p.process_details["name"]]
        os.kill(ctrl.process_details["pid"], signal.SIGKILL)
        # the plant aborts and exits; the launch file then stops the recorder and ends the launch itself. Waiting
        # here for the plant's exit (or the recorder's) raced that end on a loaded machine ("Processes under test
        # stopped before tests completed"): the abort's own line comes before the exit, and every exit code is
        # checked after the shutdown
        proc_output.assertWaitFor(re.compile(r"run aborted after \d+ steps"), process="plant_node", timeout=60)


@launch_testing.post_shutdown_test()
class TestAfter(unittest.TestCase):
    def test_exit_codes(self, proc_info: launch_testing.ProcInfoHandler) -> None:
        codes = {n.rsplit("-", 1)[0]: proc_info[n].returncode for n in proc_info.process_names()}
        self.assertEqual(codes, {"controller_node": -signal.SIGKILL, "plant_node": 1, "recorder": 0})

    def test_the_run_is_recorded_as_incomplete(self, out: Path) -> None:
        s = json.loads((out / "summary.json").read_text())
        self.assertFalse(s["complete"])
        self.assertTrue(s["aborted"])
        self.assertTrue((out / "run.mcap").exists())
