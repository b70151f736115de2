"""What every `absorber` command shares: the scenario flags and the summary printout (no command here)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..params import Scenario, load_scenario, parse_overrides
from ..summary import RunSummary, json_clean, text_summary


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="scenario name (default, elastic, ...) or YAML path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. impact.mass=4.0 (repeatable)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, parse_overrides(args.overrides))


def print_summary(m: RunSummary | dict[str, Any], as_json: bool) -> None:
    """One JSON object on stdout, or the readable table (`summary.text_summary`)."""
    summary = m if isinstance(m, RunSummary) else RunSummary.from_dict(m)
    if as_json:
        print(json.dumps(json_clean(summary.to_dict()), indent=2, sort_keys=False))
        return
    print(text_summary(summary))


__all__ = ["add_scenario_args", "json_clean", "print_summary", "scenario_from_args"]
