"""The one-page HTML report: what was run, the summary, the recording's health, the figures (inline)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

from ..summary import label_of, shown
from .figures import CAPTIONS
from .reconstruct import Reconstruction

_ROWS = ("peak_deceleration", "feasible_optimum_deceleration", "optimality_ratio", "max_displacement",
         "stroke_used", "stop_time", "bottomed", "energy_absorbed_fraction", "tracking_rms", "plateau_flatness",
         "valve_switches", "rebound_velocity")
"""The summary keys the report's table shows; labels, units and formats come from `absorber_ros.summary`."""


_RUN_ROWS = (("scenario_name", "scenario"), ("controller", "controller"), ("seed", "control seed"),
             ("timing", "timing mode"), ("real_time_factor", "real-time factor"), ("started_by", "started by"),
             ("overrides", "overrides (--set)"), ("created_utc", "recorded at (UTC)"), ("version", "absorber_ros"))
"""The run's own settings the report lists first, with their labels."""
_ORACLE_UNITS = {"plateau_deceleration": "m/s²", "switch_time": "s", "switch_displacement": "m",
                 "switch_velocity": "m/s"}


def _value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return ", ".join(map(_value, v)) or "none"
    return "—" if v is None else str(v)


def flatten(d: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """A nested mapping as (dotted key, value) rows, in order: ``{"a": {"b": 1}}`` -> ``[("a.b", 1)]``."""
    if not isinstance(d, dict):
        return [(prefix, d)]
    rows: list[tuple[str, Any]] = []
    for k, v in d.items():
        rows += flatten(v, f"{prefix}.{k}" if prefix else str(k))
    return rows


def settings_html(run: dict[str, Any]) -> str:
    """The run's settings as tables a person reads (the run, the feasible optimum, the controller's settings),
    with the raw JSON folded away below them."""
    esc = html.escape
    main = "".join(f"<tr><th>{esc(label)}</th><td>{esc(_value(run[k]))}</td></tr>" for k, label in _RUN_ROWS
                   if k in run)
    oracle = "".join(f"<tr><th>{esc(k)}</th><td>{esc(_value(v))} {_ORACLE_UNITS.get(k, '')}</td></tr>"
                     for k, v in flatten(run.get("oracle") or {}))
    ctrl = "".join(f"<tr><td><code>{esc(k)}</code></td><td>{esc(_value(v))}</td></tr>"
                   for k, v in flatten(run.get("controller_settings") or {}))
    raw = html.escape(json.dumps({k: v for k, v in run.items() if k != "scenario"}, indent=1, default=str))
    return (f'<div class="cols"><div><h3>Run</h3><table>{main}</table></div>'
            + (f"<div><h3>Feasible optimum</h3><table>{oracle}</table></div>" if oracle else "")
            + "</div>"
            + (f"<details><summary>Controller settings ({ctrl.count('<tr>')} values, SI units)</summary>"
               f"<table>{ctrl}</table></details>" if ctrl else "")
            + f'<details id="raw"><summary>Raw settings (JSON, as recorded in the <code>absorber_run</code> '
              f"record)</summary><pre>{raw}</pre></details>")


def write_report(r: Reconstruction, figures: dict[str, Path], path: str | Path) -> Path:
    """One self-contained HTML page (figures embedded as PNG data URIs)."""
    m = r.summary or {}
    rows = "".join(f"<tr><td>{html.escape(label_of(k)[0])}</td><td>{html.escape(shown(k, m.get(k)))}</td>"
                   f"<td>{html.escape(label_of(k)[1])}</td></tr>" for k in _ROWS if k in m)
    rec = r.recording_info()
    counts = "".join(f"<tr><td><code>{html.escape(t)}</code></td><td>{n}</td></tr>"
                     for t, n in sorted(rec["recorded_counts"].items()))
    warn = ""
    if r.partial or r.notes:
        why = r.incomplete_reason
        malformed = [f"skipped {n} malformed message(s) on {t}" for t, n in rec["malformed_messages"].items()]
        items = "".join(f"<li>{html.escape(x)}</li>" for x in [
            *([f"the run did not complete: {why}"] if why else []), *r.notes, *malformed,
            *(f"missing: {x}" for x in r.missing)])
        warn = f'<div class="warn"><b>Partial analysis</b><ul>{items}</ul></div>'
    imgs = "".join(
        f'<figure id="fig-{html.escape(n)}"><img alt="{html.escape(n)}" '
        f'src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        f"<figcaption><b>{html.escape(n.capitalize())}.</b> {html.escape(CAPTIONS.get(n, ''))}</figcaption></figure>"
        for n, p in figures.items())
    run = r.recording.run_metadata()
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>absorber run — {html.escape(r.scenario.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 2em;color:#222}}
table{{border-collapse:collapse;margin:.5em 0;display:block;max-width:100%;overflow-x:auto}}td,th{{border:1px solid #ccc;padding:2px 8px;font-size:13px;text-align:left}}
.warn{{background:#fff3cd;border:1px solid #e0c060;padding:.4em 1em}}figure{{display:block;margin:1.5em 0}}
img{{display:block;max-width:100%}}figcaption{{font-size:14px;color:#444;max-width:60em;margin-top:.3em}}
.cols{{display:flex;gap:2em;flex-wrap:wrap}}details{{margin:.5em 0}}summary{{cursor:pointer;color:#0645ad}}
pre{{font-size:11px;max-height:30em;overflow:auto;background:#f6f6f6}}</style>
</head><body>
<h1>Shock-absorber run: {html.escape(r.scenario.name)} / {html.escape(r.controller)}</h1>
<p>{html.escape(r.scenario.description or "")} — seed {html.escape(str(m.get("seed", r.scenario.control.seed)))},
absorber_ros {html.escape(str(run.get("version", "?")))}; reconstructed from <code>{html.escape(rec["file"])}</code>
({rec["size_bytes"]} bytes, {"complete" if rec["complete"] else "INCOMPLETE"}).</p>
{warn}
<div class="cols"><div><h2>Summary</h2><table><tr><th>metric</th><th>value</th><th>unit</th></tr>{rows}</table></div>
<div><h2>Recorded messages</h2><table><tr><th>topic</th><th>messages</th></tr>{counts}</table></div></div>
<h2>Figures</h2>{imgs}
<h2>How it was made</h2>{settings_html(run)}
</body></html>"""
    out = Path(path)
    out.write_text(page, encoding="utf-8")
    return out
