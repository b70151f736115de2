"""Figures of one run (matplotlib, Agg): valve opening, force, deceleration vs the KOC optimum,
pressures, temperatures. Each `fig_*` returns a Figure; `write_figures` saves them as PNG."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..topics import ZERO_CELSIUS
from .reconstruct import Reconstruction

os.environ.setdefault("MPLBACKEND", "Agg")

MS = 1e3
MM = 1e3
MM2 = 1e6
KPA = 1e-3


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _new(title: str, nrows: int = 1, ncols: int = 1, size: tuple[float, float] = (8.0, 4.2)) -> tuple[Any, Any]:
    plt = _plt()
    fig, ax = plt.subplots(nrows, ncols, figsize=size)
    # fixed margins: constrained layout costs ~40 % of the save time and these layouts are known
    fig.subplots_adjust(left=0.09 if ncols == 1 else 0.075, right=0.98, bottom=0.12, top=0.9, wspace=0.25)
    fig.suptitle(title, fontsize=11)
    return fig, ax


def _t(r: Reconstruction, cols: dict[str, np.ndarray]) -> np.ndarray:
    """Time from the impact, ms."""
    impact = r.trace.impact_time if r.trace is not None else 0.0
    return (cols["t"] - impact) * MS


def _cols(r: Reconstruction) -> dict[str, np.ndarray]:
    return r.trace.columns if r.trace is not None else r.extra


def _label(r: Reconstruction) -> str:
    return f"{r.scenario.name} / {r.controller}"


def fig_valve(r: Reconstruction) -> Any:
    c = _cols(r)
    fig, ax = _new(f"Valve opening — {_label(r)}")
    t = _t(r, c)
    ax.plot(t, c["Av"] * MM2, lw=2.0, alpha=0.7, label="actual effective area $A_v$")
    if "cmd_start" in c and np.isfinite(c["cmd_start"]).any():
        ax.step(t, c["cmd_start"] * MM2, where="post", lw=1.0, ls="--", color="k",
                label="commanded (start of each step)")
    ax.axhline(r.scenario.valve.area_max * MM2, color="0.6", lw=0.8, ls=":", label="$A_{v,max}$")
    ax.set_xlabel("time from impact [ms]")
    ax.set_ylabel("valve opening [mm²]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_force(r: Reconstruction) -> Any:
    c = _cols(r)
    fig, (a1, a2) = _new(f"Absorber force — {_label(r)}", 1, 2, (10.0, 4.2))
    imp = c["t"] >= (r.trace.impact_time if r.trace else 0.0)
    a1.plot(c["u"][imp] * MM, c["F_abs"][imp], lw=1.4, label="total force $F_{abs}$")
    a1.set_xlabel("displacement u [mm]")
    a1.set_ylabel("force [N]")
    a2.plot(_t(r, c), c["F_abs"], lw=1.4, label="total force $F_{abs}$")
    a2.plot(_t(r, c), c["F_pneu"], lw=1.0, ls="--", label="pneumatic force $F_{pneu}$")
    a2.set_xlabel("time from impact [ms]")
    a2.set_ylabel("force [N]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    return fig


def fig_deceleration(r: Reconstruction) -> Any:
    c = _cols(r)
    fig, ax = _new(f"Deceleration vs KOC optimum — {_label(r)}")
    t = _t(r, c)
    ax.plot(t, -c["a"], lw=1.4, label="deceleration −a (truth)")
    ax.plot(t, -c["a_opt"], lw=1.0, ls="--", label="KOC optimum −a_opt (Eq. 30, from truth)")
    if np.isfinite(c["ctrl_a_pred"]).any():
        ax.plot(t, -c["ctrl_a_pred"], lw=0.8, ls=":", label="controller prediction −a_pred")
    plateau = r.oracle.plateau_deceleration
    if plateau is not None and math.isfinite(plateau):
        ax.axhline(plateau, color="k", lw=0.8, ls="-.", label=f"feasible optimum {plateau:.1f} m/s²")
    top = np.nanmax(np.concatenate([-c["a"], [plateau if plateau is not None and math.isfinite(plateau) else 0.0]]))
    if math.isfinite(top) and top > 0:
        ax.set_ylim(min(0.0, float(np.nanmin(-c["a"]))) * 1.1, 1.3 * top)  # a_opt grows without bound at the end
    ax.set_xlabel("time from impact [ms]")
    ax.set_ylabel("deceleration [m/s²]")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def _fig_chambers(r: Reconstruction, title: str, key: str, convert: Callable[[np.ndarray], np.ndarray],
                  ylabel: str) -> Any:
    """Both chambers' truth (solid) and sensor (dashed) of quantity `key` (p or T), converted for display."""
    c = _cols(r)
    fig, ax = _new(f"{title} — {_label(r)}")
    t = _t(r, c)
    for i in (1, 2):
        col = f"C{i - 1}"
        if f"{key}{i}" in c:
            ax.plot(t, convert(c[f"{key}{i}"]), lw=2.0, color=col, alpha=0.6,
                    label=f"${key}_{i}$ chamber {i} (truth)")
        if f"s_{key}{i}" in c and np.isfinite(c[f"s_{key}{i}"]).any():
            ax.plot(t, convert(c[f"s_{key}{i}"]), lw=0.8, ls="--", color="k" if i == 1 else "0.4",
                    label=f"${key}_{i}$ sensor")
    ax.set_xlabel("time from impact [ms]")
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return fig


