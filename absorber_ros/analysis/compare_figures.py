"""Figures comparing controllers on one scenario, like the paper's Figs. 7-14.

`compare_figures(runs, oracle, out_dir)` writes four PNGs from the runs' traces (truth columns):
valve opening vs time, total absorber force vs displacement and vs time, and deceleration vs the
KOC optimum, one panel per controller where curves would overlap. Plotting only; no simulation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..oracle import OracleResult
from ..sim import RunResult

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
          "tab:olive", "tab:cyan")


STYLES = ("-", "--", "-.", ":")


def _end_time(r: RunResult, extra: float = 0.002) -> float:
    t = r.trace.t_rel
    st = r.metrics.get("stop_time")
    return (st if st is not None else float(t[-1])) + extra


def _stroke_part(r: RunResult, t_lim: float = math.inf) -> np.ndarray:
    """Mask of samples from the impact to 2 ms after the stop, and no later than `t_lim`."""
    t = r.trace.t_rel
    return (t >= 0.0) & (t <= min(_end_time(r), t_lim))


def _time_limit(runs: Mapping[str, RunResult]) -> float:
    """Common time axis: the runs' ends, but a slowly creeping run (a passive orifice with viscous
    damping) must not squeeze the others: at most 1.3x the median end."""
    ends = [_end_time(r) for r in runs.values()]
    return min(max(ends), 1.3 * float(np.median(ends)))


def _panels(n: int):  # type: ignore[no-untyped-def]
    import matplotlib.pyplot as plt

    cols = 2 if n > 1 else 1
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 2.9 * rows), sharex=True, squeeze=False)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat)[:n]


def compare_figures(runs: Mapping[str, RunResult], oracle: OracleResult, out_dir: str | Path,
                    title: str = "") -> list[Path]:
    """Write the comparison PNGs into `out_dir`; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    suffix = f" — {title}" if title else ""
    t_lim = _time_limit(runs)
    return [
        _save(plt, _valve_opening(runs, t_lim, suffix), out / "valve_opening.png"),
        _save(plt, _force_displacement(plt, runs, oracle, suffix), out / "force_displacement.png"),
        _save(plt, _force_time(plt, runs, oracle, t_lim, suffix), out / "force_time.png"),
        _save(plt, _deceleration(runs, oracle, t_lim, suffix), out / "deceleration.png"),
    ]


def _color(i: int) -> str:
    return COLORS[i % len(COLORS)]


def _label_time_axes(axes: list[Any]) -> None:
    for ax in axes[-2:]:
        ax.set_xlabel("time from impact (ms)")


def _valve_opening(runs: Mapping[str, RunResult], t_lim: float, suffix: str) -> Any:
    """Valve opening vs time, one panel per run (Figs. 7, 9, 12)."""
    fig, axes = _panels(len(runs))
    for i, (ax, (n, r)) in enumerate(zip(axes, runs.items(), strict=False)):
        m = _stroke_part(r, t_lim)
        t = r.trace.t_rel[m]
        c0, c1 = r.trace["cmd_start"][m], r.trace["cmd_end"][m]
        # the command shapes the opening inside each step: draw start -> end of every step
        tt = np.column_stack([t, t + r.trace.dt, np.full_like(t, np.nan)]).ravel()
        cc = np.column_stack([c0, c1, np.full_like(t, np.nan)]).ravel()
        ax.plot(tt * 1e3, cc * 1e6, color=_color(i), lw=0.8, alpha=0.6,
                label=f"{n}: command (start→end of each step)")
        ax.plot(t * 1e3, r.trace["Av"][m] * 1e6, color=_color(i), lw=1.3, label=f"{n}: valve opening at the samples")
        ax.set_ylabel("valve opening Av (mm²)")
        ax.set_ylim(-0.5, None)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    _label_time_axes(axes)
    fig.suptitle("Valve opening vs time" + suffix)
    return fig


def _force_displacement(plt: Any, runs: Mapping[str, RunResult], oracle: OracleResult, suffix: str) -> Any:
    """Total force vs displacement, all runs in one plot (Figs. 8, 10, 13)."""
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    for i, (n, r) in enumerate(runs.items()):
        m = _stroke_part(r)
        ax.plot(r.trace["u"][m] * 1e3, r.trace["F_abs"][m], color=_color(i), lw=1.4, ls=STYLES[i % len(STYLES)],
                label=f"{n} (ratio {r.metrics['optimality_ratio']:.3f})")
    M, a_plat, d = _mass(runs), oracle.plateau_deceleration, _stroke(runs)
    if M and not math.isnan(oracle.switch_displacement):
        ax.hlines(M * a_plat, oracle.switch_displacement * 1e3, d * 1e3, colors="k", linestyles="--",
                  lw=1.0, label=f"feasible optimum plateau ({M * a_plat:.0f} N)")
    ax.axvline(d * 1e3, color="0.5", lw=0.8, ls=":", label="stroke d")
    ax.set_xlabel("piston displacement u (mm)")
    ax.set_ylabel("total absorber force F_abs (N)")
    ax.set_title("Total force vs displacement" + suffix)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def _force_time(plt: Any, runs: Mapping[str, RunResult], oracle: OracleResult, t_lim: float, suffix: str) -> Any:
    """Total force vs time, all runs in one plot."""
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    for i, (n, r) in enumerate(runs.items()):
        m = _stroke_part(r, t_lim)
        ax.plot(r.trace.t_rel[m] * 1e3, r.trace["F_abs"][m], color=_color(i), lw=1.4, ls=STYLES[i % len(STYLES)],
                label=f"{n} (peak {np.max(r.trace['F_abs'][m]):.0f} N)")
    M = _mass(runs)
    if M:
        ax.axhline(M * oracle.plateau_deceleration, color="k", ls="--", lw=1.0, label="feasible optimum plateau")
    ax.set_xlabel("time from impact (ms)")
    ax.set_ylabel("total absorber force F_abs (N)")
    ax.set_title("Total force vs time" + suffix)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def _deceleration(runs: Mapping[str, RunResult], oracle: OracleResult, t_lim: float, suffix: str) -> Any:
    """Deceleration vs the KOC optimum, one panel per run (Figs. 11, 14)."""
    a_plat = oracle.plateau_deceleration
    fig, axes = _panels(len(runs))
    for i, (ax, (n, r)) in enumerate(zip(axes, runs.items(), strict=False)):
        m = _stroke_part(r, t_lim)
        t = r.trace.t_rel[m] * 1e3
        ax.plot(t, -r.trace["a"][m], color=_color(i), lw=1.2, label=f"{n}: -a")
        ax.plot(t, -r.trace["a_opt"][m], color="k", lw=0.9, ls=":", label="KOC optimum -a_opt (Eq. 30)")
        ax.axhline(a_plat, color="0.4", ls="--", lw=0.8, label=f"feasible optimum {a_plat:.0f} m/s²")
        top = max(2.2 * a_plat, float(np.nanmax(-r.trace["a"][m])) * 1.05 if m.any() else 0.0)
        ax.set_ylim(-0.1 * a_plat, min(top, 4.0 * a_plat))
        ax.set_ylabel("deceleration -a (m/s²)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    _label_time_axes(axes)
    fig.suptitle("Deceleration vs the KOC optimum" + suffix)
    return fig


def _save(plt: Any, fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _mass(runs: Mapping[str, RunResult]) -> float:
    r = next(iter(runs.values()))
    return float(r.info.get("mass", 0.0))


def _stroke(runs: Mapping[str, RunResult]) -> float:
    r = next(iter(runs.values()))
    return float(r.info.get("stroke", 0.09))
