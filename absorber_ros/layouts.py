"""The Foxglove layouts shipped in ``foxglove/`` (one for a live run, one for a recording), generated here.

    python -m absorber_ros.layouts        # rewrites foxglove/absorber_live.json and foxglove/absorber_recording.json
    python -m absorber_ros.layouts --render RUN.mcap OUT.png     # the panels drawn from a recording (matplotlib)

The message paths come from the contract (`topics.TOPICS`, the named vectors `TRUTH_FIELDS` and
`SIGNAL_FIELDS`), so a layout cannot name a field the nodes do not publish; tests/test_live_layouts.py checks
every path against msgs_doc and the message definitions, and that the files are what this module writes.
Panels (units in the titles): deceleration against the KOC target and the feasible optimum, both chamber
pressures, the valve command against the actual opening, displacement, velocity, the gas temperatures, the
diagnostics and the run's parameters (the live server's ``/absorber/live/run``, `absorber_ros.live`).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from .topics import NS, SIGNAL_FIELDS, TRUTH_FIELDS

RUN_INFO = f"{NS}/live/run"
KINDS = ("live", "recording")
LIVE_WINDOW_S = 0.05
"""The live plots follow the newest 50 ms of simulated time (an impact lasts ~35 ms)."""

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#7f7f7f")


def truth(name: str) -> str:
    return f"{NS}/truth.position[{TRUTH_FIELDS.index(name)}]"


def signal(name: str) -> str:
    return f"{NS}/controller/signals.position[{SIGNAL_FIELDS.index(name)}]"


PLOTS: tuple[tuple[str, str, tuple[tuple[str, str], ...]], ...] = (
    ("decel", "Deceleration vs KOC target and feasible optimum (acceleration, m/s²)", (
        (f"{NS}/sensors/acceleration.accel.linear.x", "a measured"),
        (truth("a"), "a truth"),
        (signal("a_opt"), "KOC target a_opt (Eq. 30)"),
        (f"{RUN_INFO}.feasible_optimum_acceleration", "feasible optimum (plateau)"),
        (signal("a_pred"), "predicted a_pred"),
    )),
    ("pressure", "Chamber pressures (Pa)", (
        (f"{NS}/sensors/p1.fluid_pressure", "p1 chamber 1 (downstream)"),
        (f"{NS}/sensors/p2.fluid_pressure", "p2 chamber 2 (upstream)"),
    )),
    ("valve", "Valve: command vs actual opening (m²)", (
        (f"{NS}/valve/command.points[0].positions[0]", "command (first point of the step)"),
        (f"{NS}/valve/actual.position[0]", "actual opening (after the actuator)"),
    )),
    ("displacement", "Piston displacement u (m)", (
        (f"{NS}/sensors/displacement.position[0]", "u measured"),
        (truth("u"), "u truth"),
    )),
    ("velocity", "Piston velocity v (m/s)", ((truth("v"), "v truth"),)),
    ("temperature", "Gas temperatures (°C)", (
        (f"{NS}/sensors/T1.temperature", "T1 chamber 1"),
        (f"{NS}/sensors/T2.temperature", "T2 chamber 2"),
    )),
)
"""(panel key, title, ((message path, label), ...)) for every Plot panel."""


def _plot(title: str, series: tuple[tuple[str, str], ...], kind: str) -> dict[str, Any]:
    cfg: dict[str, Any] = {
        "title": title,
        "paths": [{"value": path, "label": label, "enabled": True, "timestampMethod": "receiveTime",
                   "color": COLORS[i % len(COLORS)], "showLine": True} for i, (path, label) in enumerate(series)],
        "showLegend": True, "legendDisplay": "top", "showPlotValuesInLegend": True,
        "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True, "xAxisVal": "timestamp",
        "sidebarDimension": 240,
    }
    if kind == "live":
        cfg["followingViewWidth"] = LIVE_WINDOW_S
    return cfg


def layout(kind: str) -> dict[str, Any]:
    """The layout document for `kind` (``live`` or ``recording``), as Foxglove's "Import layout" reads it."""
    if kind not in KINDS:
        raise ValueError(f"layout kind {kind!r} is not one of {', '.join(KINDS)}")
    config: dict[str, Any] = {f"Plot!{key}": _plot(title, series, kind) for key, title, series in PLOTS}
    config["DiagnosticSummary!diag"] = {"topicToRender": "/diagnostics", "pinnedIds": [], "hardwareIdFilter": "",
                                        "sortByLevel": True}
    config["RawMessages!run"] = {"topicPath": RUN_INFO, "diffEnabled": False, "diffMethod": "custom",
                                 "diffTopicPath": "", "showFullMessageForDiff": False, "expansion": "all"}

    def col(*keys: str) -> Any:
        """Equal rows: the first panel over the rest, recursively."""
        if len(keys) == 1:
            return keys[0]
        return {"first": keys[0], "second": col(*keys[1:]), "direction": "column",
                "splitPercentage": round(100 / len(keys), 2)}

    left = col("Plot!decel", "Plot!pressure", "Plot!valve")
    middle = col("Plot!displacement", "Plot!velocity", "Plot!temperature")
    right = {"first": "DiagnosticSummary!diag", "second": "RawMessages!run", "direction": "column",
             "splitPercentage": 50}
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 0.01 if kind == "recording" else 1.0},  # slow motion for a 35 ms impact
        "layout": {"first": left, "second": {"first": middle, "second": right, "direction": "row",
                                             "splitPercentage": 62},
                   "direction": "row", "splitPercentage": 38},
    }


