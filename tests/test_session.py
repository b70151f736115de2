"""The plant's run protocol (absorber_ros.session) with a fake clock: pacing, handshake, watchdog, identity."""

from __future__ import annotations

import pytest
from conftest import scenario

from absorber_ros.session import NS_PER_S, Pacing, PlantSession, SessionConfig, State, Verdict
from absorber_ros.topics import SIGNAL_FIELDS

MS = 1_000_000


class FakePort:
    def __init__(self) -> None:
        self.published: list[tuple[int, str]] = []
        self.reports: list[tuple[str, str]] = []

    def publish(self, res, run_tag: str) -> None:
        self.published.append((res.sample.step, run_tag))

    def report(self, level: str, message: str) -> None:
        self.reports.append((level, message))


def session(**cfg) -> tuple[PlantSession, FakePort]:
    port = FakePort()
    s = scenario("default")
    base = dict(safe_area=7e-6, hold_steps=3, command_timeout_s=0.01, abort_after_s=0.05)
    base.update(cfg)
    return PlantSession(s, SessionConfig(**base), port, plant_id="cafe0001"), port


def answer(sess: PlantSession, now: int, area: float = 5e-6, tag: str | None = None) -> Verdict:
    return sess.on_command(sess.k * sess.dt_ns, sess.run_tag if tag is None else tag, (area,), now)


def test_lockstep_handshake_then_one_step_per_command():
    sess, port = session()
    sess.begin(0)
    assert port.published == [(0, sess.run_tag)] and sess.run_tag.startswith("cafe0001-1-")
    sess.tick(100 * MS)  # no answer yet: sample 0 again (handshake), not a miss
    sess.tick(300 * MS)
    assert [p for p, _ in port.published] == [0, 0] and sess.c.missed == 0
    assert answer(sess, 301 * MS) is Verdict.APPLIED
    assert port.published[-1] == (1, sess.run_tag) and sess.k == 1


def test_foreign_and_late_commands_are_counted_never_applied():
    sess, port = session()
    sess.begin(0)
    answer(sess, 1)
    assert answer(sess, 2, tag="not-a-run") is Verdict.FOREIGN
    assert answer(sess, 3, tag="") is Verdict.FOREIGN  # an untagged command (a stray publisher)
    assert sess.on_command(0, sess.run_tag, (1e-6,), 4) is Verdict.LATE  # stamp of step 0, step 1 is due
    assert sess.k == 1 and sess.c.foreign == 2 and sess.c.late == 1
    assert any("foreign" in m for _, m in port.reports)


def test_watchdog_holds_then_falls_back_to_the_safe_area_then_recovers():
    sess, port = session(abort_after_s=10.0)
    sess.begin(0)
    answer(sess, 1, area=4e-6)
    t = 1
    for _ in range(5):  # five command timeouts in a row
        t += 11 * MS
        sess.tick(t)
    assert sess.c.missed == 5 and sess.c.safe == 2  # 3 held, then 2 at the safe area
    rows = sess.run.store
    held = [rows.row(k)[-3] for k in range(1, 6)]  # cmd_start of steps 1..5
    assert held == [4e-6, 4e-6, 4e-6, 7e-6, 7e-6]
    assert any("safe area" in m for _, m in port.reports)
    assert answer(sess, t + 1) is Verdict.APPLIED and sess.held == 0
    assert sess.faults().safe_fallback_steps == 2


def test_abort_after_silence_gives_an_incomplete_summary():
    sess, port = session(command_timeout_s=1.0, abort_after_s=0.05)
    sess.begin(0)
    answer(sess, 1)
    sess.tick(60 * MS)
    assert sess.state is State.ABORTED and "abort_after" in sess.abort_reason
    trace, summ = sess.finish("test", 0.06)
    assert summ.run.complete is False and "abort_after" in summ.run.aborted
    assert summ.run.steps == 2 and trace["t"].size == 2
    assert ("error", f"run aborted: {sess.abort_reason}") in port.reports


def test_controller_never_answering_fails_after_start_timeout():
    sess, _ = session(start_timeout_s=0.5)
    sess.begin(0)
    sess.tick(int(0.6 * NS_PER_S))
    assert sess.state is State.FAILED and "never answered" in sess.abort_reason


