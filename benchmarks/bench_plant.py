"""Plant speed and accuracy: the default impact with the passive controller.

Reports the wall time of one in-process run, its ratio to the physical time simulated, and the ratio
to `scipy.integrate.solve_ivp` (RK45, rtol 1e-9) on the same model over the same physical span, with
the peak-deceleration error relative to that reference. Run: `python benchmarks/bench_plant.py`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import best_of, write_results  # noqa: E402

from absorber_ros.control.base import ControllerConfig, PassiveController  # noqa: E402
from absorber_ros.physics import Plant  # noqa: E402
from absorber_ros.physics.kernel import jit_status  # noqa: E402
from absorber_ros.physics.model import X_V, FullModel  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import run_loop  # noqa: E402


def main() -> None:
    s = load_scenario("default")
    area = s.passive.area
    ctrl = PassiveController(ControllerConfig.from_scenario(s), area)
    trace, _ = run_loop(s, ctrl, timed=False)
    t_rel = trace.t_rel
    after = t_rel >= 0.0
    span = float(t_rel[-1])
    ours_peak = float(np.max(-trace["a"][after]))
    wall = best_of(lambda: run_loop(s, ctrl, timed=False))
    plant = Plant(s)
    n_steps = int(after.sum()) - 1
    schedule = np.full(n_steps, area)
    rows, _ = plant.run_open_loop(schedule)
    kernel_peak = float(np.max(-rows[:, 2]))
    wall_kernel = best_of(lambda: Plant(s).run_open_loop(schedule), repeat=20)

    model = FullModel(s)
    M = s.impact.mass
    x0 = model.initial_state()
    x0[X_V] = s.impact.velocity
    t_eval = t_rel[after]

    def ref():
        return solve_ivp(lambda t, x: model.rhs(t, list(x), area, M, False), (0.0, span), x0, method="RK45",
                         rtol=1e-9, atol=1e-12, t_eval=t_eval)

    sol = ref()
    ref_a = np.array([model.rhs(t, list(x), area, M, False)[X_V] for t, x in zip(sol.t, sol.y.T, strict=True)])
    ref_peak = float(np.max(-ref_a))
    wall_ref = best_of(ref, repeat=3)
    err = abs(ours_peak - ref_peak) / ref_peak
    err_kernel = abs(kernel_peak - ref_peak) / ref_peak
    data = {
        "physical_span_s": span, "steps": int(after.sum()), "substeps": s.control.substeps,
        "kernel": jit_status(),
        "open_loop_wall_s": wall_kernel, "open_loop_real_time_ratio": wall_kernel / span,
        "open_loop_speedup_vs_solve_ivp": wall_ref / wall_kernel, "open_loop_peak_rel_error": err_kernel,
        "step_api_wall_s": wall, "step_api_real_time_ratio": wall / span, "solve_ivp_wall_s": wall_ref,
        "solve_ivp_nfev": int(sol.nfev), "step_api_speedup_vs_solve_ivp": wall_ref / wall,
        "peak_deceleration": ours_peak, "peak_deceleration_ref": ref_peak, "peak_rel_error": err,
    }
    md = f"""# Plant benchmark (default impact, passive {area * 1e6:.1f} mm², `python benchmarks/bench_plant.py`)

| figure | value | target |
| --- | --- | --- |
| physical time simulated | {span * 1e3:.1f} ms ({int(after.sum())} steps of {s.control.step * 1e3:.1f} ms, {s.control.substeps} RK4 sub-steps) | |
| kernel | {jit_status()} | |
| solve_ivp RK45 rtol 1e-9, same model and span | {wall_ref * 1e3:.2f} ms ({sol.nfev} evaluations) | reference |
| **passive run, open-loop kernel** (`Plant.run_open_loop`) | {wall_kernel * 1e3:.3f} ms | |
| — wall / physical time | {wall_kernel / span:.4f} | < 1 |
| — speed-up over solve_ivp | {wall_ref / wall_kernel:.1f}x | >= 5x |
| — relative peak error vs solve_ivp | {err_kernel:.2e} | <= 1e-4 |
| **closed loop, step API** (`run_loop`: plant + sensors + controller + trace, per step) | {wall * 1e3:.2f} ms | |
| — wall / physical time | {wall / span:.3f} | < 1 |
| — speed-up over solve_ivp | {wall_ref / wall:.2f}x | |
| — relative peak error vs solve_ivp | {err:.2e} | <= 1e-4 |

The open-loop kernel is the same compiled arithmetic as the step API (test
`test_open_loop_kernel_equals_stepping` checks equality to the last bit); the step API adds the
per-step Python work of sensors, the controller call and the trace.
"""
    write_results("plant", data, md)


if __name__ == "__main__":
    main()
