"""The Foxglove layouts shipped in ``foxglove/`` (one for a live run, one for a recording), generated here.

    python -m absorber_ros.layouts        # rewrites foxglove/absorber_live.json and foxglove/absorber_recording.json

The message paths come from the contract (`topics.TOPICS`, the named vectors `TRUTH_FIELDS` and
`SIGNAL_FIELDS`), so a layout cannot name a field the nodes do not publish; tests/test_live_layouts.py checks
every path against msgs_doc and the message definitions, and that the files are what this module writes.
Panels (units in the titles): deceleration against the KOC target and the feasible optimum, both chamber
pressures, the valve command against the actual opening, displacement, velocity, the gas temperatures, the
diagnostics and the run's parameters (the live server's ``/absorber/live/run``, `absorber_ros.live`).
"""

from __future__ import annotations

import json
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


if __name__ == "__main__":  # pragma: no cover
    for k in KINDS:
        f = file_for(k)
        f.parent.mkdir(exist_ok=True)
        f.write_text(text(k))
        print(f)