def fig_pressures(r: Reconstruction) -> Any:
    return _fig_chambers(r, "Chamber pressures", "p", lambda x: x * KPA, "absolute pressure [kPa]")


def fig_temperatures(r: Reconstruction) -> Any:
    return _fig_chambers(r, "Gas temperatures", "T", lambda x: x - ZERO_CELSIUS, "temperature [°C]")


FIGURES: dict[str, tuple[Callable[[Reconstruction], Any], tuple[str, ...]]] = {
    "valve": (fig_valve, ("Av",)),
    "force": (fig_force, ("F_abs", "u")),
    "deceleration": (fig_deceleration, ("a",)),
    "pressures": (fig_pressures, ()),
    "temperatures": (fig_temperatures, ()),
}


CAPTIONS = {
    "valve": "Valve opening over time from the impact: the effective orifice area the plant applied (solid) and the "
             "controller's command at the start of each control step (dashed), against the valve's largest area "
             "A_v,max (dotted). The valve stays closed until the force reaches the KOC level, then opens to hold it.",
    "force": "Absorber force: left, the total force F_abs against the piston's displacement u (the area under it is "
             "the energy absorbed); right, the total and the pneumatic force over time from the impact. A flat top "
             "is a constant force, which is what the optimum asks for.",
    "deceleration": "Deceleration of the object (truth) against the KOC optimum a_opt (Eq. 30, computed from the "
                    "truth at each instant), the controller's own one-step prediction where it makes one, and the "
                    "feasible optimum's plateau, the lowest constant deceleration that stops the object within the "
                    "stroke (optimality ratio = peak / plateau).",
    "pressures": "Absolute pressures in both chambers: the truth (solid) and, where recorded, the sensor samples the "
                 "controller saw (dashed; noise, quantisation and saturation as the scenario sets them).",
    "temperatures": "Gas temperatures in both chambers: the truth (solid) and the temperature sensors (dashed, with "
                    "their lag), in °C.",
}
"""One caption per figure: what is drawn and how to read it (the report shows them under the figures)."""


def write_figures(r: Reconstruction, out_dir: str | Path, dpi: int = 100) -> dict[str, Path]:
    """Save every figure the recording has data for as ``<name>.png``; returns {name: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plt = _plt()
    c = _cols(r)
    written: dict[str, Path] = {}
    for name, (fn, needs) in FIGURES.items():
        if any(k not in c or not np.isfinite(c[k]).any() for k in needs) or not c.get("t", np.zeros(0)).size:
            r.notes.append(f"figure {name} skipped: no data for {', '.join(needs)}")
            continue
        fig = fn(r)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        written[name] = path
    return written
