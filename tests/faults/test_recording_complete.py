"""Issue 27, row 1: a recording is complete or says it is not (a stalled recorder, real processes)."""

from __future__ import annotations

import json
import os
import signal
import time

import pytest
from support import pids_with, start, started, wait_for

from absorber_ros.recording import open_recording
from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros
P1 = "/absorber/sensors/p1"


def _stalled_run(tmp_path, hold):
    """`absorber run` (realtime 0.05, recorded); the recorder SIGSTOPped at the impact's start until
    `hold(plant_pid)` returns; (exit code, stdout, stderr, run folder)."""
    dom = next_domain_id()
    out = tmp_path / "run"
    p = start(dom, "run", "--timing", "realtime", "--real-time-factor", "0.05", "--out", str(out), "--json")
    try:
        started(p, out)
        mine = set(pids_with(str(out)))
        (rec,) = [q for q in pids_with("absorber_ros.ros.recorder") if q in mine]
        (plant,) = [q for q in pids_with("plant_node") if q in mine]
        os.kill(rec, signal.SIGSTOP)
        try:
            hold(plant)
        finally:
            os.kill(rec, signal.SIGCONT)
        o, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, o, err, out


def test_a_recorder_stalled_for_seconds_catches_up_before_the_plant_leaves(tmp_path):
    """Stalled 3 s, past the end of the run: the run.mcap used to hold 117 of 379 samples while recording.json
    said complete. Now the plant waits (bounded) for its subscribers to acknowledge, so the recorder gets every
    sample from the publishers' history, and the recording is checked against what the plant published."""
    code, o, err, out = _stalled_run(tmp_path, lambda plant: time.sleep(3.0))
    assert code == 0, err
    d = json.loads(o)
    first, last = d["published_seq"][P1]
    rec = json.loads((out / "recording.json").read_text())
    assert rec["complete"] is True and rec["checked_against_plant"] and rec["missing"] == {}, rec
    assert rec["recorded_counts"][P1] == last - first + 1 == open_recording(out / "run.mcap").counts()[P1]
    assert d["recording"]["complete"] is True


def test_a_recorder_stalled_past_the_plant_says_what_it_lacks(tmp_path):
    """Stalled until the plant has exited (longer than it waits): the recording cannot be whole, and it says
    so: recording.json `complete: false` with the missing sequence ranges per topic, `absorber run` exit 1."""
    def until_plant_gone(plant: int) -> None:
        assert wait_for(lambda: not os.path.exists(f"/proc/{plant}"), 60), "the plant did not exit"

    code, o, err, out = _stalled_run(tmp_path, until_plant_gone)
    assert code == 1 and "the recording is incomplete" in err and P1 in err, err
    rec = json.loads((out / "recording.json").read_text())
    summ = json.loads((out / "summary.json").read_text())
    first, last = summ["published_seq"][P1]
    assert rec["complete"] is False and rec["checked_against_plant"], rec
    gaps = rec["missing"][P1]
    n = open_recording(out / "run.mcap").counts().get(P1, 0)
    assert sum(b - a + 1 for a, b in gaps) == last - first + 1 - n == rec["lost"][P1] > 0, rec
    assert gaps[-1][1] == last, gaps  # the tail is what the stalled recorder never got
