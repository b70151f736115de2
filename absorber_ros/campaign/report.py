"""`absorber sweep-report DIR`: heatmaps over two axes per strategy, the worst runs, one HTML page.

Every cell pools the runs at its (x, y): the other axes and the seeds. A cell is hatched when any
of its runs has no reachable feasible optimum (`feasible` false) and marked ``×`` when any
bottomed. With more than one run per cell the p95 maps are drawn next to the medians.

The optimality ratio is coloured in bins (`RATIO_BINS`) so that 1.001, 1.01, 1.03 and 1.1 are four
colours however far a baseline is off; the statistics of the page pool the runs whose optimum is
reachable, and the runs whose optimum is not are counted apart.
"""

from __future__ import annotations

import base64
import html
import itertools
import json
import math
import os
import shlex
from collections import Counter
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AbsorberError
from ..scenario_file import apply_overrides, load_scenario_dict
from .spec import PASSIVE_TUNED, CampaignError
from .store import BASE_FILE, read_results, read_spec_doc

os.environ.setdefault("MPLBACKEND", "Agg")

MAPS = (
    ("optimality_ratio", "optimality ratio (peak / feasible optimum, –)", 1.0, "{:.3f}"),
    ("max_displacement", "max displacement (mm)", 1e3, "{:.1f}"),
    ("valve_total_variation", "valve total variation (mm²)", 1e6, "{:.3g}"),
)
"""The mapped summary keys, their label, the display scale and the format of a cell's value."""
STATS = {"median": lambda a: float(np.median(a)), "p95": lambda a: float(np.percentile(a, 95))}
N_WORST = 20
"""Error rows listed with their command."""
N_WORST_PER_STRATEGY = 5
"""The worst runs listed for each strategy (a poor baseline would otherwise fill the whole list)."""
ANNOTATE_CELLS = 64
"""Maps of at most this many cells carry each cell's value as text."""
RATIO_BINS = (1.001, 1.003, 1.01, 1.02, 1.03, 1.05, 1.1, 1.2, 1.5, 2.0, 3.0)
"""Edges of the optimality ratio's colour bins: below 1.001, each bin, above 3 (bottomed runs reach 10-100)."""
MIN_SPAN = {"max_displacement": 0.05}
"""The smallest colour span of a map, as a share of its largest value: 89.97 and 90.01 mm are one colour."""


def key_unit(key: str) -> str:
    """The unit of a scenario key from the dataclasses' field metadata (``impact.mass`` -> ``kg``); "" if none."""
    import dataclasses
    import typing

    from ..params import Scenario

    cls: Any = Scenario
    meta: Any = {}
    for part in key.split("."):
        if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
            return ""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        if part not in fields:
            return ""
        meta = fields[part].metadata
        tp = typing.get_type_hints(cls)[part]
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        cls = args[0] if len(args) == 1 else tp
    return str(meta.get("unit") or "")


def axis_label(key: str) -> str:
    """``impact.mass (kg)``: an axis's key with its unit."""
    unit = key_unit(key)
    return f"{key} ({unit})" if unit else key


def seeds_text(seeds: Any) -> str:
    """The spec's seeds for a reader: a range as ``0–99 (100 seeds)``, a short list as is, none as what it means."""
    if seeds is None:
        return "none (every run at the base scenario's control.seed)"
    if isinstance(seeds, int):
        return f"0–{seeds - 1} ({seeds} seeds)"
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]} ({len(seeds)} seeds)"
    return ", ".join(map(str, seeds[:8])) + (f" … ({len(seeds)} seeds)" if len(seeds) > 8 else "")


def _column(table: Any, name: str) -> list[Any]:
    return table.column(name).to_pylist() if name in table.column_names else [None] * table.num_rows


