"""`absorber analyze RUN.mcap [--json] [--out DIR] [--recover FIXED.mcap]`: the run from its recording alone.

Exit status: 0 = complete recording of a completed run, full analysis; 3 = analysed as far as
possible: the run did not complete (killed, aborted, reset, no final result record: ``complete:
false`` and ``incomplete_reason``), or the file is truncated or damaged, topics are missing, or
malformed messages were skipped (stderr says which); 2 = not analysable (not MCAP, foreign MCAP,
damaged header, bad output path), with a message saying what, where and what to do.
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
    p.add_argument("--namespace", metavar="NS", help="the rig to read in a file that holds several (default: the "
                   "namespace the recording names, or the only one it holds)")
    p.add_argument("--scenario", help="scenario to assume if the recording stores none (name or YAML)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override for --scenario (repeatable)")
    p.set_defaults(func=cmd_analyze)


def cmd_analyze(args: argparse.Namespace) -> int:
    from ..paths import check_output_dir, check_output_file
    from ..recording import open_recording

    t0 = time.perf_counter()
    if args.out:
        check_output_dir(args.out, "--out")
    if args.recover:
        check_output_file(args.recover, "--recover", distinct_from=args.mcap)
    fallback = None
    if args.scenario:
        from .common import load_cli_scenario

        fallback = load_cli_scenario(args.scenario, args.overrides)
    path = _recover(args.mcap, args.recover) if args.recover else args.mcap
    rec = open_recording(path)
    from ..analysis.reconstruct import reconstruct

    r = reconstruct(rec, fallback, args.namespace)
    info = r.recording_info()
    why = r.incomplete_reason
    _print(r, info, why, args.json)
    written = _write_outputs(r, info, why, args.out) if args.out else {}
    _explain(r, rec, why)
    if args.out:
        print(f"absorber analyze: {time.perf_counter() - t0:.3f} s; {json.dumps(written)}", file=sys.stderr)
    return PARTIAL_EXIT if r.partial else 0


def _recover(src: str, dst: str) -> str:
    from ..recording import recover

    Path(dst).parent.mkdir(parents=True, exist_ok=True)
    counts = recover(src, dst)
    print(f"absorber analyze: recovered {sum(counts.values())} messages on {len(counts)} topics -> {dst}",
          file=sys.stderr)
    return dst


def _completion(why: str | None) -> dict[str, Any]:
    return {"complete": why is None, **({"incomplete_reason": why} if why else {})}


def _print(r: Any, info: dict[str, Any], why: str | None, as_json: bool) -> None:
    from .common import json_clean, print_summary

    if r.summary is not None:
        out = dict(r.summary)
        out["complete"] = why is None  # the live summary's own `complete` said how the run looked while it ran
        if as_json:
            out.update(_completion(why), recording=info)
        print_summary(out, as_json)
        if why and not as_json:
            print(f"  INCOMPLETE RUN         {why}")
    elif as_json:
        print(json.dumps(json_clean({"scenario": r.scenario.name, "controller": r.controller, **_completion(why),
                                     "recording": info}), indent=2))


ANALYZE_OWNS = ("report.html", "summary.json")
"""What `analyze --out` writes besides its figures (`analysis.figures.FIGURES`, ``<name>.png``); written last."""


def _write_outputs(r: Any, info: dict[str, Any], why: str | None, out_dir: str) -> dict[str, Any]:
    """Figures, report.html and summary.json, staged and put in place together (`paths.StagedOutputs`): a kill or a
    full disk mid-write leaves DIR's earlier report whole."""
    from ..analysis.figures import FIGURES, write_figures
    from ..analysis.report import write_report
    from ..paths import StagedOutputs
    from .common import json_clean

    owns = {f"{name}.png" for name in FIGURES} | set(ANALYZE_OWNS)  # an earlier analysis' figure this one skips goes
    with StagedOutputs(out_dir, owned=owns.__contains__, last=ANALYZE_OWNS) as st:
        figs = write_figures(r, st.dir)
        write_report(r, figs, st.dir / "report.html")
        (st.dir / "summary.json").write_text(json.dumps(json_clean({**(r.summary or {}), **_completion(why),
                                                                    "recording": info}), indent=2))
    rep, summ = st.final(st.dir / "report.html"), st.final(st.dir / "summary.json")
    print(f"absorber analyze: wrote {len(figs)} figures, {rep} and {summ}", file=sys.stderr)
    return {"figures": [str(st.final(p)) for p in figs.values()], "report": str(rep), "summary": str(summ)}


def _explain(r: Any, rec: Any, why: str | None) -> None:
    """What the analysis could not use, on stderr."""
    for note in r.notes:
        print(f"absorber analyze: note: {note}", file=sys.stderr)
    for topic, n in rec.malformed.items():
        print(f"absorber analyze: skipped {n} malformed message(s) on {topic} (first: "
              f"{rec.malformed_example.get(topic, '')})", file=sys.stderr)
    if r.missing:
        print("absorber analyze: missing from the recording: " + "; ".join(r.missing), file=sys.stderr)
    if not rec.complete:
        print(f"absorber analyze: {rec.problem}", file=sys.stderr)
    if why:
        print(f"absorber analyze: the run did not complete: {why}", file=sys.stderr)
