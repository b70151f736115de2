"""The recorder's command line, ROS-free: shared by `absorber record` and the recorder process.

Both import this module (`absorber_ros.commands.record` and `absorber_ros.ros.recorder`), so
neither imports the other. Everything here is checked before the recorder writes a byte:
the namespace, the topic selection and the output file, which is claimed exclusively
(``O_EXCL``) unless `--overwrite` is given, so a recorder never writes into a file another run owns.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from ..errors import AbsorberError
from ..topics import NS, TopicSpec, check_namespace, contract, select_unique


class RecorderInputError(AbsorberError, ValueError):
    """A recorder option is unusable (names the option and what is allowed); exit 2."""


def add_recorder_arguments(p: argparse.ArgumentParser) -> None:
    """The recorder's options (shared by `absorber record` and `ros2 run absorber_ros recorder`)."""
    p.add_argument("--out", required=True, metavar="FILE.mcap",
                   help="the MCAP file to write; an existing file is refused unless --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file as a whole")
    p.add_argument("--namespace", default=NS.strip("/"), metavar="NS",
                   help="record the rig in this namespace (default absorber; see topics.contract)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="record only these contract topics (full name or unique suffix; default: all)")
    p.add_argument("--metadata-json", metavar="FILE",
                   help="JSON object stored at start in the `absorber_run` record (scenario, controller, seed, ...)")
    p.add_argument("--result-json", metavar="FILE",
                   help="JSON object read at shutdown (if it exists) and stored in `absorber_result` (live summary)")
    p.add_argument("--counts-json", metavar="FILE", help="write the recorded counts per topic here at exit")
    p.add_argument("--ready-file", metavar="FILE", help="touch this file once every subscription exists")
    p.add_argument("--idle-exit", type=float, metavar="S", help="stop S seconds after the last message")
    p.add_argument("--max-duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument("--chunk-size", type=int, default=64 * 1024, help="uncompressed chunk size, bytes (default 65536)")
    p.add_argument("--flush-interval", type=float, default=0.5,
                   help="close a chunk at least every S seconds of wall time (default 0.5; SIGKILL loses at most this)")


def check_numbers(args: argparse.Namespace) -> None:
    """The numeric options in range (NaN refused), else a RecorderInputError naming the option."""
    for name, lo in (("idle_exit", 0.0), ("max_duration", 0.0), ("flush_interval", 0.0)):
        v = getattr(args, name, None)
        if v is not None and not v > lo and not (name == "flush_interval" and v == 0.0):
            raise RecorderInputError(f"`--{name.replace('_', '-')}` must be a number > 0 s, got {v}")
    if args.chunk_size < 1024:
        raise RecorderInputError(f"`--chunk-size` must be >= 1024 bytes, got {args.chunk_size}")


def recorder_topics(namespace: str, names: Sequence[str] | None) -> list[TopicSpec]:
    """The rig's contract topics in `namespace`, all or those named (full name or unique suffix)."""
    try:
        table = contract(check_namespace(namespace))
    except ValueError as exc:
        raise RecorderInputError(f"`--namespace`: {exc}") from None
    if not names:
        return list(table)
    by_name = {t.name: t for t in table}
    try:
        return [by_name[n] for n in select_unique(names, list(by_name))]
    except ValueError as exc:
        raise RecorderInputError(f"`--topics`: {exc}") from None


def claim_output(path: str | Path, overwrite: bool) -> Path:
    """Create `path` for this recorder alone (``O_EXCL``), or with `overwrite` take it over as a whole.

    An existing file without `overwrite`, a folder, or a place that cannot be written is a
    RecorderInputError, and nothing is touched.
    """
    out = Path(path)
    if out.is_dir():
        raise RecorderInputError(f"`--out` {out} is a folder; give the MCAP file to write (e.g. {out / 'run.mcap'})")
    if out.exists() and not overwrite:
        raise RecorderInputError(f"`--out` {out} exists (another run's recording?); refusing to write into it. "
                                 "Choose a new file, or pass --overwrite to replace it as a whole")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if overwrite else os.O_EXCL)
        os.close(os.open(out, flags, 0o644))
    except FileExistsError:
        raise RecorderInputError(f"`--out` {out} was created by someone else just now; refusing to write into it"
                                 ) from None
    except OSError as exc:
        raise RecorderInputError(f"`--out` {out} cannot be written: {exc.strerror or exc}") from None
    return out
