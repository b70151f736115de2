"""A partner is a writer, not a tag: the one policy both nodes apply to every per-step message.

The run id in ``header.frame_id`` is public (every message carries it), so anyone on the domain can
copy it. What a stranger cannot copy is its DDS writer: each message arrives with the GID of the
writer that sent it (``publisher_gid``, `fastwait.GidTake`), and the graph tells which node owns
that writer (``endpoint_gid`` in `Node.get_publishers_info_by_topic`). A node takes per-step
messages only from the writer of its partner node (plant_node <-> controller_node, same namespace),
learnt at the handshake (the first message of a writer the graph shows as the partner's pins it);
anything else is foreign: dropped, counted, and reported once per writer (`Partner.stranger`).

What this does *not* do: authenticate. A stranger that names itself ``controller_node`` in the same
namespace looks like the partner in the graph (the plant then refuses the run: two controllers), and
anyone on an open DDS domain reads every topic. For an untrusted network use DDS Security (SROS2),
msgs_doc/protocol.md, "Trust".
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

RELOOK_S = 0.2
"""A writer the graph did not know yet (discovery lags the first message) is looked up again after this."""
FIRST_CONTACT_S = 0.5
"""While a topic has no pinned writer (the handshake), a writer the graph does not know yet, or knows without
its node (the node-to-writer association travels separately and may come a little after the match), is
waited for this long at most before its message is dropped. With a pinned writer an unknown one is
dropped at once, so a stranger cannot stall a run."""
UNKNOWN = "_NODE_NAME_UNKNOWN_"
"""The node name the graph shows for a writer whose node it does not know yet (rmw_dds_common)."""


@dataclass(frozen=True)
class Writer:
    """One DDS writer as the graph shows it."""

    gid: bytes
    node: str
    namespace: str

    def label(self) -> str:
        ns = self.namespace.rstrip("/")
        if not self.node or self.node == UNKNOWN:
            return f"a node the graph does not name (yet) (writer {self.gid.hex()})"
        return f"{ns}/{self.node}"


Lookup = Callable[[str], Sequence[Writer]]
"""topic -> the writers the graph shows on it now."""


def graph_lookup(node: Any) -> Lookup:
    """The `Lookup` of an rclpy node (`get_publishers_info_by_topic`)."""

    def look(topic: str) -> list[Writer]:
        return [Writer(bytes(i.endpoint_gid), i.node_name, i.node_namespace)
                for i in node.get_publishers_info_by_topic(topic)]
    return look


@dataclass
class Partner:
    """Which writer of each topic (index `i` of `topics`) is the partner's, for one run.

    `accepts(i, gid)` is the per-message check; `pin_reset()` at each new run forgets the pins (a
    long-lived node may meet a restarted partner, with new writers)."""

    topics: Sequence[str]
    partner: str
    """The partner's node name (``controller_node`` for the plant, ``plant_node`` for the controller)."""
    namespace: str
    lookup: Lookup
    clock: Callable[[], float] = time.monotonic
    pins: dict[int, bytes] = field(default_factory=dict)
    foreign: int = 0
    """Messages dropped because their writer is not the partner's (this run)."""
    unverified: int = 0
    """Messages taken without a writer GID (the public wait path): the writer could not be checked."""
    strangers: dict[bytes, Writer] = field(default_factory=dict)
    _verdict: dict[bytes, tuple[bool, float]] = field(default_factory=dict)

    def pin_reset(self) -> None:
        self.pins.clear()
        self.foreign = 0
        self.unverified = 0
        self._verdict.clear()

    def _ns(self) -> str:
        return self.namespace.rstrip("/") or "/"

    def _owner(self, i: int, gid: bytes, wait_s: float = 0.0) -> Writer | None:
        t_end = self.clock() + wait_s
        while True:
            w = next((w for w in self.lookup(self.topics[i]) if w.gid == gid), None)
            if (w is not None and w.node != UNKNOWN) or self.clock() >= t_end:
                return w
            time.sleep(0.01)

    def accepts(self, i: int, gid: bytes | None) -> bool:
        """Whether a message of topic `i` from writer `gid` is the partner's (None: no GID on this path).

        The pinned writer passes at the cost of one comparison; another writer is looked up in the graph
        (cached, again after `RELOOK_S` while the graph does not know it) and pinned in its place only if
        it is the partner node's (a restarted partner has new writers)."""
        if gid is None:
            self.unverified += 1
            return True
        if self.pins.get(i) == gid:
            return True
        seen = self._verdict.get(gid)
        now = self.clock()
        if seen is None or (not seen[0] and now - seen[1] > RELOOK_S):
            w = self._owner(i, gid, FIRST_CONTACT_S if seen is None and i not in self.pins else 0.0)
            ok = w is not None and w.node == self.partner and (w.namespace.rstrip("/") or "/") == self._ns()
            self._verdict[gid] = seen = (ok, now)
            if w is not None and not ok:
                self.strangers.setdefault(gid, w)
        if seen[0]:
            self.pins[i] = gid
            return True
        self._drop(i, gid)
        return False

    def _drop(self, i: int, gid: bytes) -> None:
        self.foreign += 1
        if gid not in self.strangers:
            w = self._owner(i, gid)
            self.strangers[gid] = w if w is not None else Writer(gid, "", "")

    def new_strangers(self, reported: set[bytes]) -> list[Writer]:
        """Strangers not in `reported` yet (added to it): each is reported once."""
        out = [w for g, w in self.strangers.items() if g not in reported]
        reported.update(w.gid for w in out)
        return out

    def other_writers(self, i: int) -> list[Writer]:
        """Writers on topic `i` now that are not the partner's (a second writer on the command topic)."""
        ns = self._ns()
        return [w for w in self.lookup(self.topics[i])
                if not (w.node == self.partner and (w.namespace.rstrip("/") or "/") == ns)]


