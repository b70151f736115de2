"""`absorber compare`: the paper's strategies and the baselines (or the ones named) on one scenario, a metrics
table and figures."""

from __future__ import annotations

import argparse
import json

from ..errors import AbsorberError
from ..summary import label_of, shown
from .common import add_scenario_args, json_clean, scenario_from_args


class CompareError(AbsorberError):
    """Bad `compare` arguments."""


COLUMNS = ("optimality_ratio", "peak_deceleration", "stop_displacement", "bottomed", "energy_absorbed_fraction",
           "tracking_rms", "plateau_flatness", "valve_switches", "rebound_velocity")
"""The summary keys the table shows; labels, units and formats come from `absorber_ros.summary`."""


def default_set() -> tuple[str, ...]:
    """The paper's strategies and the baselines, from the registry."""
    from ..control import controller_names

    return controller_names("paper") + controller_names("baseline")


def _heading(key: str) -> str:
    label, unit = label_of(key)
    return f"{label} {unit}".strip()


def cmd_compare(args: argparse.Namespace) -> int:
    from ..control import controller_names
    from ..oracle import feasible_optimum
    from ..paths import check_output_dir
    from ..sim import simulate

    if args.out:
        check_output_dir(args.out, "--out")
    s = scenario_from_args(args)
    if args.controllers == "all":  # every registered strategy but the slow reference (nmpc: name it to have it)
        names = tuple(n for n in controller_names() if n not in controller_names("reference"))
    else:
        names = tuple(n.strip() for n in args.controllers.split(",")) if args.controllers else default_set()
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
        from ..paths import StagedOutputs

        title = s.name + (f" ({', '.join(args.overrides)})" if args.overrides else "")
        with StagedOutputs(args.out, owned=lambda n: False) as st:  # all four figures or none; other files stay
            staged = compare_figures(runs, oracle, st.dir, title=title)
        figures = [str(st.final(p)) for p in staged]
    if args.json:
        out = {"scenario": s.name, "feasible": oracle.feasible, "feasibility_note": oracle.note,
               "feasible_optimum_deceleration": oracle.plateau_deceleration,
               "runs": {n: r.metrics for n, r in runs.items()}, "figures": figures}
        print(json.dumps(json_clean(out), indent=2))
        return 0
    print(f"scenario {s.name}: feasible optimum {oracle.plateau_deceleration:.2f} m/s²"
          + ("" if oracle.feasible else f"   NOT REACHABLE: {oracle.note}"))
    head = ["controller"] + [_heading(k) for k in COLUMNS] + ["step µs (med/p99)"]
    rows = []
    for n, r in runs.items():
        cs = r.metrics["controller_step_us"]
        rows.append([n] + [shown(k, r.metrics.get(k)) for k in COLUMNS]
                    + [f"{cs['median']:.0f}/{cs['p99']:.0f}" if cs["median"] is not None else "—"])
    widths = [max(len(str(x)) for x in col) for col in zip(head, *rows, strict=True)]
    for row in (head, *rows):
        cells = (str(x).rjust(w) if i else str(x).ljust(w) for i, (x, w) in enumerate(zip(row, widths, strict=True)))
        print("  ".join(cells))
    for f in figures:
        print(f"wrote {f}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="run the paper's strategies and the baselines on a scenario; table and figures")
    add_scenario_args(p)
    p.add_argument("--out", metavar="DIR", help="write the comparison figures (PNG) into DIR")
    p.add_argument("--controllers", metavar="A,B,...",
                   help="comma-separated strategies, or `all` for every registered one but the nmpc reference "
                        f"(default: the paper's strategies and the baselines: {', '.join(default_set())})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_compare)
