"""`absorber record --out RUN.mcap [--scenario NAME --controller NAME] [--topics ...]`: the standalone recorder.

For runs started by other means (your own launch file, real nodes): records the contract topics
(raw CDR) into one rosbag2-compatible MCAP until Ctrl-C / SIGTERM (or `--idle-exit`). The scenario
and controller given here go into the ``absorber_run`` record so that `absorber analyze` can
reconstruct the run; `--metadata-json` overrides them with a launcher-written file.
Same as ``python -m absorber_ros.ros.recorder``, plus the scenario options.
"""

from __future__ import annotations

import argparse
import importlib
import json
import tempfile
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    from ..cli import add_scenario_args

    p = sub.add_parser("record", help="record the absorber topics into one MCAP (standalone recorder)")
    add_scenario_args(p)
    p.add_argument("--controller", default="unknown", help="the controller the recorded run uses (metadata)")
    add_recorder_arguments(p)
    p.set_defaults(func=cmd_record)


def cmd_record(args: argparse.Namespace) -> int:
    from ..cli import scenario_from_args
    from ..recording import run_metadata

    recorder = importlib.import_module("absorber_ros.ros.recorder")
    with tempfile.TemporaryDirectory() as d:
        if not args.metadata_json:
            meta = run_metadata(scenario_from_args(args), args.controller, started_by="absorber record")
            args.metadata_json = str(Path(d) / "run.json")
            Path(args.metadata_json).write_text(json.dumps(meta))
        recorder.run(args)
    return 0


def add_recorder_arguments(p: argparse.ArgumentParser) -> None:
    """The recorder's options (shared by `absorber record` and `python -m absorber_ros.ros.recorder`)."""
    p.add_argument("--out", required=True, metavar="FILE.mcap", help="the MCAP file to write (overwritten)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="record only these contract topics (default: all)")
    p.add_argument("--metadata-json", metavar="FILE",
                   help="JSON object stored at start in the `absorber_run` record (scenario, controller, seed, ...)")
    p.add_argument("--result-json", metavar="FILE",
                   help="JSON object read at shutdown (if it exists) and stored in `absorber_result` (live summary)")
    p.add_argument("--counts-json", metavar="FILE", help="write the recorded counts per topic here at exit")
    p.add_argument("--ready-file", metavar="FILE", help="touch this file once every subscription exists")
    p.add_argument("--idle-exit", type=float, metavar="S", help="stop S seconds after the last message")
    p.add_argument("--max-duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--chunk-size", type=int, default=64 * 1024, help="uncompressed chunk size, bytes (default 65536)")
    p.add_argument("--flush-interval", type=float, default=0.5,
                   help="close a chunk at least every S seconds of wall time (default 0.5; SIGKILL loses at most this)")