def describe(writers: Sequence[Writer]) -> str:
    return ", ".join(w.label() for w in writers)


Report = Callable[[str, str], None]
"""(level, message): a node's WARN diagnostic and log line."""


class Gate:
    """`Partner` wired to a node: `admit(i, info)` per message, each stranger reported once (`report`)."""

    def __init__(self, partner: Partner, report: Report, writers_known: bool = True) -> None:
        self.partner = partner
        self.report = report
        self.writers_known = writers_known
        """`TakeSet.writers_known`: False (the public path), a message without a GID is reported once; True, the
        few the executor takes between the loop's waits (a run's finishing grace) pass unchecked, silently."""
        self._reported: set[bytes] = set()
        self._named: set[bytes] = set()
        """Strangers reported with their node's name (one reported before the graph named it is named later)."""
        self._said_unverified = False

    def new_run(self) -> None:
        """A new run: forget the pins and the strangers reported."""
        self.partner.pin_reset()
        self._reported.clear()
        self._named.clear()

    def admit(self, i: int, info: Any) -> bool:
        """Whether the message of topic `i` with message-info `info` comes from the partner's writer."""
        gid = info.get("publisher_gid") if isinstance(info, dict) else None
        if gid is None and not self.writers_known and not self._said_unverified:
            self._said_unverified = True
            self.report("warn", "the writer of each message cannot be checked on this wait path (public "
                        "executor or no rcl take): per-step messages are matched by run id only")
        if self.partner.accepts(i, gid):
            return True
        for w in self.partner.new_strangers(self._reported):
            if w.node and w.node != UNKNOWN:
                self._named.add(w.gid)
            self.report("warn", f"messages on {self.partner.topics[i]} from {w.label()} dropped: not the "
                        f"{self.partner.partner} this run is paired with (a partner is a writer, not a run id)")
        return False

    def watch(self, i: int, writers: int | None = None) -> None:
        """Report at once a writer on topic `i` that is not the partner's (e.g. a second command writer);
        `writers`: how many the graph counts there (cheap, `Node.count_publishers`): one or none is no news."""
        if writers is not None and writers <= 1:
            return
        others = [w for w in self.partner.other_writers(i) if w.gid not in self._named and w.node != UNKNOWN]
        if others:
            self._reported.update(w.gid for w in others)
            self._named.update(w.gid for w in others)
            self.report("warn", f"another writer on {self.partner.topics[i]}: {describe(others)}; its messages "
                        "are dropped, but it shares this rig's topics")
