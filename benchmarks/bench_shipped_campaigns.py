"""The shipped campaigns (`campaigns/*.yaml`) run as a user runs them, and what they show, as a file.

    python benchmarks/bench_shipped_campaigns.py [--only NAME ...] [--workers N] [--update-results]

Each campaign is `absorber sweep SPEC --out DIR` (`run_campaign`, then `write_report`); the result file keeps,
per campaign, the run count, the wall time, and per strategy the report's own feasible-only statistics
(`campaign.report.strategy_summary`: runs, errors, bottomed, infeasible; median, p95 and largest ratio over the
runs whose optimum is reachable), how many of those runs exceed 1.01 / 1.03 / 1.05 / 1.1, and the report's
median ratio map as `figures/campaign_NAME_ratio.png`. The README's and the guide's campaign figures are
rendered from this file (`benchmarks/render.py`), never typed. Writes shipped_campaigns.{json,md}.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import COMMAND, machine, out_dir, write_results  # noqa: E402

from absorber_ros.campaign import load_campaign, run_campaign  # noqa: E402
from absorber_ros.campaign.report import strategy_summary, write_report  # noqa: E402

THRESHOLDS = (1.01, 1.03, 1.05, 1.1)
CAMPAIGNS = ("realistic", "actuator", "noise_montecarlo", "robustness")
"""In order of cost: 80, 216, 4 500 and 10 080 runs."""


def above(table: Any, strategy: str) -> dict[str, int]:
    """Per threshold, the strategy's runs with a reachable optimum whose ratio exceeds it."""
    rows = [(r, f) for s, r, f in zip(table.column("strategy").to_pylist(), table.column("optimality_ratio").to_pylist(),
                                      table.column("feasible").to_pylist(), strict=True) if s == strategy]
    return {f"{t:g}": sum(1 for r, f in rows if f is not False and r is not None and r > t) for t in THRESHOLDS}


def run_one(name: str, workers: int, tmp: Path, figures: Path) -> dict[str, Any]:
    spec = load_campaign(ROOT / "campaigns" / f"{name}.yaml")
    out = tmp / name
    t0 = time.perf_counter()
    table = run_campaign(spec, out, workers=workers, quiet=True)
    wall = time.perf_counter() - t0
    written = write_report(out)
    strategies = list(dict.fromkeys(table.column("strategy").to_pylist()))
    summary = strategy_summary(table, strategies)
    for row in summary:
        row["above"] = above(table, row["strategy"])
    fig = written["figures"].get("optimality_ratio (median)")
    figure = None
    if fig is not None:
        figures.mkdir(parents=True, exist_ok=True)
        figure = figures / f"campaign_{name}_ratio.png"
        shutil.copyfile(fig, figure)
    return {"spec": f"campaigns/{name}.yaml", "command": f"absorber sweep campaigns/{name}.yaml --out runs/{name}",
            "runs": table.num_rows, "workers": workers, "wall_s": wall, "date": machine()["date"],
            "errors": sum(1 for e in table.column("error").to_pylist() if e), "strategies": summary,
            "figure": str(figure.relative_to(ROOT)) if figure else None}


def markdown(data: dict[str, Any]) -> str:
    lines = ["# The shipped campaigns", "", f"`{COMMAND}`."
             " Ratios over the runs whose feasible optimum is reachable; infeasible runs counted apart.", ""]
    for name, c in data["campaigns"].items():
        lines += [f"## {name} (`{c['command']}`: {c['runs']} runs, {c['wall_s']:.0f} s on {c['workers']} workers, "
                  f"{c['errors']} errors, {c['date']})", "",
                  "| strategy | runs | infeasible | bottomed | median | p95 | max | > 1.01 | > 1.03 | > 1.1 |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for r in c["strategies"]:
            def f(k: str, r: dict[str, Any] = r) -> str:
                v = r[f"optimality_ratio.{k}"]
                return "–" if v is None else f"{v:.4f}"
            lines.append(f"| {r['strategy']} | {r['runs']} | {r['infeasible']} | {r['bottomed']} | {f('median')} | "
                         f"{f('p95')} | {f('max')} | {r['above']['1.01']} | {r['above']['1.03']} | "
                         f"{r['above']['1.1']} |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=CAMPAIGNS, metavar="NAME", help=f"of {', '.join(CAMPAIGNS)}")
    ap.add_argument("--workers", type=int, default=2, help="local pool size (default 2)")
    a = ap.parse_args()
    names = a.only or list(CAMPAIGNS)
    prev: dict[str, Any] = {}
    import json

    old = out_dir() / "shipped_campaigns.json"
    if a.only and old.is_file():  # a partial run keeps the other campaigns' results
        prev = json.loads(old.read_text()).get("campaigns", {})
    with tempfile.TemporaryDirectory(prefix="bench_campaigns_") as t:
        for n in names:
            print(f"--- {n}", flush=True)
            prev[n] = run_one(n, a.workers, Path(t), out_dir() / "figures")
    data = {"campaigns": {n: prev[n] for n in CAMPAIGNS if n in prev}}
    write_results("shipped_campaigns", data, markdown(data))


if __name__ == "__main__":
    main()
