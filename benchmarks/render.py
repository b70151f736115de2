"""Render the docs' measured figures from the committed results, so that no number in them is typed.

    python benchmarks/render.py           # rewrite every block in README.md and docs/**/*.md
    python benchmarks/render.py --check   # exit 1 naming each block that is out of date

A block is the text between ``<!-- render:NAME -->`` and ``<!-- render:end -->``; `BLOCKS` makes NAME from
`benchmarks/results/*.json` (written by the benchmarks with `--update-results`). Each row names its source file,
the command that wrote it and when. `tests/test_docs_numbers.py` fails when a block is out of date, names no
known source, or when a measured figure stands outside a block.
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOCS = (ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")))
BLOCK = re.compile(r"(<!-- render:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- render:end -->)", re.S)

SCRIPT = {"make": "bench_make.py", "live": "bench_live.py", "controllers": "bench_controllers.py",
          "plant": "bench_plant.py", "bench_ros": "bench_ros.py",
          "recording": "bench_recording.py", "memory": "bench_memory.py", "analyze": "bench_analyze.py",
          "campaign": "bench_campaign.py", "campaign_memory": "bench_campaign.py --memory-only",
          "shipped_campaigns": "bench_shipped_campaigns.py", "kernel_parts": "bench_kernel_parts.py",
          "interpreter": "bench_interpreter.py"}
"""The script behind each result file, for the files written before they recorded their own command."""


def load(name: str) -> dict[str, Any]:
    return json.loads((RESULTS / f"{name}.json").read_text())


def source(name: str, section: str | None = None) -> str:
    """``results/NAME.json`` with the command that wrote it (a section's own, where the file keeps one) and the
    day it ran."""
    d = load(name)
    cmd = d.get("command") or f"python benchmarks/{SCRIPT[name]}"
    date = (d.get("machine") or {}).get("date", "")
    if section and section in (d.get("commands") or {}):
        cmd, date = d["commands"][section]["command"], d["commands"][section]["date"]
    elif section and name == "controllers":
        cmd = f"python benchmarks/bench_controllers.py --{section.replace('_', '-')}"
    return f"`{name}.json`: `{cmd.replace('--update-results', '').strip()}`" + (f", {date[:10]}" if date else "")


def r4(x: float) -> str:
    return f"{x:.4f}"


def per_strategy(table: dict[str, Any], scenarios: tuple[str, ...], strategies: tuple[str, ...]) -> str:
    return "; ".join(f"{st} " + " / ".join(r4(table[sc][st]["optimality_ratio"]) for sc in scenarios)
                     for st in strategies if all(st in table[sc] for sc in scenarios))


IPC = ("two_stage", "constant_valve", "assumed_kinematics")


def worst(rows: list[dict[str, Any]], strategies: tuple[str, ...]) -> str:
    """The largest ratio per strategy over the rows whose optimum is reachable."""
    out = []
    for st in strategies:
        mine = [r["optimality_ratio"] for r in rows if r["controller"] == st and r.get("feasible") is not False]
        if mine:
            out.append(f"{st} {r4(max(mine))}")
    return "; ".join(out)


def above(rows: list[dict[str, Any]], limit: float) -> int:
    return sum(1 for r in rows if r.get("feasible") is not False and r["optimality_ratio"] > limit
               and r["controller"] in IPC)


def bench_rows() -> list[tuple[str, str, str, str]]:
    """(what, measured, target, source) of the benchmark table."""
    c = load("controllers")
    t = c["table"]
    rows = [
        ("feasible optimum, default / elastic / viscous",
         " / ".join(f"{t[s]['two_stage']['feasible_optimum_deceleration']:.2f}"
                    for s in ("default", "elastic", "viscous")) + " m/s²", "≈ 175.2 / 168.4 / 150.3 (paper)",
         source("controllers", "table")),
        ("optimality ratio, ideal sensors, default / elastic / viscous",
         per_strategy(t, ("default", "elastic", "viscous"), ("two_stage", "assumed_kinematics", "constant_valve")),
         "≤ 1.01 (two_stage, assumed_kinematics), ≤ 1.02", source("controllers", "table")),
        ("baselines, default / elastic / viscous",
         per_strategy(t, ("default", "elastic", "viscous"), ("passive", "aia")), "passive ≈ 2.0",
         source("controllers", "table")),
        ("`noisy` sensors, noisy / + k 2000 N/m / + c 40 N s/m",
         per_strategy(t, ("noisy", "noisy+elastic", "noisy+viscous"), IPC), "≤ 1.05", source("controllers", "table")),
        ("`realistic` (noisy, valve lag 0.5 ms, dead time 0.2 ms)",
         "; ".join(f"{st} {r4(t['realistic'][st]['optimality_ratio'])}" for st in (*IPC, "aia", "nmpc")
                   if st in t["realistic"]), "≤ 1.03 (two_stage, assumed_kinematics)", source("controllers", "table")),
    ]
    if "mismatch" in c:
        mm = c["mismatch"]
        rows.append(("`realistic`, controller's actuator model off (τ ± 20 %, θ ± 50 µs), worst of 6",
                     "; ".join(f"{st} {r4(max(case[st]['optimality_ratio'] for case in mm.values()))}" for st in IPC),
                     "≤ 1.05", source("controllers", "mismatch")))
    for key, label, target in (("grid", "robustness grid, ideal sensors, worst (runs > 1.03)", "≤ 1.03"),
                               ("noisy_grid", "robustness grid, `noisy` sensors, worst (runs > 1.03)", "≤ 1.05"),
                               ("unknown_mass_grid", "`realistic_unknown_mass` grid, worst (runs > 1.03)", "≤ 1.06")):
        if key in c:
            g = c[key]["rows"]
            rows.append((f"{label}, {len(g)} runs", f"{worst(g, IPC)} ({above(g, 1.03)}); bottomed "
                         f"{sum(1 for r in g if r['bottomed'] and r['controller'] in IPC)}", target,
                         source("controllers", key)))
    cp = c["compute"]
    rows.append(("controller compute per step, default impact, best run's median / p99",
                 "; ".join(f"{st} {cp[st]['best_run_median']:.1f} / {cp[st]['best_run_p99']:.1f} µs" for st in IPC)
                 + f"; assumed_kinematics on `realistic` {cp['assumed_kinematics (realistic)']['best_run_median']:.1f}"
                 f" / {cp['assumed_kinematics (realistic)']['best_run_p99']:.1f} µs",
                 "≤ 30 / 100 µs; ≤ 40 / 120 µs on `realistic`", source("controllers", "compute")))
    p = load("plant")
    rows.append(("default passive impact, open-loop kernel",
                 f"{p['open_loop_wall_s'] * 1e3:.2f} ms for {p['physical_span_s'] * 1e3:.1f} ms simulated, "
                 f"{p['open_loop_speedup_vs_solve_ivp']:.1f}× faster than solve_ivp, peak error "
                 f"{p['open_loop_peak_rel_error']:.1e}", "faster than real time, ≤ 1e-4", source("plant")))
    b = load("bench_ros")
    fast = next(x for x in b["lockstep"] if x["executor"] == "fast")
    rows.append(("lockstep over ROS 2, full topic set",
                 f"{fast['steps_per_wall_s_median']:.0f} steps/s (median of {fast['runs']} runs), latency median "
                 f"{fast['latency_us_median_of_runs']:.0f} µs, p99 {fast['latency_us_p99_of_runs']:.0f} µs",
                 "≥ 1000 steps/s", source("bench_ros")))
    rt = b["realtime_rtf_0.1"][0]
    rows.append(("realtime, 0.1 ms step at real_time_factor 0.1",
                 f"latency p99 {rt['latency_us_p99_median_of_runs']:.0f} µs, {rt['missed_share'] * 100:.2f} % missed "
                 f"(the bare rclpy ping-pong paced alike: "
                 f"{b['pingpong_paced_1ms']['over_1ms'] / b['pingpong_paced_1ms']['rounds'] * 100:.2f} %)",
                 "p99 ≤ 0.5 ms, ≤ 0.1 %: not met on this machine", source("bench_ros")))
    rows.append(("fastest real-time control rate with ≤ 0.1 % missed", f"{b['fastest_rate_rtf_1.0_hz']:.0f} Hz", "",
                 source("bench_ros")))
    rec = load("recording")
    th = rec["throughput"]
    rows.append(("recorder flat out against a publisher process",
                 f"{sum(th['lost'].values()) if th['lost'] else 0} of {th['published']} lost at "
                 f"{th['recorder_msgs_per_s'] / 1e3:.1f} k msgs/s", "0 lost", source("recording")))
    m = load("memory")
    rows.append(("memory over a 100 000-step run: plant_node / in-process `simulate` with `--trace`",
                 f"{m['ros']['growth_mb']:.1f} MB / {m['sim']['growth_mb']:.1f} MB growth", "≤ 50 MB",
                 source("memory")))
    a = load("analyze")
    rows.append(("`absorber analyze RUN.mcap --json`, a whole process",
                 f"{a['analyze_process_wall_s']['best']:.2f} s best, "
                 f"{a['analyze_process_wall_s']['median']:.2f} s median",
                 "≤ 1 s", source("analyze")))
    cm = load("campaign")
    rb = cm["robustness"]
    rows.append(("`campaigns/robustness.yaml` on 2 local workers",
                 f"{rb['runs']} runs in {rb['wall_s']:.0f} s ({rb['errors']} errors)", "≤ 60 s", source("campaign")))
    eff = cm["efficiency"]["walls_s"]
    rows.append(("campaign: 2 workers vs 1 (best of 3)", f"{min(eff['1']) / min(eff['2']):.2f}×", "≥ 1.7×",
                 source("campaign")))
    med = statistics.median(d / p - 1 for d, p in zip(eff["dask"], eff["pool"], strict=True))
    rows.append(("campaign: Dask LocalCluster vs the local pool (median of alternated pairs)", f"{med * 100:+.1f} %",
                 "≤ 10 %", source("campaign")))
    mem = load("campaign_memory")["memory"]
    rows.append((f"sweep parent's peak memory over {mem['runs']} runs", f"{mem['parent_peak_rss_mb']:.0f} MB",
                 "≤ 500 MB", source("campaign_memory")))
    return rows


def table(rows: list[tuple[str, ...]], head: tuple[str, ...]) -> str:
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def bench_table() -> str:
    return table(bench_rows(), ("what", "measured", "target", "source (`benchmarks/results/`, command, date)"))


def bench_short() -> str:
    """The README's few rows: accuracy, the ROS loop, a campaign's wall."""
    keep = ("optimality ratio, ideal sensors", "`noisy` sensors", "lockstep over ROS 2", "`campaigns/robustness.yaml`",
            "controller compute")
    return table([r for r in bench_rows() if r[0].startswith(keep)], ("what", "measured", "target", "source"))


def campaign_table(name: str) -> str:
    """One shipped campaign: per strategy, the report's feasible-only statistics (`bench_shipped_campaigns.py`)."""
    c = load("shipped_campaigns")["campaigns"][name]
    rows = []
    for r in c["strategies"]:
        def f(k: str, r: dict[str, Any] = r) -> str:
            v = r[f"optimality_ratio.{k}"]
            return "–" if v is None else r4(v)
        rows.append((r["strategy"], str(r["runs"]), str(r["infeasible"]), str(r["bottomed"]), f("median"), f("p95"),
                     f("max"), str(r["above"]["1.03"]), str(r["above"]["1.1"])))
    head = ("strategy", "runs", "infeasible", "bottomed", "median", "p95", "max", "> 1.03", "> 1.1")
    return (table(rows, head) + f"\n\n*`{c['command']}`: {c['runs']} runs, {c['errors']} errors; ratios over the runs "
            f"whose optimum is reachable ({source('shipped_campaigns')}, this campaign {c['date'][:10]}).*")


def scenario_table() -> str:
    """The shipped scenarios, from scenarios/*.yaml (each file's `description`)."""
    sys.path.insert(0, str(ROOT))
    from absorber_ros.scenario_file import load_scenario, scenario_dir

    rows = [(f"`{p.stem}`", load_scenario(p.stem).description or "") for p in sorted(scenario_dir().glob("*.yaml"))]
    return table(rows, ("scenario", "what it is (its `description:`)"))


def strategy_table() -> str:
    """The registered strategies, from the registry: name, tags, the class and its options, its docstring's line."""
    sys.path.insert(0, str(ROOT))
    from absorber_ros.control import controller_names
    from absorber_ros.control.registry import _REGISTRY, _TAGS

    rows = []
    for name in controller_names():
        f = _REGISTRY[name]
        cells = [c.cell_contents for c in (getattr(f, "__closure__", None) or ())]
        named = [getattr(f, "__globals__", {}).get(n) for n in getattr(getattr(f, "__code__", None), "co_names", ())]
        cls = next((c for c in [*cells, *named] if isinstance(c, type)), f if isinstance(f, type) else None)
        kw = next((c for c in cells if isinstance(c, dict)), {})
        what = (cls.__doc__ or "").strip().splitlines()[0] if cls is not None and cls.__doc__ else ""
        opts = ", ".join(f"{k}={v!r}" for k, v in kw.items())
        rows.append((f"`{name}`", ", ".join(_TAGS[name]), f"`{cls.__name__}`" + (f" ({opts})" if opts else "")
                     if cls is not None else "", what))
    return table(rows, ("strategy", "tag", "class", "what it does"))


def make_timing() -> str:
    """How long the README's two commands took (`bench_make.py`)."""
    d = load("make")
    first, again = d["demo"]
    setup = " (the first with `make setup`'s reinstall)" if first["reinstalled"] else " with `.venv` up to date"
    text = (f"*Measured* ({source('make')}): `make demo` took {first['wall_s']:.0f} s and {again['wall_s']:.0f} s "
            f"in two runs{setup}")
    if "test" in d:
        text += f"; `make test` {d['test']['wall_s'] / 60:.0f} min."
    else:
        text += ("; `make test` is not timed in this file yet (`python benchmarks/bench_make.py --with-test "
                 "--update-results` times it, the whole suite).")
    return text


def live_cost() -> str:
    """What watching costs (`bench_live.py`): lockstep identity, the wall ratio with / without, realtime misses."""
    d = load("live")
    ls, rt = d["lockstep"], d["realtime_0.1"]
    same = ls["identical_to_in_process"]
    ratios = ls["run_wall_ratio"]
    load_end = d.get("load_average_at_end") or [float("nan")]
    nice = d.get("client_nice", 0)
    who = "one subscribed client" + (f" (a process at niceness {nice}: a viewer's own CPU is not the server's cost)"
                                     if nice else "")
    return (f"*{source('live')}, {d['pairs']} interleaved pairs with and without `--live` and {who}, "
            f"at a load average of {load_end[0]:.0f}:* lockstep numbers identical to in-process in {sum(same)} of "
            f"{len(same)} runs; the run's wall time with / without the live view {ls['run_wall_ratio_median']:.2f} "
            f"(median; pairs {min(ratios):.2f}–{max(ratios):.2f}); at real_time_factor 0.1 the missed-deadline share "
            f"{rt['mean_share']['with'] * 100:.0f} % with, {rt['mean_share']['without'] * 100:.0f} % without "
            f"(ratio {rt['share_ratio']:.2f}).")


BLOCKS: dict[str, Callable[[], str]] = {
    "make-timing": make_timing,
    "live-cost": live_cost,
    "scenarios": scenario_table,
    "strategies": strategy_table,
    "bench-table": bench_table,
    "bench-short": bench_short,
    **{f"campaign-{n}": (lambda n=n: campaign_table(n))
       for n in ("realistic", "actuator", "noise_montecarlo", "robustness")},
}


UNDATED = ("README.md",)
"""Pages rendered without the day each figure was measured: a user's reference carries no history (the day is in
the named result file, `benchmarks/results/NAME.json`, and the CHANGELOG)."""
DAY = re.compile(r",? 20\d\d-\d\d-\d\d")


def render_text(text: str, where: str = "") -> tuple[str, list[str]]:
    """`text` with every block rendered anew; and the problems (an unknown block name). On an `UNDATED` page the
    sources name their result file and command without the day."""
    problems: list[str] = []

    def sub(m: re.Match[str]) -> str:
        name = m.group("name")
        if name not in BLOCKS:
            problems.append(f"{where}: block {name!r} has no source; known: {', '.join(BLOCKS)}")
            return m.group(0)
        try:
            body = BLOCKS[name]().rstrip() + "\n"
            if where in UNDATED:
                body = DAY.sub("", body)
        except (KeyError, FileNotFoundError) as exc:
            problems.append(f"{where}: block {name!r}: its source lacks {exc}")
            return m.group(0)
        return m.group(1) + body + m.group(4)

    return BLOCK.sub(sub, text), problems


def check() -> list[str]:
    """Every block out of date or without a source, as one line each."""
    out = []
    for path in DOCS:
        text = path.read_text()
        new, problems = render_text(text, str(path.relative_to(ROOT)))
        out += problems
        if new != text:
            stale = [m.group("name") for m, n in zip(BLOCK.finditer(text), BLOCK.finditer(new), strict=True)
                     if m.group(0) != n.group(0)]
            out.append(f"{path.relative_to(ROOT)}: out of date: {', '.join(stale)} (run python benchmarks/render.py)")
    return out


def main(argv: list[str]) -> int:
    if "--check" in argv:
        problems = check()
        print("\n".join(problems) or "every rendered block is up to date")
        return 1 if problems else 0
    for path in DOCS:
        text = path.read_text()
        new, problems = render_text(text, str(path.relative_to(ROOT)))
        for p in problems:
            print(p, file=sys.stderr)
        if new != text:
            path.write_text(new)
            print(f"rendered {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
