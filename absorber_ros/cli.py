"""The `absorber` command line: `sim`, `tune-passive`, and the commands in `absorber_ros.commands`."""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import pkgutil
import signal
import sys
from collections.abc import Sequence

from . import __version__
from .commands.common import add_scenario_args, print_summary, scenario_from_args
from .errors import STORAGE_ERRNOS, AbsorberError
from .summary import json_clean


def cmd_sim(args: argparse.Namespace) -> int:
    from .paths import check_output_file
    from .sim import simulate

    trace = check_output_file(args.trace, "--trace") if args.trace else None
    s = scenario_from_args(args)
    res = simulate(s, args.controller or s.controller.strategy)
    if trace is not None:
        trace.parent.mkdir(parents=True, exist_ok=True)
        res.trace.write_csv(trace)
    print_summary(res.summary, args.json)
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .tuning import tune_passive

    s = scenario_from_args(args)
    r = tune_passive(s)
    out = {"scenario": s.name, "passive_area": r.area, "peak_deceleration": r.peak_deceleration,
           "optimality_ratio": r.optimality_ratio, "evaluations": r.evaluations}
    if args.json:
        print(json.dumps(json_clean(out), indent=2))
    else:
        print(f"best passive area for {s.name}: {r.area * 1e6:.4f} mm²  peak {r.peak_deceleration:.2f} m/s²  "
              f"ratio {r.optimality_ratio:.4f}  ({r.evaluations} runs)")
    return 0


EXAMPLES: dict[str, tuple[str, ...]] = {
    "sim": ("absorber sim", "absorber sim --scenario noisy --controller two_stage --json",
            "absorber sim --scenario elastic --set impact.mass=4.0 --trace run.csv"),
    "tune-passive": ("absorber tune-passive", "absorber tune-passive --scenario viscous --json"),
    "analyze": ("absorber analyze runs/noisy/run.mcap", "absorber analyze runs/noisy/run.mcap --out runs/noisy/report",
                "absorber analyze cut.mcap --recover fixed.mcap --json"),
    "compare": ("absorber compare --scenario viscous --out figures/",
                "absorber compare --controllers two_stage,assumed_kinematics,aia,passive --json",
                "absorber compare --scenario noisy --controllers all"),
    "record": ("absorber record --out run.mcap --scenario default --controller passive",
               "absorber record --out run.mcap --namespace rig_a --idle-exit 5"),
    "replay": ("absorber replay runs/noisy/run.mcap", "absorber replay runs/noisy/run.mcap --rate 0.1 --loop",
               "absorber replay runs/noisy/run.mcap --controller two_stage --json"),
    "run": ("absorber run", "absorber run --scenario noisy --out runs/noisy --json",
            "absorber run --timing realtime --real-time-factor 0.1 --domain-id 7"),
    "scenarios": ("absorber scenarios", "absorber scenarios --json"),
    "sweep": ("absorber sweep examples/small_campaign.yaml --out runs/small",
              "absorber sweep campaigns/robustness.yaml --out runs/robustness --resume",
              "absorber sweep campaigns/noise_montecarlo.yaml --out runs/mc --scheduler tcp://10.0.0.5:8786"),
    "sweep-report": ("absorber sweep-report runs/small", "absorber sweep-report runs/robustness --x impact.velocity "
                     "--y impact.mass"),
}
"""Each subcommand's examples, shown under its `--help` (`tests/test_cli_help.py` parses every one)."""


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """An option's help with its default appended where it has one worth saying and does not say it already;
    the examples of the epilog kept line for line."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (not action.option_strings or d is None or d is False or d == [] or d == "" or d == argparse.SUPPRESS
                or "(default" in text or "default:" in text):
            return text
        return f"{text} (default: %(default)s)"


def _dress(sub: argparse._SubParsersAction) -> None:
    """Give every subcommand the formatter and its examples (`EXAMPLES`)."""
    for name, sp in sub.choices.items():
        sp.formatter_class = HelpFormatter
        examples = EXAMPLES.get(name)
        if examples and not sp.epilog:
            sp.epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)


def build_parser() -> argparse.ArgumentParser:
    from .control import controller_names

    p = argparse.ArgumentParser(prog="absorber", description="Pneumatic shock-absorber rig with IPC control")
    p.add_argument("--version", action="version", version=f"absorber_ros {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    ps = sub.add_parser("sim", help="run one impact in-process and print the summary")
    add_scenario_args(ps)
    ps.add_argument("--controller", default=None, choices=controller_names(),
                    help="control law (default: the scenario's controller.strategy, assumed_kinematics)")
    ps.add_argument("--json", action="store_true", help="print one JSON object")
    ps.add_argument("--trace", metavar="FILE.csv", help="write the time series as CSV")
    ps.set_defaults(func=cmd_sim)
    pt = sub.add_parser("tune-passive", help="find the best constant valve area for a scenario")
    add_scenario_args(pt)
    pt.add_argument("--json", action="store_true",
                    help="print one JSON object: scenario, passive_area (m²), peak_deceleration (m/s²), "
                         "optimality_ratio, evaluations")
    pt.set_defaults(func=cmd_tune)
    from . import commands

    for mod in pkgutil.iter_modules(commands.__path__):
        register = getattr(importlib.import_module(f"{commands.__name__}.{mod.name}"), "register", None)
        if register is not None:
            register(sub)
    _dress(sub)
    return p


# STORAGE_ERRNOS (`errors`): the disk's errors, a message naming the file, not a traceback. A permission error, or a
# folder in the way of a file, is one too when it names its file.


def main(argv: Sequence[str] | None = None) -> int:
    """The `absorber` command: its exit status (2: refused input, 1: a file could not be written or read for a
    reason of the disk's; a signal: 128 + its number, 130 Ctrl-C, 143 SIGTERM, 129 SIGHUP, from the first import on:
    `absorber_ros.signals`)."""
    from . import signals

    try:
        with signals.policy():
            return _main(argv)
    except KeyboardInterrupt:
        return signals.leave(signals.exit_status(signals.first_signal() or signal.SIGINT))
    except signals.Terminated as exc:
        return signals.leave(signals.exit_status(exc.signum))


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except AbsorberError as exc:
        print(f"absorber {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        named = (errno.EACCES, errno.EPERM, errno.EISDIR, errno.ENOTDIR)
        if exc.errno not in STORAGE_ERRNOS and not (exc.filename and exc.errno in named):
            raise
        path = (getattr(exc, "filename2", None) or exc.filename
                or next((v for a in ("out", "trace") if (v := getattr(args, a, None))), None))
        where = f"{path}: " if path else ""
        print(f"absorber {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
