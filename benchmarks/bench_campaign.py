"""Campaign throughput: runs/s per core, the robustness campaign's wall time, 2-vs-1-worker
efficiency, Dask LocalCluster overhead, and the parent's peak memory on a 100 000-run campaign.

    python benchmarks/bench_campaign.py [--quick] [--skip-robustness] [--memory-runs N]

Writes benchmarks/results/campaign.{json,md} and the README's map
(benchmarks/results/figures/campaign_robustness_ratio.png). `--quick` shrinks every campaign
(a smoke run, not the reported figures). The memory campaign runs in a child process so its
peak RSS (ru_maxrss) is the sweep parent's alone; the workers are separate processes.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import RESULTS, machine, out_dir, write_results  # noqa: E402

from absorber_ros.campaign import load_campaign, parse_spec, run_campaign  # noqa: E402
from absorber_ros.campaign.worker import warm_up as _warm  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SUBSET = """\
    name: efficiency
    base: default
    axes:
      impact.mass: {{linspace: [2.5, 7.5, {nm}]}}
      impact.velocity: {{linspace: [3.0, 6.0, {nv}]}}
    strategies: [assumed_kinematics, two_stage, constant_valve, aia]
    """
MEMORY = """\
    name: memory
    base: default
    set: {{control.step: 1.0e-3}}
    axes:
      passive.area: {{linspace: [3.0e-6, 1.5e-5, 100]}}
    strategies: [passive]
    seeds: {n}
    """
"""The cheapest runs: passive, a 1 ms step (about 30 steps a run), one truth (the oracle is solved once);
the figure is the sweep parent's memory with 100 000 rows streaming through it, not the physics."""


def spec_from(text: str, name: str) -> object:
    from absorber_ros.scenario_file import yaml_load

    return parse_spec(yaml_load(textwrap.dedent(text)), name)


