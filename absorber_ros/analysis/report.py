"""The one-page HTML report: what was run, the summary, the recording's health, the figures (inline)."""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

from ..summary import label_of, shown
from .reconstruct import Reconstruction

_ROWS = ("peak_deceleration", "feasible_optimum_deceleration", "optimality_ratio", "max_displacement",
         "stroke_used", "stop_time", "bottomed", "energy_absorbed_fraction", "tracking_rms", "plateau_flatness",
         "valve_switches", "rebound_velocity")
"""The summary keys the report's table shows; labels, units and formats come from `absorber_ros.summary`."""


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
        f'<figure><img alt="{n}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        f"<figcaption>{n}</figcaption></figure>" for n, p in figures.items())
    run = r.recording.run_metadata()
    settings = {k: v for k, v in run.items() if k != "scenario"}
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>absorber run — {html.escape(r.scenario.name)}</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:1em auto;color:#222}}
table{{border-collapse:collapse;margin:.5em 0}}td,th{{border:1px solid #ccc;padding:2px 8px;font-size:13px}}
.warn{{background:#fff3cd;border:1px solid #e0c060;padding:.4em 1em}}figure{{display:inline-block;margin:4px}}
img{{max-width:540px}}.cols{{display:flex;gap:2em;flex-wrap:wrap}}pre{{font-size:11px;max-height:14em;overflow:auto;background:#f6f6f6}}</style>
</head><body>
<h1>Shock-absorber run: {html.escape(r.scenario.name)} / {html.escape(r.controller)}</h1>
<p>{html.escape(r.scenario.description or "")} — seed {html.escape(str(m.get("seed", r.scenario.control.seed)))},
absorber_ros {html.escape(str(run.get("version", "?")))}; reconstructed from <code>{html.escape(rec["file"])}</code>
({rec["size_bytes"]} bytes, {"complete" if rec["complete"] else "INCOMPLETE"}).</p>
{warn}
<div class="cols"><div><h2>Summary</h2><table><tr><th>metric</th><th>value</th><th>unit</th></tr>{rows}</table></div>
<div><h2>Recorded messages</h2><table><tr><th>topic</th><th>messages</th></tr>{counts}</table></div></div>
<h2>Figures</h2>{imgs}
<h2>How it was made</h2><pre>{html.escape(json.dumps(settings, indent=1, default=str))}</pre>
</body></html>"""
    out = Path(path)
    out.write_text(page, encoding="utf-8")
    return out
