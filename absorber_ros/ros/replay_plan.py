"""What `absorber replay` will publish, checked before any ROS node exists (no rclpy here).

`add_replay_arguments` is shared by `absorber replay` and ``python -m absorber_ros.ros.replay``;
`make_plan` refuses a recording that cannot be replayed (`ReplayRefused`, exit 2: foreign
encodings, no message at all, no complete chunk, only garbage payloads) and drops, counting them,
the messages whose payload does not decode with its recorded schema (exit 3 then, as for a
truncated file).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass, field

from ..errors import AbsorberError
from ..recording import Recording
from ..recording.errors import DecodeError
from ..topics import select_unique

PARTIAL_EXIT = 3


class ReplayRefused(AbsorberError):
    """The recording cannot be replayed; the message says why."""


def add_replay_arguments(p: argparse.ArgumentParser) -> None:
    """The replay options (shared by `absorber replay` and `python -m absorber_ros.ros.replay`)."""
    p.add_argument("mcap", metavar="RUN.mcap", help="a recording of `absorber run` or `absorber record`")
    p.add_argument("--rate", type=float, default=1.0,
                   help="playback speed, a factor on the recorded simulated time (0 = as fast as possible)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics (full name or suffix)")
    p.add_argument("--loop", action="store_true", help="start over at the end until Ctrl-C")
    p.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                   help="before playing, wait up to S s until every topic has a subscriber")
    p.add_argument("--delay", type=float, default=0.5, metavar="S", help="pause before playing (discovery), s")
    p.add_argument("--namespace", metavar="NS", help="only the rig in this namespace (a file holding several); "
                   "offline (--controller): default the namespace the recording names, or the only one it holds")


def check_timing(args: argparse.Namespace) -> None:
    """`--rate`, `--delay` and `--wait-subscribers` are finite and >= 0."""
    for flag, v in (("--rate", args.rate), ("--delay", args.delay), ("--wait-subscribers", args.wait_subscribers)):
        if not (v >= 0.0 and v < float("inf")):
            raise ReplayRefused(f"`{flag}` must be a finite number >= 0, got {v}")


@dataclass
class Plan:
    """The checked stream: (log_time ns, topic, CDR bytes) in log-time order."""

    topics: list[str]
    stream: list[tuple[int, str, bytes]]
    skipped: dict[str, int] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)

    @property
    def partial(self) -> bool:
        return bool(self.problems)


def make_plan(rec: Recording, topics: Sequence[str] | None, namespace: str | None = None) -> Plan:
    """The messages of `topics` (all recorded topics if None; with `namespace`, of that rig only) that decode with
    their recorded schema."""
    recorded = list(rec.topics)
    if namespace is not None:
        from ..analysis.reconstruct import recording_namespace

        try:
            ns = recording_namespace(rec, namespace)
        except AbsorberError as exc:
            raise ReplayRefused(str(exc)) from None
        recorded = [t for t in recorded if t.startswith(ns + "/")]
    if topics:
        try:
            names = select_unique(topics, recorded)
        except ValueError as exc:
            raise ReplayRefused(f"{exc} (recorded in {rec.path})") from None
    else:
        names = [t for t in recorded if rec.messages.get(t)]
    if not any(rec.messages.get(t) for t in names):
        if not rec.complete:
            raise ReplayRefused(f"{rec.problem}; no complete chunk before that, so there is nothing to replay")
        what = f"topics {', '.join(names)} hold" if names else "the recording holds"
        raise ReplayRefused(f"{rec.path}: {what} no messages; nothing to replay")
    for t in names:
        info = rec.topics[t]
        if info.message_encoding != "cdr" or info.schema_encoding != "ros2msg" or info.type.count("/") != 2:
            raise ReplayRefused(f"{rec.path}: topic {t} is {info.message_encoding!r}/{info.schema_encoding!r} of type "
                                f"{info.type!r}; replay publishes ROS 2 cdr/ros2msg messages only (a foreign MCAP?)")
    stream: list[tuple[int, str, bytes]] = []
    skipped: dict[str, int] = {}
    for t in names:
        try:
            dec = rec.decoder(t)
        except (DecodeError, AbsorberError) as exc:
            raise ReplayRefused(f"{rec.path}: topic {t}: {exc}") from None
        for m in rec.messages.get(t, []):
            try:
                dec(m.data)
            except DecodeError:
                skipped[t] = skipped.get(t, 0) + 1
                continue
            stream.append((m.log_time, t, m.data))
    if not stream:
        raise ReplayRefused(f"{rec.path}: none of the {sum(skipped.values())} messages decodes with its recorded "
                            "schema (garbage payloads); nothing to replay")
    stream.sort(key=lambda x: x[0])
    problems = [] if rec.complete else [str(rec.problem)]
    problems += [f"skipped {n} message(s) on {t} whose payload does not match {rec.topics[t].type}"
                 for t, n in skipped.items()]
    return Plan(names, stream, skipped, problems)
