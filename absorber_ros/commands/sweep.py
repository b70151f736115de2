"""`absorber sweep SPEC.yaml --out DIR` and `absorber sweep-report DIR`: campaigns of in-process runs.

Exit status: 0 = every run finished (error rows included: their count is printed); 2 = bad spec,
options, results directory or cluster (a worker running other code), with nothing run, or a worker pool
or cluster that failed mid-sweep (a local pool only once its workers died or stalled more than ten times in a row: one
run that takes its worker down is an error row); 130 = Ctrl-C (once or more), 143 = SIGTERM, 129 = SIGHUP (after a
failure or a signal the finished runs are in the journal: `--resume` goes on; `absorber_ros.signals`).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("sweep", help="run a campaign (grid x strategies x seeds) into a results table and maps")
    p.add_argument("spec", metavar="SPEC.yaml", help="campaign spec (see campaigns/)")
    p.add_argument("--out", required=True, metavar="DIR", help="results directory (results.parquet/.csv, report)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: all cores; 0 = in this process; at most 4 a core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--resume", action="store_true", help="continue a killed sweep in DIR, skipping finished runs")
    p.add_argument("--retry-errors", action="store_true",
                   help="with --resume (implied): also run again the runs whose row is an error (a timeout, a "
                        "worker lost), their new rows replacing those")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wall seconds a run may take (default: the spec's `timeout:`, else none); a run stopped "
                        "after it is an error row")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a value of the base scenario for every run (repeatable)")
    p.add_argument("--yes", action="store_true", help="allow a campaign of more than 1 000 000 runs")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--no-report", action="store_true", help="skip the figures and report.html at the end")
    p.set_defaults(func=cmd_sweep)
    r = sub.add_parser("sweep-report", help="heatmaps, worst runs and report.html of a campaign's results")
    r.add_argument("dir", metavar="DIR", help="a results directory of `absorber sweep`")
    r.add_argument("--x", metavar="AXIS", help="axis on the x of the maps (default: the first axis)")
    r.add_argument("--y", metavar="AXIS", help="axis on the y of the maps (default: the second axis)")
    r.set_defaults(func=cmd_report)


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..campaign import CampaignWarning, load_campaign, run_campaign
    from ..campaign.report import write_report

    spec = load_campaign(args.spec, args.overrides, args.yes)
    for note in spec.notes:
        print(f"absorber sweep: note: {note}", file=sys.stderr)
    # SIGINT, SIGTERM and SIGHUP leave through the sweep's own cleanup (runs in flight cancelled, the journal kept,
    # the directory's lock released), a second one never interrupts it: `absorber_ros.signals`, installed by the CLI
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CampaignWarning)  # printed above as notes
        table = run_campaign(spec, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                             quiet=args.quiet, yes=args.yes, timeout=args.timeout, retry_errors=args.retry_errors)
    errors = sum(1 for e in table.column("error").to_pylist() if e) if "error" in table.column_names else 0
    if not args.no_report:
        written = write_report(args.out)
        if not args.quiet:
            print(f"absorber sweep: report {written['html']}", file=sys.stderr)
    print(f"absorber sweep: {table.num_rows} runs in {args.out}/results.parquet"
          + (f", {errors} with errors (see the `error` column)" if errors else ""))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from ..campaign.report import write_report

    written = write_report(args.dir, args.x, args.y)
    print(f"absorber sweep-report: {written['html']} ({len(written['figures'])} figures)")
    return 0
