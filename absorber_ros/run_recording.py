"""Wiring the recorder into `absorber run` (no rclpy): the recorder process spec and the counts merge.

The launcher starts ``python -m absorber_ros.ros.recorder`` before the plant (which waits for it as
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


def recorder_process(cfg: Any, out: Path) -> Any:
    """The launcher `ProcessSpec` of the recorder for run config `cfg` writing into `out`."""
    from .launcher import ProcessSpec
    from .params import load_scenario, parse_overrides
    from .runinfo import run_metadata

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    s = load_scenario(str(cfg.scenario), parse_overrides(list(cfg.overrides)))
    from .topics import check_namespace

    meta = run_metadata(s, cfg.controller, overrides=list(cfg.overrides), timing=cfg.timing,
                        real_time_factor=cfg.real_time_factor, started_by="absorber run",
                        namespace=check_namespace(str(getattr(cfg, "namespace", "absorber"))))
    (out / METADATA).write_text(json.dumps(meta, indent=1, default=str))
    for f in (COUNTS,):
        (out / f).unlink(missing_ok=True)
    argv = (cfg.python, "-m", "absorber_ros.ros.recorder", "--out", str(out / RECORDING),
            "--metadata-json", str(out / METADATA), "--result-json", str(out / "summary.json"),
            "--counts-json", str(out / COUNTS), "--namespace", str(getattr(cfg, "namespace", "absorber")))
    return ProcessSpec("recorder", argv, subscribes_all=True)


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
                            "recorder_cpu_s": doc.get("recorder_cpu_s")}
    return summary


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