def load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def cpu_ticks() -> tuple[int, int]:
    """(all, stolen) CPU ticks of this machine so far (/proc/stat; (0, 0) where there is none): the share the
    hypervisor gave to other guests ("steal") over an interval is the difference of two readings."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
    except OSError:
        return 0, 0
    return sum(v), v[7]


def steal_share(t0: tuple[int, int]) -> float:
    t1 = cpu_ticks()
    return (t1[1] - t0[1]) / (t1[0] - t0[0]) if t1[0] > t0[0] else math.nan


def per_core(n: int) -> dict:
    """Runs/s in one process (the inline executor's path: simulate + flatten), per strategy."""
    out = {}
    for strategy in ("assumed_kinematics", "two_stage"):
        spec = spec_from(SUBSET.replace("[assumed_kinematics, two_stage, constant_valve, aia]", f"[{strategy}]")
                         .format(nm=n, nv=1), f"per-core-{strategy}")
        with tempfile.TemporaryDirectory() as d:
            run_campaign(spec, Path(d) / "warm", workers=0)  # numba cache load, imports
            t0 = time.perf_counter()
            run_campaign(spec, Path(d) / "out", workers=0)
            wall = time.perf_counter() - t0
        out[strategy] = {"runs": spec.n_runs, "wall_s": wall, "runs_per_s": spec.n_runs / wall,
                         "ms_per_run": 1e3 * wall / spec.n_runs}
    return out


def profile_run() -> dict:
    """Where one assumed_kinematics run spends its time (cProfile cumulative shares)."""
    s = load_scenario("default")
    simulate(s, "assumed_kinematics")
    pr = cProfile.Profile()
    pr.enable()
    for m in (3.0, 3.5, 4.0, 4.5, 5.5, 6.0, 6.5, 7.0):
        simulate(load_scenario("default", {"impact.mass": m}), "assumed_kinematics")
    pr.disable()
    st = pstats.Stats(pr)
    total = max(v[3] for k, v in st.stats.items() if k[2] == "simulate")
    want = {("impact_run.py", "drive"): "in-process loop (all steps)",
            ("plant.py", "advance"): "plant step (Stepper.advance, kernel incl.)",
            ("_kernel.py", "advance_k"): "plant kernel (advance_k)",
            ("strategies.py", "step"): "controller.step (estimator incl.)", ("estimation.py", "update"): "estimator",
            ("oracle.py", "_solve"): "oracle (uncached solves)", ("impact_run.py", "summarize"): "summarize (metrics)",
            ("topics.py", "received"): "received (unit round trip)",
            ("_kernel.py", "ipc_span_k"): "spans (`ipc_span_k`: controller and plant steps in one compiled call)"}
    shares = {}
    for (f, _, fn), v in st.stats.items():
        for (fname, func), label in want.items():
            if f.endswith(fname) and fn == func:
                shares[label] = shares.get(label, 0.0) + v[3] / total
    return {"runs": 8, "total_s_profiled": total, "shares": shares}


def robustness(quick: bool) -> dict:
    spec = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    if quick:
        from absorber_ros.scenario_file import yaml_load

        data = yaml_load((ROOT / "campaigns" / "robustness.yaml").read_text())
        data["axes"]["impact.mass"] = {"linspace": [2.5, 7.5, 3]}
        data["axes"]["impact.velocity"] = {"linspace": [3.0, 6.0, 3]}
        spec = parse_spec(data, "robustness-quick")
    out_dir = Path(tempfile.mkdtemp(prefix="bench_robustness_"))
    l0 = load()
    f0 = machine_factor()
    t0 = time.perf_counter()
    table = run_campaign(spec, out_dir / "out", workers=2, quiet=False)
    wall = time.perf_counter() - t0
    f1 = machine_factor()
    from absorber_ros.campaign.report import write_report

    written = write_report(out_dir / "out")
    figs = out_dir() / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    png = figs / "campaign_robustness_ratio.png"
    shutil.copyfile(written["figures"]["optimality_ratio (median)"], png)
    errors = sum(1 for e in table.column("error").to_pylist() if e)
    by = {}
    for st, w in zip(table.column("strategy").to_pylist(), table.column("wall_s").to_pylist(), strict=True):
        by.setdefault(st, []).append(w)
    per_strategy = {k: sum(v) / len(v) * 1e3 for k, v in by.items()}
    busy = sum(sum(v) for v in by.values())
    shares = {k: sum(v) / busy for k, v in by.items()}
    return {"runs": spec.n_runs, "wall_s": wall, "runs_per_s": spec.n_runs / wall, "errors": errors,
            "worker_time_share_by_strategy": shares, "workers_busy_fraction": busy / (2.0 * wall),
            "load_before": l0, "load_after": load(), "machine_factor_before_after": [f0, f1],
            "mean_ms_per_run_by_strategy": per_strategy,
            "out": str(out_dir / "out"), "figure": str(png.relative_to(ROOT))}


PLANT_CALLS = ("advance_k", "run_passive_span_k", "run_schedule_k")
"""The plant kernel's entry points from Python: every step after the impact, and every whole-run call."""


def reference_creep() -> float:
    """The machine's speed as one fixed workload (ms, best of 6): the creeping run that passive tuning's
    inadmissible verdict integrates at M 2.5 kg, v0 3 m/s, one cell above the tuned area (tests/golden),
    2000 steps with p1 ≈ p2 (refined sub-steps), in the compiled plant kernel."""
    import numpy as np

    from absorber_ros import passive_run
    from absorber_ros.campaign.worker import run_scenario
    from absorber_ros.metrics import STOP_VELOCITY_FRACTION
    from absorber_ros.physics import kernel as pk
    from absorber_ros.physics._kernel import PASSIVE_COLUMNS
    from absorber_ros.physics.plant import Plant

    spec = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    s = run_scenario(spec.base_data, {"impact.mass": 2.5, "impact.velocity": 3.0})
    plant = Plant(s)
    K = pk.kernel()
    area = 6.278465820312501e-06 + 1e-9
    buf = np.empty((2000, len(PASSIVE_COLUMNS)))
    best = math.inf
    for _ in range(6):
        x = passive_run.impact_state(plant)
        R = passive_run.run_constants(plant, area, 2000, 50, STOP_VELOCITY_FRACTION * 3.0, s.rig.stroke, True)
        t0 = time.perf_counter()
        passive_run.whole_run(K, x, area, R, plant.P, None, buf)
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best


def _burn(n: int) -> float:
    """A fixed pure-Python loop; its CPU time (s)."""
    t0 = time.process_time()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.process_time() - t0 if x >= 0 else math.nan


def machine_factor(n: int = 10_000_000) -> float:
    """What this VM's second core adds right now: the fixed loop alone, then twice at once in 2 processes,
    2 x (alone) / (wall of both). 2.0 on two free cores; below it when the hypervisor gives the second vCPU
    less (the factor moved 1.47-1.98 within one minute here on 2026-12-21): the ceiling of '2 workers vs 1'."""
    import multiprocessing

    t0 = time.perf_counter()
    _burn(n)
    alone = time.perf_counter() - t0
    with multiprocessing.get_context("fork").Pool(2) as pool:
        pool.map(_burn, [1, 1])  # the processes exist before the clock
        t0 = time.perf_counter()
        pool.map(_burn, [n, n], chunksize=1)
        both = time.perf_counter() - t0
    return 2.0 * alone / both


def kernel_floor(every: int) -> dict:
    """What the plant's own arithmetic costs in the robustness campaign, at identical numbers: every `every`-th
    grid point in this process, every strategy as a worker runs it (its CPU time), and the time inside the
    compiled plant kernel (`PLANT_CALLS`, each call timed) in a second pass with the loop's spans off: a span
    steps the plant inside one compiled call, which Python cannot time apart; the plant's arithmetic is the
    same either way. Extrapolated to all points on 2 workers, the kernel's share is the campaign's wall time if
    everything but the plant's integration took no time."""
    from absorber_ros.campaign.worker import run_one
    from absorber_ros.impact_run import ImpactRun
    from absorber_ros.physics import kernel as pk

    K = pk.compiled()
    if K is None:
        return {"error": f"no compiled kernel: {pk.jit_status()}"}
    spec = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    runs = list(spec.runs())
    points = sorted({tuple(sorted(r.overrides().items())) for r in runs})
    chosen = set(points[::every])
    inside = [0]
    clock = time.perf_counter_ns
    originals = {name: getattr(K, name) for name in PLANT_CALLS}

    def timed(f):
        def call(*a):
            t0 = clock()
            try:
                return f(*a)
            finally:
                inside[0] += clock() - t0
        return call

    def sweep(tally: dict) -> None:
        for r in runs:
            ov = r.overrides()
            if tuple(sorted(ov.items())) not in chosen:
                continue
            inside[0] = 0
            t0 = clock()
            row = run_one(spec.base_data, (r.index, "", ov, r.strategy))
            tally[r.strategy] = tally.get(r.strategy, 0) + (clock() - t0 if tally is wall else inside[0])
            if row["error"]:
                raise RuntimeError(row["error"])

    _warm()
    wall: dict = {}
    kern: dict = {}
    sweep(wall)
    allowed = ImpactRun.spans_allowed
    try:
        ImpactRun.spans_allowed = lambda self, controller: False  # type: ignore[method-assign]
        for name, f in originals.items():
            setattr(K, name, timed(f))
        sweep(kern)
    finally:
        ImpactRun.spans_allowed = allowed  # type: ignore[method-assign]
        for name, f in originals.items():
            setattr(K, name, f)
    n = len(chosen)
    total, kt = sum(wall.values()) * 1e-9, sum(kern.values()) * 1e-9
    scale = len(points) / n / 2.0
    return {"points": n, "of": len(points), "cpu_ms_per_point": 1e3 * total / n,
            "plant_kernel_ms_per_point": 1e3 * kt / n, "plant_kernel_share": kt / total,
            "campaign_s_2_workers": total * scale, "plant_kernel_floor_s_2_workers": kt * scale,
            "by_strategy_ms": {k: {"all": 1e-6 * v / n, "plant_kernel": 1e-6 * kern[k] / n} for k, v in wall.items()},
            "reference_creep_ms": reference_creep()}


def efficiency(nm: int, nv: int, repeat: int = 3) -> dict:
    """1 worker against 2, and a Dask LocalCluster (2 x 1 thread) against the local pool, on the same runs.

    1 vs 2: alternated `repeat` times, each figure the least disturbed (smallest) wall, the pool's start
    included (it is part of a sweep). Dask vs the pool: one cluster with `WORKER_CONFIG` is started and
    warmed by one untimed sweep (a cluster is long-lived: its start and first tasks are not a sweep's cost),
    then 2 x `repeat` pairs, a pool sweep next to a Dask sweep, which one runs first alternating so that the
    machine's drift (its speed moves by up to 2x within minutes) cancels; the figure is the median of the
    pairs' ratios. The same for a cluster with Dask's defaults ("dask_defaults"), `repeat` pairs."""
    import dask
    from distributed import Client, LocalCluster

    from absorber_ros.campaign.cluster import WORKER_CONFIG

    spec = spec_from(SUBSET.format(nm=nm, nv=nv), "efficiency")
    walls: dict[str, list[float]] = {"1": [], "2": [], "pool": [], "dask": [], "pool_d": [], "dask_defaults": []}
    cpu: dict[str, list[float]] = {k: [] for k in walls}
    steal: dict[str, list[float]] = {k: [] for k in walls}
    with tempfile.TemporaryDirectory() as d:
        n = [0]

        def sweep(w: str, **where: object) -> None:
            t_cpu = cpu_ticks()
            t0 = time.perf_counter()
            n[0] += 1
            tab = run_campaign(spec, Path(d) / f"{w}-{n[0]}", **where)
            print(f"efficiency: {w} {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
            walls[w].append(time.perf_counter() - t0)
            cpu[w].append(1e3 * sum(tab.column("cpu_s").to_pylist()) / tab.num_rows)
            steal[w].append(steal_share(t_cpu))

        run_campaign(spec_from(SUBSET.format(nm=1, nv=1), "warm"), Path(d) / "warm", workers=2)  # the forkserver
        factors = []  # (1.9 s to start, once a process) is not in the first 1-worker wall
        for _ in range(repeat):
            factors.append(machine_factor())
            sweep("1", workers=1)
            sweep("2", workers=2)
        for name, pool, config, pairs in (("dask", "pool", WORKER_CONFIG, 2 * repeat),
                                          ("dask_defaults", "pool_d", {}, repeat)):
            with dask.config.set(config), LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                                       dashboard_address=None) as cl, Client(cl) as client:
                client.run(_warm)
                run_campaign(spec, Path(d) / f"{name}-warm", client=client)
                for rep in range(pairs):
                    order = ((pool, {"workers": 2}), (name, {"client": client}))
                    for w, where in order if rep % 2 == 0 else order[::-1]:
                        sweep(w, **where)
    res: dict = {"runs": spec.n_runs, "walls_s": walls, "cpu_ms_per_run": cpu, "steal_share": steal, "load": load()}
    for name, pool in (("dask", "pool"), ("dask_defaults", "pool_d")):
        ratios = [a / b - 1.0 for a, b in zip(walls[name], walls[pool], strict=True)]
        res[f"{name}_pair_overheads"] = ratios
        res[f"{name}_overhead"] = statistics.median(ratios)
        res[f"{name}_best_overhead"] = min(walls[name]) / min(walls[pool]) - 1.0
    res["cpu_dask_overhead"] = statistics.median(cpu["dask"]) / statistics.median(cpu["pool"]) - 1.0
    res["wall_1_s"], res["wall_2_s"] = min(walls["1"]), min(walls["2"])
    res["speedup_2_vs_1"] = res["wall_1_s"] / res["wall_2_s"]
    res["machine_factors"] = factors
    res["pair_speedups"] = [a / b for a, b in zip(walls["1"], walls["2"], strict=True)]
    res["speedup_of_machine"] = statistics.median(sp / f for sp, f in zip(res["pair_speedups"], factors, strict=True))
    return res


def idle_cluster(seconds: float = 10.0) -> dict:
    """CPU an idle LocalCluster (2 workers x 1 thread) takes, % of a core, in its parent (scheduler, nannies,
    client) and in each worker: with Dask's defaults, with `WORKER_CONFIG`'s first three settings, with all.
    On a 2-core machine running 2 CPU-bound workers this is time taken from them."""
    import dask
    import psutil
    from distributed import Client, LocalCluster

    from absorber_ros.campaign.cluster import WORKER_CONFIG

    def cpu(pids: list[int]) -> dict[str, float]:
        return {("parent" if i == 0 else f"worker {i}"): sum(psutil.Process(p).cpu_times()[:2])
                for i, p in enumerate(pids)}

    first3 = dict(list(WORKER_CONFIG.items())[:3])
    res: dict = {}
    for name, cfg in (("defaults", {}), ("first three", first3), ("WORKER_CONFIG", WORKER_CONFIG)):
        with dask.config.set(cfg), LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                                dashboard_address=None) as cl, Client(cl) as client:
            client.run(_warm)
            pids = [os.getpid(), *sorted(client.run(os.getpid).values())]
            time.sleep(2.0)
            a, t0 = cpu(pids), time.perf_counter()
            time.sleep(seconds)
            b, t = cpu(pids), time.perf_counter() - t0
            res[name] = {k: round(100.0 * (b[k] - a.get(k, 0.0)) / t, 2) for k in b}
    return res