def cell_grid(table: Any, metric: str, x: str, y: str | None, xs: list[Any], ys: list[Any], strategy: str,
              stat: str = "median") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(values, infeasible, bottomed), each of shape (len(ys), len(xs)); NaN where a cell has no result."""
    return cell_grids(table, metric, x, y, xs, ys, [strategy], stat)[strategy]


def cell_grids(table: Any, metric: str, x: str, y: str | None, xs: list[Any], ys: list[Any], strategies: list[str],
               stat: str = "median") -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """`cell_grid` of each strategy, in one pass over the table's rows."""
    ny = max(len(ys), 1)
    vals: dict[str, list[list[list[float]]]] = {s: [[[] for _ in xs] for _ in range(ny)] for s in strategies}
    infeasible = {s: np.zeros((ny, len(xs)), dtype=bool) for s in strategies}
    bottomed = {s: np.zeros((ny, len(xs)), dtype=bool) for s in strategies}
    xi = {_key(v): i for i, v in enumerate(xs)}
    yi = {_key(v): i for i, v in enumerate(ys)}
    cols = zip(_column(table, "strategy"), _column(table, x), _column(table, y) if y else [None] * table.num_rows,
               _column(table, metric), _column(table, "feasible"), _column(table, "bottomed"), strict=True)
    for st, xv, yv, m, feas, bot in cols:
        if st not in vals:
            continue
        i, j = (yi.get(_key(yv)) if y else 0), xi.get(_key(xv))
        if i is None or j is None:
            continue
        if _finite(m):
            vals[st][i][j].append(float(m))
        infeasible[st][i, j] |= feas is False
        bottomed[st][i, j] |= bot is True
    f = STATS[stat]
    return {s: (np.array([[f(np.array(c)) if c else math.nan for c in row] for row in vals[s]], dtype=float),
                infeasible[s], bottomed[s]) for s in strategies}


def _finite(v: Any) -> bool:
    """Whether a cell of the table is a finite number (None, NaN, text and booleans are not values to pool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def distinct_values(values: list[Any]) -> list[Any]:
    """An axis's values once each, in order: a zip group's member may repeat a value (k 0, 2000, 0 zipped
    with c 0, 0, 40), and a map has one row or column per value."""
    return list({_key(v): v for v in values}.values())


def _key(v: Any) -> Any:
    return json.dumps(v, sort_keys=True) if isinstance(v, (list, dict)) else v


def _label(v: Any) -> str:
    if isinstance(v, float):
        return str(int(v)) if v.is_integer() and abs(v) < 1e6 else f"{v:.3g}"
    return str(v)


def _ratio_norm() -> Any:
    """The optimality ratio's colours: one per `RATIO_BINS` bin, plus one below and one above."""
    from matplotlib.colors import BoundaryNorm

    return BoundaryNorm(RATIO_BINS, ncolors=256, extend="both")


