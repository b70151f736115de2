"""The `absorber` command line: `sim`, `tune-passive`, and the commands in `absorber_ros.commands`."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import pkgutil
import sys
from collections.abc import Sequence
from typing import Any

from . import __version__
from .errors import AbsorberError
from .metrics import json_clean
from .params import Scenario, load_scenario, parse_overrides


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="default", help="scenario name (default, elastic, ...) or YAML path")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario value, e.g. impact.mass=4.0 (repeatable)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario, parse_overrides(args.overrides))


def print_summary(m: dict[str, Any], as_json: bool) -> None:
    """One JSON object on stdout, or a readable table."""
    if as_json:
        print(json.dumps(json_clean(m), indent=2, sort_keys=False))
        return
    def f(key: str, scale: float = 1.0, fmt: str = "{:.2f}", unit: str = "") -> str:
        v = m.get(key)
        return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else fmt.format(v * scale) + unit
    lines = [
        f"scenario {m.get('scenario')}   controller {m.get('controller')}   seed {m.get('seed')}",
        f"  peak deceleration      {f('peak_deceleration', unit=' m/s²')}  ({f('peak_deceleration_g', unit=' g')})",
        f"  feasible optimum       {f('feasible_optimum_deceleration', unit=' m/s²')}"
        + ("" if m.get("feasible", True) else "   NOT REACHABLE: " + str(m.get("feasibility_note"))),
        f"  optimality ratio       {f('optimality_ratio', fmt='{:.4f}')}",
        f"  max displacement       {f('max_displacement', 1e3, unit=' mm')}   stroke used {f('stroke_used', 100, unit=' %')}",
        f"  stop                   t = {f('stop_time', 1e3, unit=' ms')}   u = {f('stop_displacement', 1e3, unit=' mm')}",
        f"  bottomed               {m.get('bottomed')}",
        f"  energy absorbed        {f('energy_absorbed_fraction', 100, fmt='{:.3f}', unit=' %')}",
        f"  tracking rms           {f('tracking_rms', unit=' m/s²')}   plateau flatness {f('plateau_flatness', fmt='{:.4f}')}",
        f"  valve total variation  {f('valve_total_variation', 1e6, unit=' mm²')}   switches {m.get('valve_switches')}",
        f"  rebound velocity       {f('rebound_velocity', fmt='{:.4f}', unit=' m/s')}",
    ]
    cs = m.get("controller_step_us") or {}
    if cs.get("median") is not None:
        lines.append(f"  controller step        median {cs['median']:.1f} µs   p99 {cs['p99']:.1f} µs   max {cs['max']:.1f} µs")
    for key, label in (("missed_deadlines", "missed deadlines"),):
        if key in m:
            lines.append(f"  {label:<22} {m[key]}")
    if isinstance(m.get("latency_us"), dict) and m["latency_us"].get("median") is not None:
        lines.append(f"  sensor->command        median {m['latency_us']['median']:.0f} µs   p99 {m['latency_us']['p99']:.0f} µs")
        period = m.get("period_us")
        if period is not None:
            lines.append(f"  realtime period        {period:.0f} µs wall (control.step / real_time_factor)")
            if m["latency_us"]["median"] > period:
                lines.append("  note: the period is shorter than the loop's latency, so most steps miss; "
                             "lower --real-time-factor or raise control.step")
    print("\n".join(lines))


def cmd_sim(args: argparse.Namespace) -> int:
    from .commands.paths import check_output_file
    from .sim import simulate

    trace = check_output_file(args.trace, "--trace") if args.trace else None
    s = scenario_from_args(args)
    res = simulate(s, args.controller or s.controller.strategy)
    if trace is not None:
        trace.parent.mkdir(parents=True, exist_ok=True)
        res.trace.write_csv(trace)
    print_summary(res.metrics, args.json)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .tuning import tune_passive

    s = scenario_from_args(args)
    r = tune_passive(s)
    out = {"scenario": s.name, "passive_area": r.area, "peak_deceleration": r.peak_deceleration,
           "optimality_ratio": r.optimality_ratio, "evaluations": r.evaluations}
    if args.json:
        print(json.dumps(json_clean(out), indent=2))
    else:
        print(f"best passive area for {s.name}: {r.area * 1e6:.4f} mm²  peak {r.peak_deceleration:.2f} m/s²  "
              f"ratio {r.optimality_ratio:.4f}  ({r.evaluations} runs)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .control import controller_names

    p = argparse.ArgumentParser(prog="absorber", description="Pneumatic shock-absorber rig with IPC control")
    p.add_argument("--version", action="version", version=f"absorber_ros {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ps = sub.add_parser("sim", help="run one impact in-process and print the summary")
    add_scenario_args(ps)
    ps.add_argument("--controller", default=None, choices=controller_names(),
                    help="control law (default: the scenario's controller.strategy, assumed_kinematics)")
    ps.add_argument("--json", action="store_true", help="print one JSON object")
    ps.add_argument("--trace", metavar="FILE.csv", help="write the time series as CSV")
    ps.set_defaults(func=cmd_sim)
    pt = sub.add_parser("tune-passive", help="find the best constant valve area for a scenario")
    add_scenario_args(pt)
    pt.add_argument("--json", action="store_true")
    pt.set_defaults(func=cmd_tune)
    from . import commands

    for mod in pkgutil.iter_modules(commands.__path__):
        register = getattr(importlib.import_module(f"{commands.__name__}.{mod.name}"), "register", None)
        if register is not None:
            register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except AbsorberError as exc:
        print(f"absorber {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
