"""Helpers for the fault tests (no tests here): recordings with injected faults, an unwritable folder."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest
from conftest import scenario
from test_recording_support import TOPIC_TYPES, cdr, step_messages

from absorber_ros.provenance import run_metadata
from absorber_ros.recording import RecordingWriter
from absorber_ros.sim import simulate
from absorber_ros.topics import TOPICS


def unwritable_dir(tmp_path: Path) -> Path:
    """A folder this process cannot create files in (a chmod 500 folder, or /sys for root)."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o500)
        return d
    for cand in (Path("/sys/kernel"), Path("/sys")):
        try:
            (cand / ".absorber_probe").touch()
        except OSError:
            return cand
    pytest.skip("no unwritable folder available to root here")


@functools.cache
def _default_run():
    return simulate(scenario("default"), "passive")


def write_run(path: Path, *, until: float | None = None, mangle=None, result: str | dict = "summary",
              chunk_size: int = 16 * 1024) -> dict[str, int]:
    """A recording of the default scenario as the nodes publish it.

    `until`: stop writing at this fraction of the steps; `mangle(topic, k, data) -> bytes` edits payloads;
    `result`: "summary" (finished run), "abort" (recorder killed: no result record) or a live summary dict.
    """
    s = scenario("default")
    res = _default_run()
    n = len(res.trace.columns["t"])
    last = n if until is None else int(n * until)
    counts: dict[str, int] = {}
    w = RecordingWriter(path, chunk_size=chunk_size)
    w.start(run_metadata(s, "passive"))
    for t in TOPICS:
        w.add_topic(t.name, t.type, t.qos)
    for k in range(last):
        for topic, t_ns, msg in step_messages(res.trace, k, s.control.step):
            data = cdr(msg, TOPIC_TYPES[topic])
            if mangle is not None:
                data = mangle(topic, k, data)
            w.write(topic, data, t_ns)
            counts[topic] = counts.get(topic, 0) + 1
    if result == "abort":
        w.abort()
    else:
        live = res.metrics if result == "summary" else {**res.metrics, **result}
        w.finish({"summary": live, "published_counts": counts})
    return counts


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """`absorber ARGV` in this process: (exit status, stdout, stderr)."""
    from absorber_ros.cli import main

    capsys.readouterr()
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err