def memory(runs: int) -> dict:
    """The sweep parent's peak RSS in a child process (workers excluded), one strategy, `runs` runs."""
    code = textwrap.dedent(f"""
        import json, resource, sys, tempfile, textwrap, time
        sys.path.insert(0, {str(ROOT)!r}); sys.path.insert(0, {str(Path(__file__).parent)!r})
        from bench_campaign import MEMORY, spec_from
        from absorber_ros.campaign import run_campaign
        spec = spec_from(MEMORY.format(n={max(1, runs // 100)}), "memory")
        d = tempfile.mkdtemp(prefix="bench_memory_")
        t0 = time.perf_counter()
        t = run_campaign(spec, d + "/out", workers=2)
        print(json.dumps({{"runs": t.num_rows, "wall_s": time.perf_counter() - t0,
                          "parent_peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                          "out": d}}))
        """)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    if p.returncode != 0:
        return {"error": p.stderr[-2000:]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def markdown(data: dict, q: bool = False) -> str:
    """benchmarks/results/campaign.md from the figures in `data` (campaign.json)."""
    pc, ef = data["per_core"], data["efficiency"]
    mem = data.get("memory", {"error": "not run here: see campaign_memory.md (--memory-only)"})
    rb = data.get("robustness")
    prof = "\n".join(f"| {k} | {100 * v:.0f} % |" for k, v in sorted(data["profile"]["shares"].items(),
                                                                      key=lambda kv: -kv[1]))
    rb_rows = ""
    if rb:
        met = "met" if rb["wall_s"] <= 60.0 else "NOT met"
        per = ", ".join(f"{k} {v:.0f}" for k, v in sorted(rb["mean_ms_per_run_by_strategy"].items(),
                                                            key=lambda kv: -kv[1]))
        when = f" (measured {rb['measured']})" if "measured" in rb else ""
        rb_rows = (f"| robustness campaign (`campaigns/robustness.yaml`), 2 workers{when} | {rb['runs']} runs in "
                   f"{rb['wall_s']:.0f} s = {rb['runs_per_s']:.1f} runs/s, {rb['errors']} errors | ≤ 60 s: **{met}** |\n"
                   f"| — mean wall per run by strategy (ms, in a worker) | {per} | |\n"
                   f"| — load average before / after | {rb['load_before']} / {rb['load_after']} | |\n"
                   + (f"| — the machine's own two-core factor before / after (`machine_factor`; 2.0 = two free cores) "
                      f"| {' / '.join(f'{f:.2f}' for f in rb['machine_factor_before_after'])} | |\n"
                      if "machine_factor_before_after" in rb else ""))
    fl = data.get("floor")
    fl_rows = ""
    if fl and "error" not in fl:
        fl_rows = (f"| plant kernel alone, robustness campaign on 2 workers (every {fl['of'] // fl['points']}th grid point "
                   f"in one process, extrapolated) | **{fl['plant_kernel_floor_s_2_workers']:.0f} s** of "
                   f"{fl['campaign_s_2_workers']:.0f} s ({100 * fl['plant_kernel_share']:.0f} % of the CPU time; "
                   f"passive_tuned {fl['by_strategy_ms']['passive_tuned']['plant_kernel']:.0f} of "
                   f"{fl['by_strategy_ms']['passive_tuned']['all']:.0f} ms a point) | the floor of the 60 s target |\n"
                   f"| machine speed (`reference_creep`: one fixed creeping run, 2000 refined steps, best of 6) at the "
                   f"start / before the 2-vs-1 runs / at the end | {data.get('reference_creep_start_ms', math.nan):.1f} / "
                   f"{fl['reference_creep_ms']:.1f} / {data.get('reference_creep_end_ms', math.nan):.1f} ms | |\n")
    elif fl:
        fl_rows = f"| plant kernel alone | failed: {fl['error']} | |\n"
    med = statistics.median
    factor_row = "" if "machine_factors" not in ef else (
        f"| — the machine's own two-core factor before each pair (`machine_factor`: a fixed pure-Python loop alone, "
        f"then twice at once) | {', '.join(f'{f:.2f}' for f in ef['machine_factors'])}; the pairs' speed-ups "
        f"{', '.join(f'{x:.2f}' for x in ef['pair_speedups'])}: median **{100 * ef['speedup_of_machine']:.0f} %** "
        f"of what the machine gave | |\n")
    pairs = ef["dask_pair_overheads"]
    dask_rows = (
        f"| Dask LocalCluster (2 processes × 1 thread, `WORKER_CONFIG`, warm) vs the local pool, same runs: median of "
        f"{len(pairs)} alternated pairs | {med(ef['walls_s']['dask']):.1f} s vs {med(ef['walls_s']['pool']):.1f} s "
        f"(medians); pairs {', '.join(f'{100 * r:+.1f}' for r in pairs)} % → **{100 * ef['dask_overhead']:+.1f} %** "
        f"| ≤ 10 % |\n"
        f"| — best of each ({len(pairs)} runs) | {min(ef['walls_s']['dask']):.1f} s vs {min(ef['walls_s']['pool']):.1f} s "
        f"= {100 * ef['dask_best_overhead']:+.1f} % | |\n"
        f"| — CPU time per run in the workers, median (the machine's other load and steal do not count) | Dask "
        f"{med(ef['cpu_ms_per_run']['dask']):.1f} ms vs pool {med(ef['cpu_ms_per_run']['pool']):.1f} ms = "
        f"{100 * ef['cpu_dask_overhead']:+.1f} % | |\n"
        f"| — a cluster with Dask's default settings, median of {len(ef['dask_defaults_pair_overheads'])} pairs | "
        f"{100 * ef['dask_defaults_overhead']:+.1f} % (pairs "
        f"{', '.join(f'{100 * r:+.1f}' for r in ef['dask_defaults_pair_overheads'])} %) | |\n"
        f"| — the machine's CPU time stolen by the hypervisor during each run (`/proc/stat`) | "
        f"{json.dumps({k: [round(100 * x) for x in v] for k, v in ef['steal_share'].items()})} % | |\n")
    ic = data.get("idle_cluster")
    idle_row = ("| — an idle LocalCluster's own CPU, % of a core (parent: scheduler, nannies, client; each worker) | "
                + "; ".join(f"{k}: " + ", ".join(f"{n} {v:.1f}" for n, v in d.items()) for k, d in ic.items())
                + " | |\n") if ic else ""
    mem_row = (f"| parent peak RSS, {mem.get('runs')}-run passive campaign (coarse step), 2 workers | "
               f"{mem.get('parent_peak_rss_mb', float('nan')):.0f} MB ({mem.get('wall_s', float('nan')):.0f} s) | ≤ 500 MB |"
               if "error" not in mem else f"| parent peak RSS | failed: {mem['error'][-200:]} | |")
    py = data.get("machine") or machine()  # the results file's record, else this process's (`common.machine`)
    return f"""# Campaign benchmarks (`absorber sweep`)

`python benchmarks/bench_campaign.py`{' --quick (smoke run: NOT the reported figures)' if q else ''} — {data['cpus']} cores,
Python {py.get('python', '?')} ({py.get('interpreter', '?')}),
load average at start {data['load_start']} (1/5/15 min; 2.0 means both cores busy). Wall times depend on what
else the machine runs; the ratios (efficiency, Dask overhead) are the more portable figures, and two runs of
the same configuration differ by a few per cent (all the walls are in the rows).

| measure | value | target |
| --- | --- | --- |
| runs/s in one process, assumed_kinematics (default scenario grid) | {pc['assumed_kinematics']['runs_per_s']:.1f} runs/s ({pc['assumed_kinematics']['ms_per_run']:.1f} ms/run) | |
| runs/s in one process, two_stage | {pc['two_stage']['runs_per_s']:.1f} runs/s ({pc['two_stage']['ms_per_run']:.1f} ms/run) | |
{rb_rows}{fl_rows}| 2 workers vs 1, {ef['runs']} runs (4 strategies), best of {len(ef['walls_s']['1'])} alternated | {ef['wall_1_s']:.1f} s vs {ef['wall_2_s']:.1f} s = **{ef['speedup_2_vs_1']:.2f}×** (all walls: {json.dumps({k: [round(x, 1) for x in v] for k, v in ef['walls_s'].items()})}; load {ef['load']}) | ≥ 1.7× |
{factor_row}{dask_rows}{idle_row}{mem_row}

## Where one run's time goes (cProfile, 8 assumed_kinematics runs, shares of `simulate`)

| part | share |
| --- | --- |
{prof}

Shares overlap (the loop contains the spans, the plant and controller steps). The spans run most of a run's
steps in one compiled call, where the profiler sees neither the plant nor the controller; the per-step rows
are the steps outside them (rest, onset, stop). The profiler inflates small Python calls, so those read high.
The oracle is solved once per scenario and cached (`oracle.truth_key`): a campaign's strategies and seeds share
it.

## Reading these figures

- The robustness campaign keeps both workers busy (the rows' in-worker wall times add up to ~100 % of
  2 × the wall time). `passive_tuned` costs most: the tuning (a rough bisection on the unrefined kernel,
  then two whole runs on the real arithmetic, one each side of its bracket, that creep to the end of the
  stroke with the sub-steps refined 32×, p1 ≈ p2); the admissible one is the scored run.
- The 60 s target needs ~12 ms a run on 2 cores. The plant kernel's row above is what the plant's own
  arithmetic takes (RK4 with the near-p1 ≈ p2 sub-steps refined 32×; each right-hand side has two `pow`
  calls of the flow function): at identical numbers no change outside that arithmetic takes the campaign
  below it. The IPC strategies and AIA run their stroke in compiled spans (`control/_kernel.py: ipc_span_k`,
  docs/architecture.md) since 2026-12-22; the rest is each run's start (the rest steps, the onset), its scoring
  (the metrics; the oracle, compiled since 6809d96, is 0.3 ms a grid point) and passive tuning's bisection.
- The machine-speed row is a fixed workload: figures of two days compare after scaling by it.
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip-robustness", action="store_true")
    ap.add_argument("--memory-runs", type=int, default=100_000, help="0: skip the memory campaign")
    ap.add_argument("--md-only", action="store_true", help="rewrite campaign.md from campaign.json, run nothing")
    ap.add_argument("--memory-only", action="store_true",
                    help="only the memory campaign, into results/campaign_memory.{json,md} (may run alongside)")
    args = ap.parse_args()
    q = args.quick
    if args.md_only:
        if not (RESULTS / "campaign.json").is_file():
            sys.exit(f"--md-only: {RESULTS / 'campaign.json'} does not exist; run the benchmark first")
        data = json.loads((RESULTS / "campaign.json").read_text())
        (out_dir() / "campaign.md").write_text(markdown(data))
        return
    if args.memory_only:
        mem = memory(1000 if q else args.memory_runs)
        write_results("campaign_memory", {"memory": mem, "load_end": load()}, f"""# Campaign parent memory

`python benchmarks/bench_campaign.py --memory-only` — {mem.get('runs')} runs of `passive` (100 `passive.area` values × seeds, control.step 1 ms),
2 local workers: the sweep parent's peak RSS (ru_maxrss, workers excluded) **{mem.get('parent_peak_rss_mb', float('nan')):.0f} MB**
(target ≤ 500 MB), wall {mem.get('wall_s', float('nan')):.0f} s on 2 cores shared with other agents (load {load()}).
{'Failed: ' + mem['error'][-500:] if 'error' in mem else ''}
""")
        return
    data: dict = {"cpus": os.cpu_count(), "load_start": load(), "reference_creep_start_ms": reference_creep()}
    data["per_core"] = per_core(4 if q else 24)
    data["profile"] = profile_run()
    if not args.skip_robustness:
        data["robustness"] = robustness(q)
    elif (RESULTS / "campaign.json").is_file():
        prev = json.loads((RESULTS / "campaign.json").read_text())
        if "robustness" in prev:
            data["robustness"] = {"measured": prev["machine"]["date"], **prev["robustness"]}
    data["floor"] = kernel_floor(168 if q else 12)
    # 1920 runs: ~10 s on 2 workers, so that the pool's start (~1.5 s, in both walls) does not set the ratio
    data["efficiency"] = efficiency(3 if q else 20, 3 if q else 24)
    data["idle_cluster"] = idle_cluster(2.0 if q else 10.0)
    if args.memory_runs:
        data["memory"] = memory(1000 if q else args.memory_runs)
    data["reference_creep_end_ms"] = reference_creep()
    write_results("campaign", data, markdown(data, q))


if __name__ == "__main__":
    main()