def paths(doc: dict[str, Any]) -> list[str]:
    """Every topic or message path a layout names (Plot series, the diagnostics topic, raw-message topics)."""
    out = []
    for key, cfg in doc["configById"].items():
        if key.startswith("Plot!"):
            out += [p["value"] for p in cfg["paths"]]
        elif key.startswith("DiagnosticSummary!"):
            out.append(cfg["topicToRender"])
        elif key.startswith("RawMessages!"):
            out.append(cfg["topicPath"])
    return out


def file_for(kind: str, root: Path | None = None) -> Path:
    return (root or Path(__file__).resolve().parent.parent) / "foxglove" / f"absorber_{kind}.json"


def text(kind: str) -> str:
    return json.dumps(layout(kind), indent=2, ensure_ascii=False) + "\n"


_STEP = re.compile(r"\.([A-Za-z_]\w*)|\[(\d+)\]")


def value_at(msg: Any, steps: str) -> Any:
    """The value message path `steps` (``.accel.linear.x``, ``.position[2]``) names in a decoded message."""
    for m in _STEP.finditer(steps):
        msg = getattr(msg, m.group(1)) if m.group(1) else msg[int(m.group(2))]
    return msg


def render(mcap: str | Path, out: str | Path) -> Path:
    """The layout's panels drawn with matplotlib from a recording (the README's picture): every Plot panel with
    its own message paths, the diagnostics as the last status per name, the run's parameters as text.

    A reproduction, not Foxglove itself: the same series, titles and arrangement, from the same messages."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .recording import open_recording

    rec = open_recording(mcap)
    meta = rec.run_metadata()
    plateau = (meta.get("oracle") or {}).get("plateau_deceleration")
    fig = plt.figure(figsize=(16, 9), dpi=100)
    grid = fig.add_gridspec(3, 3, width_ratios=(38, 38, 24), hspace=0.45, wspace=0.22)
    cells = [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (2, 1)]
    t0 = min((m.log_time for msgs in rec.messages.values() for m in msgs), default=0)
    for (_, title, series), (r, c) in zip(PLOTS, cells, strict=True):
        ax = fig.add_subplot(grid[r, c])
        for i, (path, label) in enumerate(series):
            topic, _, rest = path.partition(".")
            if topic == RUN_INFO:
                if isinstance(plateau, (int, float)):
                    ax.axhline(-plateau, color=COLORS[i % len(COLORS)], lw=1.0, ls="--", label=label)
                continue
            if topic not in rec.topics:
                continue
            pts = [((t - t0) * 1e-6, float(value_at(msg, "." + rest))) for t, msg in rec.decoded(topic)]
            if pts:
                ax.plot(*zip(*pts, strict=True), color=COLORS[i % len(COLORS)], lw=1.0, label=label)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("simulated time (ms)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    diag = fig.add_subplot(grid[0:2, 2])
    diag.axis("off")
    last: dict[str, tuple[int, str]] = {}
    if "/diagnostics" in rec.topics:
        for _, msg in rec.decoded("/diagnostics"):
            for st in msg.status:
                last[st.name] = (int(st.level), st.message)
    names = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
    lines = [f"{names.get(lv, lv)}  {n}: {m}" for n, (lv, m) in sorted(last.items())]
    diag.set_title("Diagnostics (/diagnostics, last per name)", fontsize=9, loc="left")
    diag.text(0, 1, "\n".join(lines) or "none", va="top", fontsize=7, family="monospace", wrap=True)
    run = fig.add_subplot(grid[2, 2])
    run.axis("off")
    run.set_title(f"Run parameters ({RUN_INFO})", fontsize=9, loc="left")
    info = [f"scenario       {meta.get('scenario_name')}", f"controller     {meta.get('controller')}",
            f"timing         {meta.get('timing')}",
            f"feasible opt.  {plateau:.1f} m/s²" if isinstance(plateau, (int, float)) else "feasible opt.  —"]
    run.text(0, 1, "\n".join(info), va="top", fontsize=8, family="monospace")
    fig.suptitle(f"foxglove/absorber_recording.json, reproduced from {Path(str(mcap)).name} (matplotlib)", fontsize=10)
    out = Path(out)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


if __name__ == "__main__":  # pragma: no cover
    import sys

    if sys.argv[1:2] == ["--render"]:
        print(render(sys.argv[2], sys.argv[3]))
        sys.exit(0)
    for k in KINDS:
        f = file_for(k)
        f.parent.mkdir(exist_ok=True)
        f.write_text(text(k))
        print(f)
