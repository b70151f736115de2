"""Controller benchmarks: compute per step, the ratio table, the robustness grids, the realistic rig.

    python benchmarks/bench_controllers.py [--compute] [--table] [--grid] [--noisy-grid]
        [--realistic] [--mismatch] [--unknown-mass-grid] [--jobs N]

Writes benchmarks/results/controllers.json and controllers.md (the sections that were run).
The strategies come from the registry (`controller_names`, tags paper/baseline/variant/reference).
Compute: each strategy on the default impact and on `realistic`, `--repeat` runs, every step timed
with perf_counter_ns around `controller.step` (the sim loop's own timing); median, p99, max in µs.
The objects alive before the runs are frozen out of the cyclic GC (`gc.freeze`), so that a
collection of the interpreter's own heap does not land on a controller step.
Table: optimality ratio etc. for every strategy on default/elastic/viscous (ideal sensors), noisy
(+ elastic, + viscous) and realistic (+ unknown mass); the valve's total variation on noisy against
ideal sensors. Grid: mass x velocity x disturbance with ideal sensors. Realistic: `realistic` per
strategy; mismatch: the controller's actuator model off by τ ± 20 % and θ ± 50 µs; unknown-mass
grid: `realistic_unknown_mass` over M 2.5-7.5 kg x v0 3-6 m/s x {none, k 2000, c 40}.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import COMMAND, machine, out_dir  # noqa: E402

from absorber_ros.control import controller_names, make_controller  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import run_loop, simulate  # noqa: E402

STRATEGIES = controller_names("paper")
BASELINES = controller_names("baseline")
EXTRA = controller_names("variant")
REFERENCE = controller_names("reference")
"""`nmpc` when the [nmpc] extra (CasADi) is installed."""
TABLE_CASES = {
    "default": ("default", {}),
    "elastic": ("elastic", {}),
    "viscous": ("viscous", {}),
    "noisy": ("noisy", {}),
    "noisy+elastic": ("noisy", {"disturbance.stiffness": 2000.0}),
    "noisy+viscous": ("noisy", {"disturbance.damping": 40.0}),
    "realistic": ("realistic", {}),
    "realistic_unknown_mass": ("realistic_unknown_mass", {}),
}
MISMATCH = {
    "tau -20%": {"controller.actuator.time_constant": 4e-4},
    "tau +20%": {"controller.actuator.time_constant": 6e-4},
    "theta -50us": {"controller.actuator.dead_time": 1.5e-4},
    "theta +50us": {"controller.actuator.dead_time": 2.5e-4},
    "tau -20%, theta +50us": {"controller.actuator.time_constant": 4e-4, "controller.actuator.dead_time": 2.5e-4},
    "tau +20%, theta -50us": {"controller.actuator.time_constant": 6e-4, "controller.actuator.dead_time": 1.5e-4},
}


def compute(repeat: int) -> dict:
    """Per-step compute of each controller on the default impact and on `realistic` (actuator-aware blocks).

    Pooled over `repeat` closed-loop runs, and for the least disturbed run (lowest median): the
    machine is shared, so other processes inflate the tails of some runs. `nmpc` runs once.
    """
    out: dict = {}
    gc.collect()
    gc.freeze()
    for scen in ("default", "realistic"):
        s = load_scenario(scen)
        for name in (*STRATEGIES, *BASELINES, *EXTRA, *REFERENCE):
            ctrl = make_controller(name, s)
            runs: list[np.ndarray] = []
            for _ in range(1 if name in REFERENCE else repeat):
                trace, _ = run_loop(s, ctrl)
                c = trace.columns["compute_us"]
                runs.append(c[np.isfinite(c) & (trace.t_rel >= 0.0)])
            a = np.concatenate(runs)
            best = min(runs, key=lambda r: float(np.median(r)))
            key = name if scen == "default" else f"{name} ({scen})"
            out[key] = {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max()),
                        "steps": int(a.size), "best_run_median": float(np.median(best)),
                        "best_run_p99": float(np.percentile(best, 99)), "best_run_max": float(best.max())}
            r = out[key]
            print(f"compute {key:44s} median {r['median']:8.1f} µs  p99 {r['p99']:8.1f}  max {r['max']:9.1f}  "
                  f"| best run: median {r['best_run_median']:.1f} p99 {r['best_run_p99']:.1f}  ({a.size} steps)",
                  flush=True)
    gc.unfreeze()
    return out


KEYS = ("optimality_ratio", "peak_deceleration", "feasible_optimum_deceleration", "stop_displacement",
        "max_displacement", "bottomed", "energy_absorbed_fraction", "tracking_rms", "plateau_flatness",
        "valve_switches", "rebound_velocity", "feasible", "valve_total_variation")


def _run(args: tuple[str, dict, str]) -> dict:
    scen, ov, ctrl = args
    s = load_scenario(scen, ov)
    m = simulate(s, ctrl).metrics
    return {k: m[k] for k in KEYS} | {"controller_step_us_median": m["controller_step_us"]["median"]}


def table(jobs: int) -> dict:
    names = (*STRATEGIES, *BASELINES, *EXTRA, *REFERENCE)
    tasks = [(case, sc, ov, c) for case, (sc, ov) in TABLE_CASES.items() for c in names]
    with ProcessPoolExecutor(jobs) as ex:
        res = list(ex.map(_run, [(sc, ov, c) for _, sc, ov, c in tasks]))
    out: dict = {}
    for (case, _, _, c), m in zip(tasks, res, strict=True):
        out.setdefault(case, {})[c] = m
    return out


def mismatch(jobs: int) -> dict:
    names = (*STRATEGIES, *EXTRA)
    tasks = [(case, c) for case in MISMATCH for c in names]
    with ProcessPoolExecutor(jobs) as ex:
        res = list(ex.map(_run, [("realistic", MISMATCH[case], c) for case, c in tasks]))
    out: dict = {}
    for (case, c), m in zip(tasks, res, strict=True):
        out.setdefault(case, {})[c] = m
    return out


def grid(jobs: int, base: str = "default", full: bool = False, names: tuple[str, ...] = STRATEGIES) -> dict:
    masses = (2.5, 4.0, 5.0, 6.0, 7.5)
    vels = (3.0, 4.0, 5.0, 6.0)
    dists = {"none": {}, "elastic": {"disturbance.stiffness": 2000.0}, "viscous": {"disturbance.damping": 40.0}}
    tasks = []
    for (M, v0), (dn, dov) in itertools.product(itertools.product(masses, vels), dists.items()):
        if M < 4.0 and dn != "none" and not full:
            continue  # the grid: 2.5 kg only without disturbance
        for c in names:
            tasks.append(((M, v0, dn, c), (base, {"impact.mass": M, "impact.velocity": v0, **dov}, c)))
    with ProcessPoolExecutor(jobs) as ex:
        res = list(ex.map(_run, [t for _, t in tasks]))
    rows = [dict(mass=M, velocity=v0, disturbance=dn, controller=c, **m)
            for ((M, v0, dn, c), _), m in zip(tasks, res, strict=True)]
    worst = {c: max((r for r in rows if r["controller"] == c), key=lambda r: r["optimality_ratio"]) for c in names}
    worst_feasible = {c: max((r for r in rows if r["controller"] == c and r["feasible"]),
                             key=lambda r: r["optimality_ratio"]) for c in names}
    return {"rows": rows, "worst": worst, "worst_feasible": worst_feasible,
            "bottomed": [r for r in rows if r["bottomed"]],
            "max_stop_error_mm": max(abs(r["stop_displacement"] - 0.09) * 1e3 for r in rows)}


def markdown(res: dict) -> str:
    lines = ["# Controller benchmarks", "", f"Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by "
             "`python benchmarks/bench_controllers.py`.", ""]
    if "compute" in res:
        lines += ["## Compute per step (µs; `controller.step` timed in the closed loop)", "",
                  "Default impact (ideal valve: the actuator-aware blocks do not run) and `realistic` (noisy "
                  "sensors, lag 0.5 ms, dead time 0.2 ms: observer, dead-time prediction, lag inversion, lead). "
                  "Pooled over all runs, and the least disturbed run (the machine is shared with other jobs); "
                  "`nmpc` one run.", "",
                  "| controller | median | p99 | max | best run median | best run p99 | best run max | steps |",
                  "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for n, r in res["compute"].items():
            b = [r.get(k, math.nan) for k in ("best_run_median", "best_run_p99", "best_run_max")]
            lines.append(f"| {n} | {r['median']:.1f} | {r['p99']:.1f} | {r['max']:.1f} | {b[0]:.1f} | {b[1]:.1f} | "
                         f"{b[2]:.1f} | {r['steps']} |")
        lines.append("")
        cmp = res["compute"]
        for scen_sfx in ("", " (realistic)"):
            ref = cmp.get(f"assumed_kinematics{scen_sfx}")
            for n in REFERENCE:
                r = cmp.get(f"{n}{scen_sfx}")
                if ref and r:
                    lines.append(f"- {n}{scen_sfx}: median {r['median'] / ref['median']:.0f}x, p99 "
                                 f"{r['p99'] / ref['p99']:.0f}x assumed_kinematics's compute per step")
        lines.append("")
    if "table" in res:
        cases = list(res["table"])
        lines += ["## Optimality ratio (peak deceleration / feasible optimum)", "",
                  "| controller | " + " | ".join(cases) + " |", "| --- |" + " ---: |" * len(cases)]
        for c in next(iter(res["table"].values())):
            cells = []
            for case in cases:
                m = res["table"][case][c]
                cells.append(f"{m['optimality_ratio']:.4f}" + (" (bottomed)" if m["bottomed"] else ""))
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines += ["", "Stop position error |u_stop - d| (mm), energy absorbed (%), rebound (m/s):", "",
                  "| controller | " + " | ".join(cases) + " |", "| --- |" + " --- |" * len(cases)]
        for c in next(iter(res["table"].values())):
            cells = []
            for case in cases:
                m = res["table"][case][c]
                cells.append(f"{abs(m['stop_displacement'] - 0.09) * 1e3:.3f} / {m['energy_absorbed_fraction'] * 100:.2f} /"
                             f" {m['rebound_velocity']:.3f}")
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines += ["", "Valve total variation over the stroke (mm²): noisy sensors against ideal ones (the target: "
                  "noisy <= 2x ideal), and on realistic:", "",
                  "| controller | default (ideal) | noisy | noisy / ideal | realistic |", "| --- | ---: | ---: | ---: | ---: |"]
        t = res["table"]
        for c in t["default"]:
            ideal, noisy = t["default"][c]["valve_total_variation"], t["noisy"][c]["valve_total_variation"]
            real = t.get("realistic", {}).get(c, {}).get("valve_total_variation", math.nan)
            q = noisy / ideal if ideal else math.nan
            lines.append(f"| {c} | {ideal * 1e6:.1f} | {noisy * 1e6:.1f} | {q:.2f} | {real * 1e6:.1f} |")
        lines.append("")
    if "mismatch" in res:
        cases = list(res["mismatch"])
        lines += ["## realistic with the controller's actuator model off (optimality ratio)", "",
                  "| controller | " + " | ".join(cases) + " | worst |", "| --- |" + " ---: |" * (len(cases) + 1)]
        for c in next(iter(res["mismatch"].values())):
            vals = [res["mismatch"][case][c] for case in cases]
            cells = [f"{m['optimality_ratio']:.4f}" + (" (bottomed)" if m["bottomed"] else "") for m in vals]
            lines.append(f"| {c} | " + " | ".join(cells) + f" | {max(m['optimality_ratio'] for m in vals):.4f} |")
        lines.append("")
    if "unknown_mass_grid" in res:
        g = res["unknown_mass_grid"]
        lines += ["## realistic_unknown_mass grid (M 2.5-7.5 kg x v0 3-6 m/s x {none, k=2000, c=40}; M_eq identified "
                  "online)", "", f"{len(g['rows'])} runs; bottomed: {len(g['bottomed'])}; largest |u_stop - d|: "
                  f"{g['max_stop_error_mm']:.3f} mm", "",
                  "| controller | worst ratio | at | worst ratio, feasible cells | at |", "| --- | ---: | --- | ---: | --- |"]
        for c, r in g["worst"].items():
            f = g["worst_feasible"][c]
            lines.append(f"| {c} | {r['optimality_ratio']:.4f} | {r['mass']} kg, {r['velocity']} m/s, {r['disturbance']}"
                         f" | {f['optimality_ratio']:.4f} | {f['mass']} kg, {f['velocity']} m/s, {f['disturbance']} |")
        infeasible = sorted({(r["mass"], r["velocity"], r["disturbance"]) for r in g["rows"] if not r["feasible"]})
        lines += ["", "Cells the oracle flags infeasible (plateau not reachable): "
                  + (", ".join(f"{m} kg {v} m/s {d}" for m, v, d in infeasible) or "none"), ""]
        over = [r for r in g["rows"] if r["optimality_ratio"] > 1.06]
        lines += [f"Runs above 1.06: {len(over)}" + "".join(
            f"\n- {r['controller']} {r['mass']} kg {r['velocity']} m/s {r['disturbance']}: {r['optimality_ratio']:.4f}"
            f"{'' if r['feasible'] else ' (infeasible per oracle)'}" for r in over), ""]
    for key, label in (("grid", "ideal sensors"), ("noisy_grid", "noisy sensors (information; the issue's "
                                                               "noisy target is the default impact)")):
        if key not in res:
            continue
        g = res[key]
        lines += [f"## Robustness grid ({label}; mass 4-7.5 kg x v0 3-6 m/s x {{none, k=2000, c=40}}, "
                  "and 2.5 kg without disturbance)", "",
                  f"{len(g['rows'])} runs; bottomed: {len(g['bottomed'])}; largest |u_stop - d|: "
                  f"{g['max_stop_error_mm']:.3f} mm", "", "| controller | worst ratio | at (M, v0, disturbance) |",
                  "| --- | ---: | --- |"]
        for c, r in g["worst"].items():
            lines.append(f"| {c} | {r['optimality_ratio']:.4f} | {r['mass']} kg, {r['velocity']} m/s, {r['disturbance']} |")
        over = [r for r in g["rows"] if r["optimality_ratio"] > 1.03]
        lines += ["", f"Runs above 1.03: {len(over)}" + ("".join(
            f"\n- {r['controller']} {r['mass']} kg {r['velocity']} m/s {r['disturbance']}: {r['optimality_ratio']:.4f}"
            f"{'' if r['feasible'] else ' (plateau not reachable per oracle)'}" for r in over[:40])), ""]
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--compute", action="store_true")
    p.add_argument("--table", action="store_true")
    p.add_argument("--grid", action="store_true")
    p.add_argument("--noisy-grid", action="store_true", help="the grid on the noisy sensors (not in the default set)")
    p.add_argument("--mismatch", action="store_true", help="realistic with the actuator model off by τ±20 %%, θ±50 µs")
    p.add_argument("--unknown-mass-grid", action="store_true", help="realistic_unknown_mass over the mass/velocity grid")
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    if not (a.compute or a.table or a.grid or a.noisy_grid or a.mismatch or a.unknown_mass_grid):
        a.compute = a.table = a.grid = a.mismatch = a.unknown_mass_grid = True
    out = out_dir()
    path = out / "controllers.json"
    res = json.loads(path.read_text()) if path.exists() else {}
    if a.compute:
        res["compute"] = compute(a.repeat)
    if a.table:
        res["table"] = table(a.jobs)
    if a.grid:
        res["grid"] = grid(a.jobs)
    if a.noisy_grid:
        res["noisy_grid"] = grid(a.jobs, "noisy")
    if a.mismatch:
        res["mismatch"] = mismatch(a.jobs)
    if a.unknown_mass_grid:
        res["unknown_mass_grid"] = grid(a.jobs, "realistic_unknown_mass", full=True)
    res["machine"] = machine()
    res.setdefault("commands", {})
    for section in ("compute", "table", "grid", "noisy_grid", "mismatch", "unknown_mass_grid"):
        if getattr(a, section):
            res["commands"][section] = {"command": COMMAND, "date": res["machine"]["date"]}
    clean = json.loads(json.dumps(res, default=float).replace("NaN", "null"))
    path.write_text(json.dumps(clean, indent=1))
    (out / "controllers.md").write_text(markdown(res))
    print(markdown(res))


if __name__ == "__main__":
    main()
