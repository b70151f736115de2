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
    """The lowest panel of each column names the time axis and shows its ticks (with an odd number of panels, the
    one above the empty slot too: shared x axes hide the ticks of every panel but the bottom row's)."""
    for ax in axes[-2:] if len(axes) > 1 else axes:
        ax.set_xlabel("time from impact (ms)")
        ax.xaxis.set_tick_params(labelbottom=True)


def _valve_opening(runs: Mapping[str, RunResult], t_lim: float, suffix: str) -> Any:
    """Valve opening vs time, one panel per run (Figs. 7, 9, 12): the opening at the samples and the command at
    the start and at the end of each step, as lines (a strategy whose command sweeps inside every step, such as
    two_stage, would otherwise paint a solid band of start-to-end segments), with one legend for all panels
    below them, where it covers no line."""
    from matplotlib.lines import Line2D

    fig, axes = _panels(len(runs))
    for i, (ax, (n, r)) in enumerate(zip(axes, runs.items(), strict=False)):
        m = _stroke_part(r, t_lim)
        t = r.trace.t_rel[m] * 1e3
        c0, c1 = r.trace["cmd_start"][m] * 1e6, r.trace["cmd_end"][m] * 1e6
        ax.plot(t, r.trace["Av"][m] * 1e6, color=_color(i), lw=1.6)
        ax.plot(t, c0, color="k", lw=0.7, ls="--", zorder=3)
        if np.nanmax(np.abs(c1 - c0), initial=0.0) > 1e-3:  # the command moves inside a step: its end too
            ax.plot(t, c1, color="0.2", lw=0.9, ls=":", zorder=3)
        ax.set_title(n, fontsize=10)
        ax.set_ylabel("valve opening (mm²)")
        ax.set_ylim(-0.5, None)
        ax.grid(alpha=0.3)
    _label_time_axes(axes)
    handles = [Line2D([], [], color="tab:blue", lw=1.6, label="effective opening A_v at the samples (panel colour)"),
               Line2D([], [], color="k", lw=0.7, ls="--", label="command at the start of each step"),
               Line2D([], [], color="0.2", lw=0.9, ls=":", label="command at the end of each step (where it differs)")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Valve opening vs time" + suffix)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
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
        ax.plot(t, -r.trace["a"][m], color=_color(i), lw=1.2)
        ax.plot(t, -r.trace["a_opt"][m], color="k", lw=0.9, ls=":")
        ax.axhline(a_plat, color="0.4", ls="--", lw=0.8)
        top = max(2.2 * a_plat, float(np.nanmax(-r.trace["a"][m])) * 1.05 if m.any() else 0.0)
        ax.set_ylim(-0.1 * a_plat, min(top, 4.0 * a_plat))
        ax.set_title(f"{n} (ratio {r.metrics['optimality_ratio']:.3f})", fontsize=10)
        ax.set_ylabel("deceleration -a (m/s²)")
        ax.grid(alpha=0.3)
    _label_time_axes(axes)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="tab:blue", lw=1.2, label="deceleration -a, truth (panel colour)"),
               Line2D([], [], color="k", lw=0.9, ls=":", label="KOC optimum -a_opt (Eq. 30)"),
               Line2D([], [], color="0.4", lw=0.8, ls="--", label=f"feasible optimum {a_plat:.0f} m/s²")]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Deceleration vs the KOC optimum" + suffix)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def _save(plt: Any, fig: Any, path: Path) -> Path:
    if not fig.legends:  # a figure with a legend of its own below the panels has laid itself out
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
