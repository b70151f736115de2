"""`absorber analyze RUN.mcap [--json] [--out DIR] [--recover FIXED.mcap]`: the run from its recording alone.

Exit status: 0 = complete recording, full analysis; 3 = analysed as far as possible (truncated
file or missing topics; stderr says what is missing); 2 = not analysable (not MCAP, foreign MCAP,
damaged header), with a message saying what, where and what to do.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

PARTIAL_EXIT = 3


def register(sub: Any) -> None:
    p = sub.add_parser("analyze", help="summary, figures and HTML report of a recorded run (.mcap)")
    p.add_argument("mcap", metavar="RUN.mcap", help="a recording of `absorber run` or `absorber record`")
    p.add_argument("--json", action="store_true", help="print one JSON object (the live run's keys + `recording`)")
    p.add_argument("--out", metavar="DIR", help="write the figures (PNG), report.html and summary.json here")
    p.add_argument("--recover", metavar="FIXED.mcap",
                   help="first copy the completed chunks of a damaged file into a complete MCAP, then analyse that")
    p.add_argument("--scenario", help="scenario to assume if the recording stores none (name or YAML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override for --scenario (repeatable)")
    p.set_defaults(func=cmd_analyze)


def cmd_analyze(args: argparse.Namespace) -> int:
    from ..analysis.reconstruct import reconstruct
    from ..cli import json_clean, print_summary
    from ..recording import open_recording, recover
    from .paths import check_output_dir, check_output_file

    t0 = time.perf_counter()
    path = args.mcap
    if args.out:
        check_output_dir(args.out, "--out")
    if args.recover:
        check_output_file(args.recover, "--recover", distinct_from=path)
        Path(args.recover).parent.mkdir(parents=True, exist_ok=True)
        counts = recover(path, args.recover)
        print(f"absorber analyze: recovered {sum(counts.values())} messages on {len(counts)} topics "
              f"-> {args.recover}", file=sys.stderr)
        path = args.recover
    rec = open_recording(path)
    fallback = None
    if args.scenario:
        from ..params import load_scenario, parse_overrides

        fallback = load_scenario(args.scenario, parse_overrides(args.overrides))
    r = reconstruct(rec, fallback)
    info = r.recording_info()
    if r.summary is not None:
        out = dict(r.summary)
        if args.json:
            out["recording"] = info
        print_summary(out, args.json)
    elif args.json:
        print(json.dumps(json_clean({"scenario": r.scenario.name, "controller": r.controller, "recording": info}),
                         indent=2))
    written: dict[str, Any] = {}
    if args.out:
        from ..analysis.figures import write_figures
        from ..analysis.report import write_report

        figs = write_figures(r, args.out)
        rep = write_report(r, figs, Path(args.out) / "report.html")
        summ = Path(args.out) / "summary.json"
        summ.write_text(json.dumps(json_clean({**(r.summary or {}), "recording": info}), indent=2))
        written = {"figures": [str(p) for p in figs.values()], "report": str(rep), "summary": str(summ)}
        print(f"absorber analyze: wrote {len(figs)} figures, {rep} and {summ}", file=sys.stderr)
    for note in r.notes:
        print(f"absorber analyze: note: {note}", file=sys.stderr)
    if r.missing:
        print("absorber analyze: missing from the recording: " + "; ".join(r.missing), file=sys.stderr)
    if not rec.complete:
        print(f"absorber analyze: {rec.problem}", file=sys.stderr)
    if args.out:
        print(f"absorber analyze: {time.perf_counter() - t0:.3f} s; {json.dumps(written)}", file=sys.stderr)
    return PARTIAL_EXIT if r.partial else 0
