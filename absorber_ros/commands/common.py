"""What every `absorber` command shares: the scenario flags and the summary printout (no command here)."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ..errors import ScenarioError
from ..params import SCENARIO_KEYS, Scenario
from ..scenario_file import load_scenario, parse_overrides
from ..summary import RunSummary, json_clean, text_summary


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="scenario name (`absorber scenarios` lists them) or YAML path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. impact.mass=4.0 (repeatable)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """`--scenario` with its `--set`s; a campaign spec given as the scenario is named as one."""
    return load_cli_scenario(args.scenario, args.overrides)


def load_cli_scenario(name_or_path: str, overrides: list[str]) -> Scenario:
    """`load_scenario` for a command's `--scenario`: an unknown top-level key that only a campaign spec has (a
    spec passed where a scenario goes) says so and how to run it."""
    try:
        return load_scenario(name_or_path, parse_overrides(overrides))
    except ScenarioError as exc:
        from ..campaign.spec import SPEC_KEYS

        if exc.key in SPEC_KEYS and exc.key not in SCENARIO_KEYS:
            raise ScenarioError(exc.key, f"{exc.message}; {name_or_path} looks like a campaign spec: run it with "
                                         f"`absorber sweep {name_or_path} --out DIR`") from exc
        raise


def print_summary(m: RunSummary | dict[str, Any], as_json: bool) -> None:
    """One JSON object on stdout, or the readable table (`summary.text_summary`)."""
    summary = m if isinstance(m, RunSummary) else RunSummary.from_dict(m)
    if as_json:
        print(json.dumps(json_clean(summary.to_dict()), indent=2, sort_keys=False))
        return
    print(text_summary(summary))


__all__ = ["add_scenario_args", "json_clean", "load_cli_scenario", "print_summary", "scenario_from_args"]
