"""The plant's side of a run over a transport, ROS-free: pacing, handshake, watchdog, finishing.

plant_node keeps only the topic I/O and drives a `PlantSession` with the times it reads from its
clock, so the whole protocol (msgs_doc/protocol.md) is unit-tested with a fake clock:

- **Handshake**: sample 0 is repeated every `handshake_repeat_s` until the controller first answers.
- **Lockstep**: sample k+1 goes out as soon as the command for sample k is in. A command missing after
  `command_timeout_s` is a missed deadline.
- **Realtime**: sample k is due at ``t0 + k dt / real_time_factor``; a command must arrive before
  sample k+1 is due. A late plant counts an overrun and catches up.
- **Watchdog**: after a missed deadline the valve holds the last command for at most `hold_steps`
  steps, then goes to `safe_area` until commands return (`safe_fallback_steps`). No command for
  `abort_after_s` wall seconds aborts the run.
- **Identity**: every per-step message carries the run id (`run_tag`); commands with another tag are
  foreign: dropped and counted, never applied.
- **Finishing**: after the stop rule, the session waits up to `signal_grace_s` for the controller
  signals still in flight, then the node writes the summary.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import secrets
import time
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

from .assembly import run_start_ms, split_tag
from .errors import CommandError
from .impact_run import ImpactRun
from .params import Scenario, fld
from .physics.plant import Plant, StepResult, ValveCommand
from .summary import Faults, RunSummary, Stats, Timing
from .topics import SIGNAL_FIELDS
from .trace import Trace

NS_PER_S = 1_000_000_000
N_SIGNALS = len(SIGNAL_FIELDS)
FOREIGN_SIGNAL = SIGNAL_FIELDS.index("foreign")
RIVAL_SAME_INSTANT_MS = 1000
"""Two runs on one rig's topics that started less than this apart both stop (neither can be trusted)."""


class Pacing(enum.StrEnum):
    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


class State(enum.StrEnum):
    IDLE = "idle"
    WAITING = "waiting"
    RUNNING = "running"
    FINISHING = "finishing"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"


class Verdict(enum.StrEnum):
    """What became of one incoming command."""

    APPLIED = "applied"
    FOREIGN = "foreign"
    LATE = "late"
    EARLY = "early"
    IGNORED = "ignored"
    BAD = "bad"


@dataclass(frozen=True)
class SessionConfig:
    """The plant's run-protocol settings. A field with a `param` is the plant_node parameter of that name: its
    declaration (type, default, unit, range, description) is generated from the field (`ros.schema.PLANT_PARAMS`)."""

    pacing: Pacing = fld(Pacing.LOCKSTEP, doc="lockstep: wait for each step's command; realtime: advance with the "
                         "wall clock x real_time_factor", choices=tuple(p.value for p in Pacing), param="timing")
    real_time_factor: float = fld(1.0, "-", 0.0, 100.0, "realtime mode: simulated seconds per wall second",
                                  lo_open=True, param="real_time_factor")
    command_timeout_s: float = fld(2.0, "s (wall)", 0.0, 3600.0, "lockstep: a command later than this is a missed "
                                   "deadline (the valve holds its last command)", lo_open=True, param="command_timeout")
    hold_steps: int = fld(0, "steps", 0, 1_000_000, "watchdog: a missing command holds the last one for at most "
                          "this many steps, then the valve goes to the safe area (0 = 1 ms of simulated time)",
                          param="hold_steps")
    safe_area: float = 0.0
    abort_after_s: float = fld(10.0, "s (wall)", 0.0, 3600.0, "watchdog: no valve command for this long aborts the "
                               "run (summary complete: false, exit 1)", lo_open=True, param="abort_after")
    start_timeout_s: float = fld(60.0, "s (wall)", 0.0, 3600.0, "give up (exit 1) if the subscribers or the first "
                                 "command do not come within this time (auto_start only)", lo_open=True,
                                 param="start_timeout")
    signal_grace_s: float = 0.5
    handshake_repeat_s: float = 0.25
    wait_for_signals: bool = fld(True, doc="subscribe to the controller's signals to fill the trace's controller "
                                 "columns and controller_step_us", param="record_signals")
    where: str = ""
    """Where the rig runs (domain, namespace) and how to move, for the message when another run shows up."""


def hold_steps_default(dt: float) -> int:
    """1 ms of simulated time in control steps (at least one)."""
    return max(1, int(round(1e-3 / dt)))


class Port(Protocol):
    """What the session asks of its transport."""

    def publish(self, res: StepResult, run_tag: str) -> None: ...

    def report(self, level: str, message: str) -> None: ...


