"""Wiring the recorder into `absorber run` and the launch file (no rclpy): its arguments and the counts merge.

`recorder_arguments` is what is recorded, for `absorber run` (`launcher.recorder_process`) and the launch
file alike. The launcher starts ``python -m absorber_ros.ros.recorder`` before the plant (which waits for it as
an extra subscriber), stops it after the plant wrote ``summary.json``; the recorder then stores that
summary in the ``absorber_result`` record and writes ``recording.json`` (counts), which
`add_recording` merges into the run's summary.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RECORDING = "run.mcap"
COUNTS = "recording.json"
METADATA = "run_metadata.json"


def recorder_arguments(cfg: Any, out: Path, started_by: str) -> list[str]:
    """The recorder's command-line options for run config `cfg` writing into `out` (its metadata file
    written there first): what is recorded, the same for `absorber run` and the launch file."""
    from .provenance import run_metadata
    from .scenario_file import load_scenario, parse_overrides

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = load_scenario(str(cfg.scenario), parse_overrides(list(cfg.overrides)))
    from .topics import check_namespace

    meta = run_metadata(s, cfg.controller, overrides=list(cfg.overrides), timing=cfg.timing,
                        real_time_factor=cfg.real_time_factor, started_by=started_by,
                        namespace=check_namespace(str(getattr(cfg, "namespace", "absorber"))))
    (out / METADATA).write_text(json.dumps(meta, indent=1, default=str))
    (out / COUNTS).unlink(missing_ok=True)
    return ["--out", str(out / RECORDING), "--metadata-json", str(out / METADATA), "--result-json",
            str(out / "summary.json"), "--counts-json", str(out / COUNTS), "--namespace",
            str(getattr(cfg, "namespace", "absorber"))]


def add_recording(summary: dict[str, Any], out: Path) -> dict[str, Any]:
    """Merge the recorder's counts into the run summary (``recorded_counts``, ``published_counts``, ...)."""
    f = Path(out) / COUNTS
    if not f.exists():
        summary["recording"] = {"file": None, "error": f"the recorder wrote no {COUNTS}"}
        return summary
    doc = json.loads(f.read_text())
    summary["recorded_counts"] = doc.get("recorded_counts")
    summary["published_counts"] = doc.get("published_counts_seen")
    summary["recording"] = {"file": doc.get("file"), "size_bytes": doc.get("size_bytes"),
                            "messages": doc.get("messages"), "lost": doc.get("lost"),
                            "complete": doc.get("complete", True), "missing": doc.get("missing") or {},
                            "recorder_cpu_s": doc.get("recorder_cpu_s")}
    return summary


def recording_problem(summary: dict[str, Any]) -> str | None:
    """Why the run's recording is not whole (``recording.complete`` false), in one line; None if it is."""
    rec = summary.get("recording") or {}
    if not rec.get("file") or rec.get("complete", True):
        return None
    lost = rec.get("lost") or {}
    missing = rec.get("missing") or {}
    parts = []
    for t, n in sorted(lost.items()):
        gaps = missing.get(t) or []
        shown = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in gaps[:3]) + (" ..." if len(gaps) > 3 else "")
        parts.append(f"{t} lacks {n}" + (f" (publisher sequence {shown})" if shown else ""))
    return ("the recording is incomplete (the recorder fell behind for longer than the publishers keep "
            f"messages, or stopped): {'; '.join(parts)}")


def recording_line(summary: dict[str, Any]) -> str:
    """One line for the text summary: recorded vs published messages and the file."""
    rec = summary.get("recording") or {}
    if not rec.get("file"):
        return f"  recording              none ({rec.get('error', 'not recorded')})"
    recorded = summary.get("recorded_counts") or {}
    published = summary.get("published_counts") or {}
    pub = sum(n for n in published.values() if n is not None)
    rec_known = sum(recorded.get(t, 0) for t, n in published.items() if n is not None)
    lost = rec.get("lost") or {}
    return (f"  recorded               {sum(recorded.values())} messages on {len(recorded)} topics "
            f"(published {pub}, recorded of those {rec_known}, lost {sum(lost.values())}) -> {rec['file']}")