def test_realtime_due_times_deadlines_and_overruns():
    sess, port = session(pacing=Pacing.REALTIME, real_time_factor=0.1, abort_after_s=10.0)
    period = sess.dt_ns * 10  # 1 ms of wall time per 0.1 ms step
    sess.begin(0)
    answer(sess, 0)  # t0 = 0
    assert sess.next_res is not None and port.published[-1][0] == 0  # sample 1 waits for its due time
    sess.tick(period - 1)
    assert len(port.published) == 1
    sess.tick(period)
    assert port.published[-1][0] == 1
    # no command for sample 1 by the time sample 2 is due: a miss, the valve holds
    sess.tick(2 * period)
    assert sess.c.missed == 1 and port.published[-1][0] == 2
    # a late plant: sample 3 published more than one period after its due time is an overrun
    answer(sess, 2 * period + 1)
    sess.tick(5 * period)
    assert sess.c.overruns == 1 and port.published[-1][0] == 3
    assert sess.next_wakeup_ns(5 * period) <= 10 * MS


def test_a_late_realtime_command_is_not_applied():
    sess, _ = session(pacing=Pacing.REALTIME, real_time_factor=0.1, abort_after_s=10.0)
    period = sess.dt_ns * 10
    sess.begin(0)
    answer(sess, 0)
    sess.tick(period)
    assert answer(sess, 3 * period) is Verdict.LATE and sess.c.late == 1


@pytest.mark.parametrize("pacing", list(Pacing))
def test_a_complete_run_finishes_after_the_signals(pacing):
    sess, _ = session(pacing=pacing, real_time_factor=1.0, command_timeout_s=5.0, abort_after_s=60.0)
    sess.begin(0)
    t = 0
    while sess.state is State.RUNNING:
        t += sess.dt_ns
        k = sess.k
        if sess.next_res is None:
            answer(sess, t, area=11e-6)
            known = {"a_opt": 1.0, "dF": 2.0, "a_pred": 3.0, "stage": 1.0, "compute_us": 5.0, "foreign": 4.0}
            sess.on_signals(k * sess.dt_ns, sess.run_tag, tuple(known.get(f, 0.0) for f in SIGNAL_FIELDS))
        sess.tick(t)
    sess.tick(t + 1)
    assert sess.state is State.DONE  # every step's signals are in: no grace wait
    trace, summ = sess.finish("test", 1.0)
    assert summ.run.complete and summ.run.aborted is None
    assert summ.run.controller_step_us.median == 5.0 and trace["ctrl_a_opt"][0] == 1.0
    assert summ.faults.foreign_messages == 4  # what the controller reports it dropped


def test_a_rival_run_on_the_topics_stops_the_younger_run():
    sess, port = session()
    sess.begin(0, wall_ms=1_000_000)
    answer(sess, 1)
    # a run that started 5 s later answers here: it is the one to give way; this run counts and goes on
    assert answer(sess, 2, tag="deadbeef-1-1005000") is Verdict.FOREIGN and sess.state is State.RUNNING
    assert answer(sess, 3, tag="cafe0001-7-999") is Verdict.FOREIGN  # an earlier run of this plant: no rival
    assert sess.state is State.RUNNING
    # an older run (or one started within the same second): this run stops; before the impact, a refusal
    assert answer(sess, 4, tag="deadbeef-1-999500") is Verdict.FOREIGN
    assert sess.state is State.ABORTED and sess.refused and "deadbeef-1-999500" in sess.abort_reason


def test_a_rival_after_the_impact_aborts_and_keeps_the_run():
    sess, _ = session(abort_after_s=60.0)
    sess.begin(0, wall_ms=1_000_000)
    t = 0
    while sess.rows <= sess.plant.impact_step + 3:
        t += 1
        answer(sess, t)
    answer(sess, t + 1, tag="deadbeef-1-1000200")  # same instant: both stop
    assert sess.state is State.ABORTED and not sess.refused


def test_out_of_range_commands_are_clamped_counted_and_reported():
    sess, port = session()
    sess.begin(0)
    answer(sess, 1, area=-1.0)
    answer(sess, 2, area=1e30)
    answer(sess, 3, area=5e-6)
    assert sess.run.clamped == 2 and sess.faults().clamped_commands == 2
    assert [lv for lv, m in port.reports if "clamped" in m] == ["warn"]
    trace, summ = sess.run.finish("test")
    assert summ.faults.clamped_commands == 2
    assert trace["cmd_start"][:3].tolist() == [-1.0, 1e30, 5e-6]  # the trace keeps what was sent
    assert trace["Av"][3] <= 20e-6  # what the valve did: clamped


def test_a_non_finite_command_is_bad_and_the_watchdog_holds():
    sess, port = session()
    sess.begin(0)
    assert sess.on_command(0, sess.run_tag, (float("nan"),), 1) is Verdict.BAD
    assert sess.on_command(0, sess.run_tag, (), 2) is Verdict.BAD  # no sample at all
    assert sess.c.bad == 2 and sess.k == 0 and any("bad valve command" in m for _, m in port.reports)