def new_plant_id() -> str:
    return secrets.token_hex(4)


@dataclass
class Counters:
    """One run's fault counts (the summary's `Faults` and `Timing` are filled from them)."""

    missed: int = 0
    bad: int = 0
    late: int = 0
    foreign: int = 0
    overruns: int = 0
    safe: int = 0
    missed_steps: list[int] = field(default_factory=list)


class PlantSession:
    """One plant's runs: `begin`, then `on_command`/`tick` with the wall time in ns until `state` is final."""

    def __init__(self, s: Scenario, cfg: SessionConfig, port: Port, plant: Plant | None = None,
                 plant_id: str | None = None) -> None:
        self.s = s
        self.cfg = cfg if cfg.hold_steps else dataclasses.replace(cfg, hold_steps=hold_steps_default(s.control.step))
        self.port = port
        self.plant = plant if plant is not None else Plant(s)
        self.plant_id = plant_id or new_plant_id()
        self.dt_ns = int(round(s.control.step * NS_PER_S))
        self.runs = 0
        self.start_ms = 0
        self.refused = False
        self.pub_k = 0
        self.state = State.IDLE
        self.run: ImpactRun | None = None
        self.abort_reason: str | None = None

    # ------------------------------------------------------------------ run start
    @property
    def run_tag(self) -> str:
        """``<plant id>-<run number>-<start, Unix ms>`` (msgs_doc/protocol.md, Identity)."""
        return f"{self.plant_id}-{self.runs}-{self.start_ms}"

    def begin(self, now: int, wall_ms: int | None = None) -> None:
        """Start a run: a new run id (stamped with the wall clock `wall_ms`), rest state, sample 0 out."""
        self.runs += 1
        self.start_ms = int(time.time() * 1000) if wall_ms is None else wall_ms
        self.refused = False
        self.run = ImpactRun(self.s, self.plant)
        self.res: StepResult = self.run.start()
        self.c = Counters()
        self.latency_ns: array[int] = array("q")
        self.early: dict[int, tuple[float, ...]] = {}
        self.annotated = 0
        self.ctrl_foreign = 0
        self.answered = False
        self.t0 = self.t_pub = now
        self.t_begin = now
        self.last_cmd_at = now
        self.last_cmd = ValveCommand.constant(self.s.valve.area_min)
        self.held = 0
        self.next_res: StepResult | None = None
        self.finish_by = 0
        self.abort_reason = None
        self.state = State.RUNNING
        self._publish(self.res, now)

    @property
    def k(self) -> int:
        """The step of the sample that is out (the command being waited for answers it)."""
        return self.pub_k

    @property
    def rows(self) -> int:
        """Steps taken so far (rows of the trace)."""
        return self.run.k if self.run is not None else 0

    def _publish(self, res: StepResult, now: int) -> None:
        self.t_pub = now
        self.pub_k = res.sample.step
        self.port.publish(res, self.run_tag)

    # ------------------------------------------------------------------ commands
    def _period_ns(self) -> float:
        return self.dt_ns / self.cfg.real_time_factor

    def due_next(self) -> int:
        """Realtime: the wall time at which sample k+1 is due."""
        return self.t0 + int((self.k + 1) * self._period_ns())

    def deadline(self) -> int:
        """Realtime: the command for sample k must arrive by the time sample k+1 is due, and the controller
        always gets at least one period after sample k went out (a late plant is an overrun, not a miss)."""
        return max(self.due_next(), self.t_pub + int(self._period_ns()))

    def on_bad_command(self, reason: str) -> None:
        if self.state is State.RUNNING:
            self.c.bad += 1
            self.port.report("warn", f"bad valve command for step {self.k}: {reason}; the watchdog holds the valve")

    def on_command(self, stamp_ns: int, tag: str, profile: Sequence[float], now: int) -> Verdict:
        """A command stamped `stamp_ns` from run `tag`; a profile `ValveCommand` refuses is a bad command."""
        if self.state is not State.RUNNING:
            return Verdict.IGNORED
        try:
            cmd = ValveCommand(tuple(profile), self.k)
        except CommandError as exc:
            self.on_bad_command(str(exc))
            return Verdict.BAD
        if tag != self.run_tag:
            self.c.foreign += 1
            plant, num = split_tag(tag)
            if num >= 0 and plant != self.plant_id:
                self._rival(tag)
                return Verdict.FOREIGN
            if self.c.foreign == 1 or self.c.foreign % 1000 == 0:
                self.port.report("warn", f"{self.c.foreign} foreign valve command(s) dropped (run id {tag!r}, "
                                 f"expected {self.run_tag!r}): another node publishes on this rig's command topic")
            return Verdict.FOREIGN
        expect = self.k * self.dt_ns
        if stamp_ns != expect or self.next_res is not None:
            if stamp_ns < expect or self.next_res is not None:
                self.c.late += 1
                return Verdict.LATE
            return Verdict.EARLY
        if not self.answered:
            self.answered = True
            self.t0 = now
        self.latency_ns.append(now - self.t_pub)
        self.last_cmd_at = now
        if self.cfg.pacing is Pacing.REALTIME and now > self.deadline():
            self.c.late += 1
            return Verdict.LATE
        self.last_cmd = cmd
        if self.held:
            self.port.report("ok", f"commands back at step {self.k} after {self.held} step(s) without")
        self.held = 0
        self._advance(cmd, now)
        return Verdict.APPLIED

    def _rival(self, tag: str) -> None:
        """Another plant's run answers on this rig's topics: the runs share a domain and namespace. The
        younger run gives way (the older one only counts the foreign messages); runs that started within
        `RIVAL_SAME_INSTANT_MS` of each other both stop. Before the impact that is a refusal (nothing to keep)."""
        other = run_start_ms(tag)
        if other is not None and other > self.start_ms + RIVAL_SAME_INSTANT_MS:
            return
        reason = f"another absorber run (run id {tag}) is on this rig's topics; {self.cfg.where}"
        self.refused = self.rows <= self.plant.impact_step
        self.abort(reason)

    def on_foreign_writer(self) -> None:
        """A message from a writer that is not the partner's (`ros.partner`): dropped and counted."""
        if self.state in (State.RUNNING, State.FINISHING):
            self.c.foreign += 1

    def on_signals(self, stamp_ns: int, tag: str, values: tuple[float, ...]) -> None:
        if self.state in (State.RUNNING, State.FINISHING):
            if tag != self.run_tag:
                self.c.foreign += 1
                return
            k, rem = divmod(stamp_ns, self.dt_ns)
            if rem:
                return
            self._file_signals(k, values)

    def _file_signals(self, k: int, values: tuple[float, ...]) -> None:
        """Controller columns of row `k` (a_opt, dF, a_pred, stage, compute_us, fault, foreign), in place."""
        run = self.run
        assert run is not None
        if len(values) < N_SIGNALS:
            return
        if k >= run.k:
            self.early[k] = values  # ahead of its row (signals may overtake the command): filed at the finish
            return
        if not run.store.annotated(k):
            self.annotated += 1
        st = values[3] if math.isfinite(values[3]) and values[3] >= 0 else math.nan
        run.store.annotate(k, values[0], values[1], values[2], st, values[4])
        f = values[FOREIGN_SIGNAL]
        if math.isfinite(f):
            self.ctrl_foreign = max(self.ctrl_foreign, int(f))

    def _watchdog_command(self) -> ValveCommand:
        """A missed step: the last command for `hold_steps` steps, then the safe area."""
        self.c.missed += 1
        if len(self.c.missed_steps) < 100:
            self.c.missed_steps.append(self.k)
        self.held += 1
        if self.held <= self.cfg.hold_steps:
            return ValveCommand.constant(self.last_cmd.profile[-1], self.k)
        if self.held == self.cfg.hold_steps + 1:
            self.port.report("warn", f"no command for {self.held - 1} step(s) at step {self.k}: valve to the safe "
                             f"area {self.cfg.safe_area:.4g} m^2 until commands return")
        self.c.safe += 1
        return ValveCommand.constant(self.cfg.safe_area, self.k)

    def _advance(self, cmd: ValveCommand, now: int) -> None:
        run = self.run
        assert run is not None
        clamped = run.clamped
        nxt = run.step(cmd)
        if run.clamped > clamped and (run.clamped == 1 or run.clamped % 1000 == 0):
            self.port.report("warn", f"{run.clamped} valve command(s) outside [area_min, area_max] clamped "
                             f"(step {self.k}: {min(cmd.profile):.4g}..{max(cmd.profile):.4g} m^2)")
        if run.done:
            self.res = nxt
            self.state = State.FINISHING
            self.finish_by = now + int(self.cfg.signal_grace_s * NS_PER_S)
            return
        if self.cfg.pacing is Pacing.REALTIME:
            self.next_res = nxt
            return
        self.res = nxt
        self._publish(nxt, now)

    # ------------------------------------------------------------------ time
    def tick(self, now: int) -> None:
        """Everything that is due at wall time `now`: handshake repeats, realtime samples, timeouts, the
        watchdog, the end of the finishing grace."""
        if self.state is State.FINISHING:
            for k in [k for k in self.early if k < self.rows]:
                self._file_signals(k, self.early.pop(k))
            have = self.annotated >= self.rows
            if have or not self.cfg.wait_for_signals or now >= self.finish_by:
                self.state = State.DONE
            return
        if self.state is not State.RUNNING:
            return
        if not self.answered:
            if now - self.t_begin > self.cfg.start_timeout_s * NS_PER_S:
                self._fail("the controller never answered sample 0 (no valve command within start_timeout)")
            elif now - self.t_pub > self.cfg.handshake_repeat_s * NS_PER_S:
                self._publish(self.res, now)
            return
        if now - self.last_cmd_at > self.cfg.abort_after_s * NS_PER_S:
            self.abort(f"no valve command for {self.cfg.abort_after_s:g} s (abort_after) at step {self.k}")
            return
        if self.cfg.pacing is Pacing.LOCKSTEP:
            if now - self.t_pub > self.cfg.command_timeout_s * NS_PER_S:
                self.port.report("warn", f"missed deadline at step {self.k}: no command within "
                                 f"{self.cfg.command_timeout_s:g} s")
                self._advance(self._watchdog_command(), now)
            return
        if self.next_res is None:
            if now < self.deadline():
                return
            self._advance(self._watchdog_command(), now)
            if self.state is not State.RUNNING:
                return
        elif now < self.due_next():
            return
        if now - self.due_next() > self._period_ns():
            self.c.overruns += 1
        assert self.next_res is not None
        self.res, self.next_res = self.next_res, None
        self._publish(self.res, now)

    def next_wakeup_ns(self, now: int) -> int:
        """How long the node may wait for a message before `tick` has something to do (<= 10 ms)."""
        cap = 10_000_000
        if self.state is not State.RUNNING or not self.answered:
            return 5_000_000
        if self.cfg.pacing is Pacing.REALTIME:
            due = self.deadline() if self.next_res is None else self.due_next()
            return min(cap, max(0, due - now))
        return min(cap, max(0, int(self.cfg.command_timeout_s * NS_PER_S) - (now - self.t_pub)))

    def has_slack(self, now: int, slack_ns: int) -> bool:
        """Whether `slack_ns` of other work fits before anything is due (always outside a realtime run)."""
        if self.state is not State.RUNNING or self.cfg.pacing is not Pacing.REALTIME:
            return True
        return self.next_res is not None and self.due_next() - now > slack_ns

    # ------------------------------------------------------------------ end
    def _fail(self, reason: str) -> None:
        self.abort_reason = reason
        self.state = State.FAILED
        self.port.report("error", reason)

    def abort(self, reason: str) -> None:
        """End the run now: the summary will say `complete: false` and `aborted: reason`."""
        if self.state in (State.RUNNING, State.FINISHING):
            self.abort_reason = reason
            self.state = State.ABORTED
            self.port.report("error", f"run aborted: {reason}")

    def faults(self) -> Faults:
        c = self.c
        return Faults(bad_commands=c.bad, late_commands=c.late,
                      clamped_commands=self.run.clamped if self.run is not None else 0,
                      foreign_messages=c.foreign + self.ctrl_foreign, safe_fallback_steps=c.safe)

    def timing(self, wall_s: float) -> Timing:
        steps = self.rows
        rt = self.cfg.pacing is Pacing.REALTIME
        return Timing(timing=str(self.cfg.pacing), real_time_factor=self.cfg.real_time_factor if rt else None,
                      period_us=self._period_ns() * 1e-3 if rt else None, missed_deadlines=self.c.missed,
                      missed_deadline_share=self.c.missed / steps if steps else 0.0,
                      missed_steps=list(self.c.missed_steps), latency_us=Stats.of([x * 1e-3 for x in self.latency_ns]),
                      overruns=self.c.overruns, wall_time_s=wall_s,
                      steps_per_wall_s=steps / wall_s if wall_s > 0 else None)

    def finish(self, controller: str, wall_s: float) -> tuple[Trace, RunSummary]:
        """The trace (controller columns from the signals received) and the summary of the run."""
        run = self.run
        assert run is not None
        for k in [k for k in self.early if k < run.k]:
            self._file_signals(k, self.early.pop(k))
        aborted = self.abort_reason if self.state in (State.ABORTED, State.FAILED) else None
        return run.finish(controller, timing=self.timing(wall_s), faults=self.faults(), aborted=aborted)
