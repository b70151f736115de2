"""The controller's side of a run, ROS-free: sensor values in, complete samples of its own plant's run out.

A sample is complete when all six channels with one stamp have arrived; a newer complete stamp
flushes older incomplete ones with the missing channels as NaN. Every value carries the run id of
the plant that sent it (`tag`, see msgs_doc/protocol.md, Identity):

- unbound, only sample 0 of a run binds the assembler to that run (`new_run`);
- bound, values of the same run are assembled; a stamp older than the last answered is stale, except
  sample 0 repeated before anything newer (the plant's handshake), which is answered again;
- a different run id is the plant's next run (the controller resets) only when it comes from the same
  plant (same plant id, higher run number) at stamp 0, or when the bound plant has been silent for
  `rebind_after_ns`; anything else is foreign: dropped and counted, never mixed in.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

NAN = math.nan
N_CH = 6


def split_tag(tag: str) -> tuple[str, int]:
    """``"3fa2c9d1-4-1797364529919"`` -> (plant id, run number); (tag, -1) when it is not a run id.

    A run id is ``<plant id>-<run number>-<start, Unix ms>``; the start orders two runs that meet."""
    parts = tag.split("-")
    if len(parts) != 3 or not parts[0] or not parts[1].isdigit() or not parts[2].isdigit():
        return tag, -1
    return parts[0], int(parts[1])


def run_start_ms(tag: str) -> int | None:
    """When the run `tag` started (Unix ms), or None if `tag` is not a run id."""
    parts = tag.split("-")
    return int(parts[2]) if len(parts) == 3 and split_tag(tag)[1] >= 0 else None


@dataclass
class AssemblyCounts:
    """What the assembler dropped or flushed (controller diagnostics; `foreign` also in the signals)."""

    stale: int = 0
    incomplete: int = 0
    foreign: int = 0
    runs: int = 0


class SampleAssembler:
    """Collects (stamp, channel, value) of one plant run into complete samples for `emit(stamp, values)`."""

    def __init__(self, emit: Callable[[int, list[float]], None], rebind_after_ns: int = 1_000_000_000) -> None:
        self.emit = emit
        self.rebind_after_ns = rebind_after_ns
        self.tag: str | None = None
        self.pending: dict[int, list[float]] = {}
        self.counts: dict[int, int] = {}
        self.last_ns = -1
        self.last_seen = 0
        self.n = AssemblyCounts()
        self.on_new_run: Callable[[str], None] | None = None
        self.repeat0 = False
        """Collecting a repeat of the answered sample 0 (handshake): answered again only when complete."""

    def _bind(self, tag: str, again: bool = False) -> None:
        self.tag = tag
        self.pending.clear()
        self.counts.clear()
        self.last_ns = -1
        self.repeat0 = again
        self.n.runs += 0 if again else 1
        if self.on_new_run is not None:
            self.on_new_run(tag)

    def _accepts(self, ns: int, tag: str, now: int) -> bool:
        if tag == self.tag:
            return True
        if ns != 0:
            return False
        if self.tag is None:
            return True
        plant, num = split_tag(tag)
        bplant, bnum = split_tag(self.tag)
        if plant == bplant and num > bnum:
            return True
        return now - self.last_seen > self.rebind_after_ns

    def add(self, ns: int, i: int, v: float, tag: str, now: int) -> None:
        """Value `v` of channel `i` stamped `ns` from run `tag`, received at wall time `now` (ns)."""
        if tag != self.tag:
            if not self._accepts(ns, tag, now):
                self.n.foreign += 1
                return
            self._bind(tag)
        elif ns == 0 and self.last_ns == 0:
            self._bind(tag, again=True)  # the plant repeats sample 0 until it hears an answer (handshake)
        self.last_seen = now
        if ns <= self.last_ns:
            self.n.stale += 1
            return
        vals = self.pending.get(ns)
        if vals is None:
            vals = self.pending[ns] = [NAN] * N_CH
            self.counts[ns] = 0
        if not math.isnan(vals[i]):
            if ns == 0:  # the handshake's repeats of sample 0, queued while the controller was busy (first run:
                return  # compiling, collecting) and taken in one drain: the same sample again, not a stranger
            self.n.foreign += 1  # a second value for one channel and stamp: someone else publishes this run
            return
        vals[i] = v
        c = self.counts[ns] = self.counts[ns] + 1
        if c >= N_CH:
            if len(self.pending) > 1:
                for old in sorted(k for k in self.pending if k < ns):
                    if old == 0 and self.repeat0:  # a partial repeat of the answered sample 0: already answered
                        del self.pending[0]
                        self.counts.pop(0, None)
                        continue
                    self.n.incomplete += 1
                    self.counts.pop(old, None)
                    self.last_ns = old
                    self.emit(old, self.pending.pop(old))
            del self.counts[ns]
            self.last_ns = ns
            self.repeat0 = False
            self.emit(ns, self.pending.pop(ns))

    def idle(self) -> bool:
        return not self.pending