def heatmap_figure(table: Any, metric: str, label: str, scale: float, x: str, y: str | None, xs: list[Any],
                   ys: list[Any], strategies: list[str], stat: str, fmt: str = "{:.3g}") -> Any:
    """One figure: a heatmap per strategy on a shared colour scale (the ratio in `RATIO_BINS`)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PatchCollection
    from matplotlib.colors import Normalize
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import ScalarFormatter

    n = len(strategies)
    ncols = min(n, 4)
    nrows = math.ceil(n / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(max(3.3 * ncols + 1.6, 6.4), 2.7 * nrows + 1.2),
                             squeeze=False)
    by_strategy = cell_grids(table, metric, x, y, xs, ys, strategies, stat)
    grids = [by_strategy[s] for s in strategies]
    finite = np.concatenate([g[0][np.isfinite(g[0])] for g in grids] + [np.zeros(0)]) * scale
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    binned = metric == "optimality_ratio" and finite.size > 0
    single = not binned and vmax - vmin <= 1e-9 * max(abs(vmin), abs(vmax))
    if single and finite.size:  # one value everywhere: a span around it, not an offset colour bar of rounding noise
        pad = 1e-3 * max(abs(vmin), 1e-12)
        vmin, vmax = vmin - pad, vmax + pad
    widened = not binned and not single and vmax - vmin < MIN_SPAN.get(metric, 0.0) * abs(vmax)
    if widened:  # differences that do not matter get no colours of their own
        vmin = vmax - MIN_SPAN[metric] * abs(vmax)
    norm = _ratio_norm() if binned else Normalize(vmin, vmax)
    sample = max((len(fmt.format(v)) for v in finite[:256]), default=5)
    cell_pt = 3.3 * 72 * 0.78 / max(len(xs), 1)  # a panel's plotting width per column, in points
    size = min(6.0, cell_pt / (0.62 * sample + 1.0))  # a value's text fits its cell
    annotate = len(xs) * max(len(ys), 1) <= ANNOTATE_CELLS and size >= 4.0
    rotated = max((len(_label(v)) for v in xs[::max(1, math.ceil(len(xs) / 5))]), default=0) > 5  # long ticks
    im = None
    for k, (s, (grid, infeas, bot)) in enumerate(zip(strategies, grids, strict=True)):
        ax = axes[k // ncols][k % ncols]
        im = ax.imshow(grid * scale, origin="lower", aspect="auto", cmap="turbo" if binned else "viridis",
                       norm=norm, interpolation="nearest")
        if annotate:
            for (i, j), val in np.ndenumerate(grid * scale):
                if math.isfinite(val):
                    r, g, b, _ = im.cmap(norm(val))
                    light = 0.299 * r + 0.587 * g + 0.114 * b > 0.5  # black text on light cells
                    ax.text(j, i - (0.22 if bot[i, j] else 0.0), fmt.format(val), ha="center", va="center",
                            fontsize=size, color="black" if light else "white")
        if infeas.any():  # one artist a panel: a patch (and its draw) per cell took seconds on a 21 x 16 grid
            cells = [Rectangle((j - 0.5, i - 0.5), 1, 1) for i, j in zip(*np.nonzero(infeas), strict=True)]
            ax.add_collection(PatchCollection(cells, facecolor="none", edgecolor="white", hatch="///", linewidth=0),
                              autolim=False)
        if bot.any():
            i, j = np.nonzero(bot)
            ax.scatter(j, i, marker="x", color="red", s=16, linewidths=1.4, label="bottomed")
        if not finite.size:
            ax.text(0.5, 0.5, "no result\n(every run failed)", transform=ax.transAxes, ha="center", va="center",
                    fontsize=8, color="0.4")
        ax.set_title(s, fontsize=9)
        step_x = max(1, math.ceil(len(xs) / 5))
        ax.set_xticks(range(0, len(xs), step_x), [_label(v) for v in xs[::step_x]], fontsize=7,
                      rotation=30 if rotated else 0)
        if y:
            step_y = max(1, math.ceil(len(ys) / 6))
            ax.set_yticks(range(0, len(ys), step_y), [_label(v) for v in ys[::step_y]], fontsize=7)
        else:
            ax.set_yticks([])
        if k // ncols == nrows - 1 or k + ncols >= n:  # the lowest panel of each column names the x axis
            ax.set_xlabel(axis_label(x), fontsize=8)
        if k % ncols == 0 and y:
            ax.set_ylabel(axis_label(y), fontsize=8)
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].set_visible(False)
    bottom = (0.14 if nrows == 1 else 0.08) + (0.08 / nrows if rotated else 0.0)
    fig.subplots_adjust(left=0.08, right=0.86, bottom=bottom, top=0.8 if nrows == 1 else 0.88,
                        wspace=0.3, hspace=0.5)
    if im is not None and finite.size:
        cax = fig.add_axes((0.88, 0.15, 0.015, 0.7))
        if binned:
            bar = fig.colorbar(im, cax=cax, extend="both", ticks=RATIO_BINS, spacing="uniform")
            bar.ax.set_yticklabels([f"{b:g}" for b in RATIO_BINS], fontsize=7)
        else:
            above, below = float(finite.max()) > vmax, float(finite.min()) < vmin
            extend = "both" if above and below else "max" if above else "min" if below else "neither"
            bar = fig.colorbar(im, cax=cax, extend=extend)
            if single:
                bar.set_ticks([0.5 * (vmin + vmax)], labels=[fmt.format(0.5 * (vmin + vmax))])
            else:
                bar.formatter = ScalarFormatter(useOffset=False)
                bar.update_ticks()
            bar.ax.tick_params(labelsize=7)
        bar.set_label(label, fontsize=8)
    blank = any(not np.isfinite(g[0]).all() for g in grids)
    scale_note = ("one colour per bin, from below 1.001 to above 3" if binned else
                  f"values {float(finite.min()):.4g}–{float(finite.max()):.4g} on a colour scale of {vmin:.4g}–{vmax:.4g}"
                  if widened else "")
    note = "hatched: infeasible optimum, ×: bottomed" + ("; blank: no result" if blank else "") + (
        f"; {scale_note}" if scale_note else "")
    fig.suptitle(f"{label}, {stat} per cell\n({note})", fontsize=9)
    return fig


def _arg(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def reproduce_base(out: str | Path, doc: dict[str, Any]) -> str:
    """The `--scenario` of the reproduce commands: the base the spec names while it still loads to the base the
    runs had (``base_scenario`` in campaign.yaml), else this directory's copy of it (`store.BASE_FILE`): a base
    file edited, moved or named relative to another directory since the sweep would reproduce other numbers."""
    spec = doc["campaign"]
    try:
        now = apply_overrides(load_scenario_dict(spec["base"]), dict(spec.get("set") or {}))
    except (AbsorberError, OSError):
        now = None
    return spec["base"] if now == doc.get("base_scenario") else str(Path(out) / BASE_FILE)


def sim_command(doc: dict[str, Any], row: dict[str, Any], base: str | None = None) -> str:
    """The `absorber sim` command that reproduces one row exactly (`base`: its `--scenario`, `reproduce_base`;
    default the base the spec names)."""
    spec = doc["campaign"]
    sets = dict(spec.get("set") or {})
    sets.update({k: row[k] for k in spec.get("axes", {}) if k in row})
    if spec.get("seeds") is not None and row.get("seed") is not None:
        sets["control.seed"] = row["seed"]
    strategy = row["strategy"]
    tune = strategy == PASSIVE_TUNED and row.get("tuned_area") is None  # the tuning failed: reproduce it
    if strategy == PASSIVE_TUNED and not tune:
        strategy = "passive"
        sets["passive.area"] = row.get("tuned_area")
    parts = ["absorber", "tune-passive" if tune else "sim", "--scenario", spec["base"] if base is None else base]
    for k, v in sets.items():
        parts += ["--set", f"{k}={_arg(v)}"]
    parts += ["--json"] if tune else ["--controller", strategy, "--json"]
    return shlex.join(parts)


def error_runs(table: Any, doc: dict[str, Any], n: int = N_WORST, base: str | None = None) -> list[dict[str, Any]]:
    """The first `n` rows whose run failed (an `error`), each with the `command` that runs it again."""
    idx = [i for i, e in enumerate(_column(table, "error")) if e][:n]
    rows = table.take(idx).to_pylist() if idx else []
    for r in rows:
        r["command"] = sim_command(doc, r, base)
    return rows


def strategy_summary(table: Any, strategies: list[str], feasible_only: bool = True) -> list[dict[str, Any]]:
    """Per strategy over every run of the campaign: runs, errors, bottomed and infeasible counts, and the
    median, p95 and largest of each mapped key (in the maps' display units) over the runs whose optimum is
    reachable (`feasible_only`; the ratio of a run whose optimum is not reachable compares it with a force
    no valve gives), or over all runs; None where no run has a value."""
    cols = {c: _column(table, c) for c in ("strategy", "error", "bottomed", "feasible", *(m for m, *_ in MAPS))}
    out = []
    for st in strategies:
        idx = [i for i, v in enumerate(cols["strategy"]) if v == st]
        row: dict[str, Any] = {"strategy": st, "runs": len(idx), "errors": sum(bool(cols["error"][i]) for i in idx),
                               "bottomed": sum(cols["bottomed"][i] is True for i in idx),
                               "infeasible": sum(cols["feasible"][i] is False for i in idx)}
        pooled = [i for i in idx if not (feasible_only and cols["feasible"][i] is False)]
        for metric, _, scale, _ in MAPS:
            vals = np.array([v for i in pooled if _finite(v := cols[metric][i])], dtype=float) * scale
            for stat, f in (*STATS.items(), ("max", lambda a: float(np.max(a)))):
                row[f"{metric}.{stat}"] = f(vals) if vals.size else None
        out.append(row)
    return out


def worst_runs(table: Any, doc: dict[str, Any], n: int = N_WORST_PER_STRATEGY, base: str | None = None,
               feasible_only: bool = True) -> dict[str, list[dict[str, Any]]]:
    """Per strategy, its `n` rows with the highest optimality ratio (among the runs whose optimum is reachable,
    `feasible_only`), each with its `command` (`base`: as `sim_command`)."""
    ratio, strategy, feasible = (_column(table, c) for c in ("optimality_ratio", "strategy", "feasible"))
    by: dict[str, list[int]] = {}
    for i, r in enumerate(ratio):
        if _finite(r) and not (feasible_only and feasible[i] is False):
            by.setdefault(strategy[i], []).append(i)
    out: dict[str, list[dict[str, Any]]] = {}
    for st, idx in by.items():
        idx.sort(key=lambda i: -ratio[i])
        rows = table.take(idx[:n]).to_pylist()
        for r in rows:
            r["command"] = sim_command(doc, r, base)
        out[st] = rows
    return out


def write_report(out: str | Path, x: str | None = None, y: str | None = None) -> dict[str, Any]:
    """PNG maps and ``DIR/report.html``; returns ``{"html": path, "figures": {name: path}}``."""
    d = Path(out)
    doc = read_spec_doc(d)
    table = read_results(d)
    spec = doc["campaign"]
    axes: dict[str, list[Any]] = spec.get("axes") or {}
    names = list(axes)
    for opt, v in (("--x", x), ("--y", y)):
        if v is not None and v not in axes:
            raise CampaignError(opt, f"{v!r} is not an axis of this campaign; axes: {', '.join(names) or '(none)'}")
    if x is not None and x == y:
        raise CampaignError("--y", f"{y!r} is the axis on x as well; pick another")
    x = x or (names[0] if names else None)
    y = y or next((k for k in names if k != x), None)
    strategies = [s for s in spec["strategies"] if s in set(_column(table, "strategy"))]
    figures: dict[str, Path] = {}
    # staged, then put in place (`paths.StagedOutputs`): a report killed mid-write leaves the earlier one whole; a map
    # of an earlier report (other axes, or a p95 no longer drawn) that this one does not draw is removed then
    try:
        st = _staged(d, x, y, axes, table, strategies, doc, figures)
    except OSError as exc:  # putting the staged files in place (a folder in the way, the disk)
        where = Path(exc.filename2 or exc.filename or d)
        raise CampaignError("DIR", f"cannot write {where} ({exc.strerror or exc}); the results are untouched: make "
                                   f"room and rerun `absorber sweep-report {d}`") from exc
    return {"html": st.final(st.dir / "report.html"), "figures": {k: st.final(p) for k, p in figures.items()},
            "x": x, "y": y}


def _staged(d: Path, x: str | None, y: str | None, axes: dict[str, list[Any]], table: Any, strategies: list[str],
            doc: dict[str, Any], figures: dict[str, Path]) -> Any:
    """The maps and report.html of `write_report`, staged in DIR and put in place together (`paths.StagedOutputs`)."""
    from ..paths import StagedOutputs

    with StagedOutputs(d, owned=lambda n: n.startswith("map_") and n.endswith(".png"), last=("report.html",)) as st:
        if x is not None and table.num_rows and strategies:
            import matplotlib.pyplot as plt

            xs, ys = distinct_values(axes[x]), distinct_values(axes[y]) if y else []
            cells = Counter(zip(_column(table, "strategy"), map(_key, _column(table, x)),
                                map(_key, _column(table, y)) if y else itertools.repeat(None), strict=False))
            stats = ["median", "p95"] if max(cells.values()) > 1 else ["median"]
            for metric, label, scale, fmt in MAPS:
                for stat in stats:
                    fig = heatmap_figure(table, metric, label, scale, x, y, xs, ys, strategies, stat, fmt)
                    p = st.dir / f"map_{metric}_{stat}.png"
                    try:
                        _write(p, partial(fig.savefig, dpi=90), d)
                    finally:
                        plt.close(fig)
                    figures[f"{metric} ({stat})"] = p
        base = reproduce_base(d, doc)
        worst = worst_runs(table, doc, base=base)
        worst = {s: worst[s] for s in strategies if s in worst}
        n_errors = sum(1 for e in _column(table, "error") if e)
        page = _html(doc, table, x, y, figures, worst, (n_errors, error_runs(table, doc, base=base)),
                     strategy_summary(table, strategies))
        _write(st.dir / "report.html", lambda f: f.write_text(page, encoding="utf-8"), d)
    return st


def _write(path: Path, write: Callable[[Path], object], out: Path) -> None:
    """`write(path)` (into the staging folder of `out`); a file that cannot be written (a full or read-only disk) is a
    `CampaignError` naming it."""
    try:
        write(path)
    except OSError as exc:
        raise CampaignError("DIR", f"cannot write {out / path.name} ({exc.strerror or exc}); the results and the "
                                   f"earlier report are untouched: make room and rerun `absorber sweep-report {out}`"
                            ) from exc


def _caption(name: str) -> str:
    """A map's caption from its name ``metric (stat)``: what a cell is and what the marks mean."""
    metric, _, stat = name.partition(" (")
    stat = stat.rstrip(")")
    label = next((lab for m, lab, _, _ in MAPS if m == metric), metric)
    how = {"median": "the median", "p95": "the 95th percentile"}.get(stat, stat)
    bins = (" Colours in bins (edges on the colour bar) so that 1.001, 1.01, 1.03 and 1.1 differ at a glance."
            if metric == "optimality_ratio" else "")
    return (f"{label}: each cell is {how} of the runs at that (x, y), pooled over the other axes and the seeds, "
            f"one panel per strategy on one colour scale.{bins} Hatched: a cell whose feasible optimum no valve can "
            f"reach; red ×: a cell with a bottomed run.")


def _summary_html(rows: list[dict[str, Any]]) -> str:
    esc = html.escape
    stats = (*STATS, "max")
    head = "<tr><th rowspan=2>strategy</th><th rowspan=2>runs</th><th rowspan=2>errors</th><th rowspan=2>bottomed</th>" \
           "<th rowspan=2>infeasible</th>" + "".join(f"<th colspan={len(stats)}>{esc(label)}</th>"
                                                       for _, label, _, _ in MAPS) + "</tr><tr>" \
           + "".join(f"<th>{s}</th>" for _ in MAPS for s in stats) + "</tr>"

    def cell(v: Any) -> str:
        return "<td>–</td>" if v is None else f"<td>{v:.4g}</td>"

    body = "".join(
        f"<tr><td>{esc(r['strategy'])}</td><td>{r['runs']}</td><td>{r['errors']}</td><td>{r['bottomed']}</td>"
        f"<td>{r['infeasible']}</td>" + "".join(cell(r[f"{m}.{s}"]) for m, _, _, _ in MAPS for s in stats) + "</tr>"
        for r in rows)
    return f"<table>{head}{body}</table>"


def _html(doc: dict[str, Any], table: Any, x: str | None, y: str | None, figures: dict[str, Path],
          worst: dict[str, list[dict[str, Any]]], errors: tuple[int, list[dict[str, Any]]], summary: list[dict[str, Any]]
          ) -> str:
    spec = doc["campaign"]
    esc = html.escape
    axes = "".join(f"<tr><td><code>{esc(k)}</code></td><td>{esc(key_unit(k) or '–')}</td><td>{len(v)}</td>"
                   f"<td>{esc(', '.join(_label(a) for a in v[:8]))}{' …' if len(v) > 8 else ''}</td></tr>"
                   for k, v in (spec.get("axes") or {}).items())
    imgs = "".join(
        f'<figure><img alt="{esc(n)}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        f"<figcaption>{esc(_caption(n))}</figcaption></figure>" for n, p in figures.items())
    axis_cols = [k for k in (spec.get("axes") or {})]
    head = "".join(f"<th>{esc(h)}</th>" for h in ["run", *axis_cols, "strategy", "seed", "ratio", "bottomed",
                                                   "command"])
    body = "".join(
        "<tr>" + "".join(f"<td>{esc(_label(r.get(c)))}</td>" for c in ["run", *axis_cols, "strategy", "seed"])
        + f"<td>{r['optimality_ratio']:.4f}</td><td>{r.get('bottomed')}</td>"
        f"<td><code>{esc(r['command'])}</code></td></tr>" for rows in worst.values() for r in rows)
    err = ""
    n_errors, failed = errors
    if n_errors:
        cols = ["run", *axis_cols, "strategy", "seed"]
        rows = "".join("<tr>" + "".join(f"<td>{esc(_label(r.get(c)))}</td>" for c in cols)
                       + f"<td>{esc(str(r['error']))}</td><td><code>{esc(r['command'])}</code></td></tr>"
                       for r in failed)
        shown = f", the first {len(failed)}" if len(failed) < n_errors else ""
        err = (f"<h2>Errors ({n_errors} runs{shown})</h2><table><tr>"
               + "".join(f"<th>{esc(h)}</th>" for h in [*cols, "error", "command"]) + f"</tr>{rows}</table>")
    pooled = ", ".join(k for k in axis_cols if k not in (x, y)) or "none"
    if x is None:
        maps = "<h2>Maps</h2><p>This campaign has no axes, so there is nothing to map: the table above is its result.</p>"
    else:
        maps = (f"<h2>Maps: x = <code>{esc(x)}</code>, y = <code>{esc(str(y))}</code></h2>\n"
                f"<p>Each cell pools the runs at its (x, y): other axes ({esc(pooled)}) and seeds.</p>\n{imgs}")
    return f"""<!doctype html><html><head><meta charset="utf-8"><title>absorber sweep — {esc(doc.get('name', ''))}</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:1em auto;padding:0 2em;color:#222}}
table{{border-collapse:collapse;margin:.5em 0;display:block;max-width:100%;overflow-x:auto}}td,th{{border:1px solid #ccc;padding:2px 6px;font-size:12px}}
figure{{margin:1em 0}}img{{max-width:100%}}figcaption{{font-size:13px;color:#444;max-width:60em}}
code{{font-size:11px}}</style></head><body>
<h1>Campaign {esc(str(doc.get('name', '')))}</h1>
<p>{esc(str(spec.get('description') or ''))}</p>
<p>{table.num_rows} of {doc.get('runs')} runs, {n_errors} errors; base <code>{esc(spec['base'])}</code>;
strategies {esc(', '.join(spec['strategies']))}; seeds {esc(seeds_text(spec.get('seeds')))}; absorber_ros {esc(str(doc.get('version')))}.</p>
<table><tr><th>axis</th><th>unit</th><th>values</th><th></th></tr>{axes}</table>
<h2>Per strategy, over all its runs</h2>
<p>Median, p95 and largest over the runs whose feasible optimum is reachable; the runs whose optimum is not
reachable (light, slow impacts no valve limited to its largest area can stop at the constant force) are counted in
<i>infeasible</i> and left out of the statistics, bottomed runs are counted over all.</p>
{_summary_html(summary)}
{maps}
<h2>The worst runs of each strategy (highest optimality ratio, at most {N_WORST_PER_STRATEGY} each, optimum reachable)</h2>
<p>Each command reproduces its run exactly.</p>
<table><tr>{head}</tr>{body}</table>
{err}
</body></html>"""
