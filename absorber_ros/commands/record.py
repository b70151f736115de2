"""`absorber record --out RUN.mcap [--scenario NAME --controller NAME] [--topics ...]`: the standalone recorder.

For runs started by other means (your own launch file, real nodes): records the contract topics
(raw CDR) into one rosbag2-compatible MCAP until Ctrl-C / SIGTERM (or `--idle-exit`). The scenario
and controller given here go into the ``absorber_run`` record so that `absorber analyze` can
reconstruct the run; `--metadata-json` overrides them with a launcher-written file.
Same as ``ros2 run absorber_ros recorder`` (`absorber_ros.ros.recorder`), plus the scenario options;
the options live in `absorber_ros.recording.options` (ROS-free), which both import.
"""

from __future__ import annotations

import argparse
import importlib
import json
import tempfile
from pathlib import Path
from typing import Any

from ..recording.options import add_recorder_arguments, check_numbers, recorder_topics


def register(sub: Any) -> None:
    from .common import add_scenario_args

    p = sub.add_parser("record", help="record the absorber topics into one MCAP (standalone recorder)")
    add_scenario_args(p)
    p.add_argument("--controller", default="unknown", help="the controller the recorded run uses (metadata)")
    add_recorder_arguments(p)
    p.set_defaults(func=cmd_record)


def cmd_record(args: argparse.Namespace) -> int:
    from ..errors import ScenarioError
    from ..provenance import run_metadata
    from ..ros.names import RosNameError, check_namespace
    from .common import scenario_from_args

    check_numbers(args)
    try:
        check_namespace(args.namespace)  # rclpy's validator (`ros.names`), as `absorber run` checks it
    except RosNameError as exc:
        raise ScenarioError("--namespace", str(exc)) from None
    recorder_topics(args.namespace, args.topics)  # bad options: exit 2 before the scenario is loaded
    recorder = importlib.import_module("absorber_ros.ros.recorder")
    with tempfile.TemporaryDirectory() as d:
        if not args.metadata_json:
            meta = run_metadata(scenario_from_args(args), args.controller, started_by="absorber record",
                                namespace=check_namespace(args.namespace))
            args.metadata_json = str(Path(d) / "run.json")
            Path(args.metadata_json).write_text(json.dumps(meta))
        recorder.run(args)
    return 0

