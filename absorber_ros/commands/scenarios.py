"""`absorber scenarios`: the shipped scenarios, one line each (name and its `description:`), or as JSON."""

from __future__ import annotations

import argparse
import json
from typing import Any


def shipped() -> list[dict[str, str]]:
    """Every scenario in the shipped `scenarios/` folder: its name (what `--scenario` takes), description, file."""
    from ..scenario_file import load_scenario, scenario_dir

    return [{"name": p.stem, "description": load_scenario(p.stem).description or "", "file": str(p)}
            for p in sorted(scenario_dir().glob("*.yaml"))]


def cmd_scenarios(args: argparse.Namespace) -> int:
    rows = shipped()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max((len(r["name"]) for r in rows), default=0)
    for r in rows:
        print(f"{r['name'].ljust(width)}  {r['description']}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "scenarios", help="list the shipped scenarios, one line each",
        description="The scenarios `--scenario NAME` takes (a YAML path works too; `base: NAME` in a file of your "
                    "own inherits one).")
    p.add_argument("--json", action="store_true", help="print a JSON list of {name, description, file}")
    p.set_defaults(func=cmd_scenarios)
