"""Campaign progress: a tqdm bar on a terminal, plain periodic lines otherwise, nothing with ``--quiet``."""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO


class Progress:
    """Counts runs done, errors and the worst optimality ratio; shows runs/s and the ETA."""

    def __init__(self, total: int, done: int = 0, quiet: bool = False, stream: TextIO | None = None,
                 every_s: float = 10.0) -> None:
        self.total, self.done, self.skipped = total, done, done
        self.errors = 0
        self.worst = -math.inf
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.every_s = every_s
        self.t0 = self._last = time.monotonic()
        self.bar: Any = None
        if not quiet and self.stream.isatty():
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, initial=done, unit="run", file=self.stream, dynamic_ncols=True,
                                smoothing=0.1)
            except ImportError:  # pragma: no cover - the `campaign` extra installs tqdm
                self.bar = None

    def update(self, rows: list[dict[str, Any]]) -> None:
        for r in rows:
            if r.get("error"):
                self.errors += 1
            ratio = r.get("optimality_ratio")
            if isinstance(ratio, float) and ratio > self.worst:
                self.worst = ratio
        self.done += len(rows)
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(self._postfix(), refresh=False)
            self.bar.update(len(rows))
            return
        now = time.monotonic()
        if now - self._last >= self.every_s:
            self._last = now
            print(self.line(), file=self.stream, flush=True)

    def note(self, message: str) -> None:
        """A line about the sweep itself (a worker that died or stalled), above the bar on a terminal."""
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.write(f"sweep: {message}", file=self.stream)
        else:
            print(f"sweep: {message}", file=self.stream, flush=True)

    def _postfix(self) -> str:
        worst = f"{self.worst:.4f}" if math.isfinite(self.worst) else "—"
        return f"errors {self.errors}, worst ratio {worst}"

    def rate(self) -> float:
        dt = time.monotonic() - self.t0
        return (self.done - self.skipped) / dt if dt > 0 else 0.0

    def line(self) -> str:
        rate = self.rate()
        left = self.total - self.done
        eta = f"{left / rate:.0f} s" if rate > 0 else "—"
        return (f"sweep: {self.done}/{self.total} runs ({100.0 * self.done / max(self.total, 1):.1f} %), "
                f"{rate:.1f} runs/s, ETA {eta}, {self._postfix()}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if not self.quiet:
            print(self.line().replace("ETA 0 s", "done") + f", {time.monotonic() - self.t0:.1f} s",
                  file=self.stream, flush=True)
