"""`absorber compare`: every strategy and baseline on one scenario, a metrics table and figures."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from ..errors import AbsorberError
from .common import add_scenario_args, json_clean, scenario_from_args


class CompareError(AbsorberError):
    """Bad `compare` arguments."""


DEFAULT_SET = ("two_stage", "constant_valve", "constant_valve_alt", "assumed_kinematics", "aia", "passive")
COLUMNS = (
    ("optimality_ratio", "ratio", 1.0, "{:.4f}"),
    ("peak_deceleration", "peak m/s²", 1.0, "{:.1f}"),
    ("stop_displacement", "stop mm", 1e3, "{:.3f}"),
    ("bottomed", "bottomed", None, "{}"),
    ("energy_absorbed_fraction", "energy %", 100.0, "{:.2f}"),
    ("tracking_rms", "track rms", 1.0, "{:.2f}"),
    ("plateau_flatness", "flatness", 1.0, "{:.3f}"),
    ("valve_switches", "switches", None, "{}"),
    ("rebound_velocity", "rebound m/s", 1.0, "{:.3f}"),
)


def _cell(m: dict[str, Any], key: str, scale: float | None, fmt: str) -> str:
    v = m.get(key)
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return fmt.format(v * scale if scale is not None else v)


def cmd_compare(args: argparse.Namespace) -> int:
    from ..control import controller_names
    from ..oracle import feasible_optimum
    from ..paths import check_output_dir
    from ..sim import simulate

    if args.out:
        check_output_dir(args.out, "--out")
    s = scenario_from_args(args)
    names = tuple(n.strip() for n in args.controllers.split(",")) if args.controllers else DEFAULT_SET
    known = controller_names()
    for n in names:
        if n not in known:
            raise CompareError(f"`--controllers`: {n!r} is not one of {', '.join(known)}")
    oracle = feasible_optimum(s)
    runs = {}
    for n in names:
        r = simulate(s, n)
        r.info.update(mass=s.impact.mass, stroke=s.rig.stroke)
        runs[n] = r
    figures = []
    if args.out:
        from ..analysis.compare_figures import compare_figures

        title = s.name + (f" ({', '.join(args.overrides)})" if args.overrides else "")
        figures = [str(p) for p in compare_figures(runs, oracle, args.out, title=title)]
    if args.json:
        out = {"scenario": s.name, "feasible": oracle.feasible, "feasibility_note": oracle.note,
               "feasible_optimum_deceleration": oracle.plateau_deceleration,
               "runs": {n: r.metrics for n, r in runs.items()}, "figures": figures}
        print(json.dumps(json_clean(out), indent=2))
        return 0
    print(f"scenario {s.name}: feasible optimum {oracle.plateau_deceleration:.2f} m/s²"
          + ("" if oracle.feasible else f"   NOT REACHABLE: {oracle.note}"))
    head = ["controller"] + [c[1] for c in COLUMNS] + ["step µs (med/p99)"]
    rows = []
    for n, r in runs.items():
        cs = r.metrics["controller_step_us"]
        rows.append([n] + [_cell(r.metrics, k, sc, f) for k, _, sc, f in COLUMNS]
                    + [f"{cs['median']:.0f}/{cs['p99']:.0f}" if cs["median"] is not None else "—"])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    for row in (head, *rows):
        print("  ".join(str(x).rjust(w) if i else str(x).ljust(w) for i, (x, w) in enumerate(zip(row, widths, strict=True))))
    for f in figures:
        print(f"wrote {f}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="run every strategy and baseline on a scenario; table and figures")
    add_scenario_args(p)
    p.add_argument("--out", metavar="DIR", help="write the comparison figures (PNG) into DIR")
    p.add_argument("--controllers", metavar="A,B,...", help=f"comma-separated (default: {','.join(DEFAULT_SET)})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_compare)
