"""What the plant's arithmetic costs, piece by piece: why the robustness campaign's plant share does not shrink
at identical numbers.

`python benchmarks/bench_kernel_parts.py` (about 1 min; compiled kernel). On this machine, best of 3:
- the right-hand side (`_kernel.rhs_into`, the flow at p1 ≈ p2 near q = 1) and one RK4 step (4 of them);
- `pow`, the flow function's two calls per right-hand side: its latency (each call waits for the last) and
  its throughput (independent calls);
- two RK4 integrations in one loop, stage by stage (out-of-order overlap: what interleaving would win);
- a compiled call's dispatch from Python (12 float arguments; the same through the overload's entry point);
- passive tuning per robustness point (every 24th): the rough verdicts (unrefined arithmetic), the real
  verdicts (whole runs at full accuracy, one each side of the bracket), and the scored run after it.
Writes results/kernel_parts.{json,md}.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numba
import numpy as np
from common import write_results

from absorber_ros import passive_run, tuning
from absorber_ros.campaign import load_campaign
from absorber_ros.campaign.worker import run_scenario
from absorber_ros.physics import kernel as pk
from absorber_ros.physics.plant import Plant
from absorber_ros.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
N = 400_000


def _best(fn: Any, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def arithmetic() -> dict[str, float]:
    """ns per right-hand side, per RK4 step (serial and two interleaved), per `pow` and per dispatch."""
    K = pk.compiled()
    assert K is not None, pk.jit_status()
    rhs, rk4 = K.rhs_into, K.rk4_k

    @numba.njit
    def rhs_loop(x, n, area, mass, P, out):
        s = 0.0
        for _ in range(n):
            rhs(0.0, x, area, mass, False, P, None, out)
            s += out[4]
            x[2] += 1e-18 * out[2]  # each call depends on the last, as in an integration
        return s

    @numba.njit
    def serial(x, n, h, area, mass, P, w):
        for _ in range(n):
            rk4(0.0, x, h, area, area, area, mass, False, P, None, w)

    @numba.njit
    def lanes(X, n, h, ar, mass, P, W):
        for _ in range(n):
            hh = 0.5 * h
            for k, (c, tc) in enumerate(((0.0, 0.0), (hh, 0.5), (hh, 0.5), (h, 1.0))):
                for j in range(2):
                    if k == 0:
                        rhs(0.0, X[j], ar[j], mass, False, P, None, W[j, 0])
                    else:
                        for i in range(13):
                            W[j, 4, i] = X[j, i] + c * W[j, k - 1, i]
                        rhs(tc * h, W[j, 4], ar[j], mass, False, P, None, W[j, k])
            for j in range(2):
                for i in range(13):
                    X[j, i] = X[j, i] + h / 6.0 * (W[j, 0, i] + 2.0 * (W[j, 1, i] + W[j, 2, i]) + W[j, 3, i])

    @numba.njit
    def pow_latency(q, e, n):
        s = 0.0
        for _ in range(n):
            r = q**e
            s += r
            q = 0.99 + (r - 0.99) * 0.5
        return s

    @numba.njit
    def pow_throughput(qs, e):
        s = 0.0
        for i in range(qs.shape[0]):
            s += qs[i] ** e
        return s

    @numba.njit
    def f12(a, b, c, d, e, f, g, h, i, j, k, m):
        return a + b + c + d + e + f + g + h + i + j + k + m

    spec = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    s = run_scenario(spec.base_data, {"impact.mass": 2.5, "impact.velocity": 3.0})
    plant = Plant(s)
    x0 = passive_run.impact_state(plant)
    area, h = 6.28e-6, plant.h / pk.FINE_SPLIT
    out, w, W = np.empty(13), np.empty((5, 13)), np.empty((2, 5, 13))
    ar = np.array([area, area * 1.0001])
    e1 = float(plant.P[pk.py.P_E1])
    qs = np.random.default_rng(0).uniform(0.98, 1.0, N)
    args = [1.0] * 12
    rhs_loop(x0.copy(), 10, area, s.impact.mass, plant.P, out)
    serial(x0.copy(), 10, h, area, s.impact.mass, plant.P, w)
    lanes(np.stack([x0, x0]), 10, h, ar, s.impact.mass, plant.P, W)
    pow_latency(0.995, e1, 10)
    pow_throughput(qs[:10], e1)
    f12(*args)
    entry = f12.overloads[f12.signatures[0]].entry_point

    def calls(fn: Any) -> None:
        for _ in range(N // 4):
            fn(*args)

    return {
        "rhs_ns": 1e9 * _best(lambda: rhs_loop(x0.copy(), N, area, s.impact.mass, plant.P, out)) / N,
        "rk4_serial_ns": 1e9 * _best(lambda: serial(x0.copy(), N, h, area, s.impact.mass, plant.P, w)) / N,
        "rk4_two_lanes_ns": 1e9 * _best(lambda: lanes(np.stack([x0, x0]), N // 2, h, ar, s.impact.mass, plant.P,
                                                      W)) / N,
        "pow_latency_ns": 1e9 * _best(lambda: pow_latency(0.995, e1, N)) / N,
        "pow_throughput_ns": 1e9 * _best(lambda: pow_throughput(qs, e1)) / N,
        "dispatch_12_floats_ns": 1e9 * _best(lambda: calls(f12)) / (N // 4),
        "entry_point_12_floats_ns": 1e9 * _best(lambda: calls(entry)) / (N // 4),
    }


def tuning_split(every: int = 24) -> dict[str, Any]:
    """Passive tuning's time per robustness point (ms): rough verdicts, real verdicts, the scored run."""
    spec = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    points = sorted({r.values for r in spec.runs()})[::every]
    spent = {"rough": [0, 0.0], "real": [0, 0.0]}
    rows = tuning._rows

    def timed(plant: Any, area: float, buf: Any, P: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return rows(plant, area, buf, P)
        finally:
            part = spent["rough" if P is not None else "real"]
            part[0] += 1
            part[1] += time.perf_counter() - t0

    tuning._rows = timed
    try:
        s0 = run_scenario(spec.base_data, dict(points[0]))
        simulate(replace(s0, passive=replace(s0.passive, area=tuning.tuned_area(s0))), "passive")  # warm
        spent = {"rough": [0, 0.0], "real": [0, 0.0]}
        tune = scored = 0.0
        for p in points:
            s = run_scenario(spec.base_data, dict(p))
            tuning._cache.clear()
            passive_run.forget_kept_runs()
            t0 = time.perf_counter()
            a = tuning.tuned_area(s)
            t1 = time.perf_counter()
            simulate(replace(s, passive=replace(s.passive, area=a)), "passive")
            tune, scored = tune + t1 - t0, scored + time.perf_counter() - t1
    finally:
        tuning._rows = rows
    n = len(points)
    return {"points": n, "tuning_ms": 1e3 * tune / n, "scored_run_ms": 1e3 * scored / n,
            "rough_verdicts": spent["rough"][0] / n, "rough_ms": 1e3 * spent["rough"][1] / n,
            "real_verdicts": spent["real"][0] / n, "real_ms": 1e3 * spent["real"][1] / n}


def main() -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    import bench_campaign

    ref = bench_campaign.reference_creep()
    a = arithmetic()
    t = tuning_split()
    md = f"""# The plant kernel's parts (`python benchmarks/bench_kernel_parts.py`)

Compiled kernel, best of 3; machine speed (`reference_creep`, the campaign benchmark's fixed workload) {ref:.1f} ms.

| part | cost |
| --- | --- |
| right-hand side (`rhs_into`, p1 ≈ p2), each call depending on the last | {a['rhs_ns']:.0f} ns |
| one RK4 step (4 right-hand sides) | {a['rk4_serial_ns']:.0f} ns |
| — two integrations in one loop, stage by stage, per RK4 step | {a['rk4_two_lanes_ns']:.0f} ns \
({a['rk4_serial_ns'] / a['rk4_two_lanes_ns']:.2f}x) |
| `pow` (2 a right-hand side): latency / throughput | {a['pow_latency_ns']:.1f} / {a['pow_throughput_ns']:.1f} ns |
| a compiled call from Python, 12 float arguments: dispatcher / overload's entry point | \
{a['dispatch_12_floats_ns']:.0f} / {a['entry_point_12_floats_ns']:.0f} ns |
| passive tuning per robustness point (every 24th of 1008, {t['points']} points) | {t['tuning_ms']:.1f} ms |
| — rough verdicts (unrefined arithmetic) | {t['rough_verdicts']:.1f} a point, {t['rough_ms']:.1f} ms |
| — real verdicts (whole runs, sub-steps refined 32x near p1 = p2) | {t['real_verdicts']:.2f} a point, \
{t['real_ms']:.1f} ms |
| — the scored run after it (the admissible verdict's run, kept) | {t['scored_run_ms']:.1f} ms |

Interleaving two integrations wins little (the out-of-order window does not hold two right-hand sides), a
call's dispatch is a fraction of a microsecond, and the real verdicts are most of the tuning: at identical
numbers what is left is the count of right-hand sides, which the refinement near p1 = p2 sets.
"""
    write_results("kernel_parts", {"reference_creep_ms": ref, "arithmetic": a, "tuning": t}, md)


if __name__ == "__main__":
    main()
