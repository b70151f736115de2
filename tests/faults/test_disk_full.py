"""`absorber run --out` on a full disk (issue 27, principle 3 and the row "run --out on a full disk"): refused up
front when its disk cannot take the first writes; a disk that fills mid-run ends the run cleanly (exit 1, one line
per process instead of an ENOSPC traceback, no trace.csv.part, summary.json with complete: false).

The disk is real: a small tmpfs mounted for the test (root only; skipped elsewhere)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from support import absorber

from absorber_ros.paths import FIRST_WRITE_BYTES
from absorber_ros.ros.graph import next_domain_id


@pytest.fixture
def small_disk(tmp_path):
    def mount(size: str) -> Path:
        d = tmp_path / f"disk_{size}"
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)], capture_output=True,
                           text=True)
        if r.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")
        mounted.append(d)
        return d

    mounted: list[Path] = []
    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], check=False)


def test_a_disk_without_room_for_the_first_writes_is_refused(small_disk):
    d = small_disk("64k")
    assert FIRST_WRITE_BYTES > 64 * 1024
    r = absorber(next_domain_id(), "run", "--controller", "passive", "--out", str(d / "run"), timeout=120)
    assert r.returncode == 2, r.stderr
    assert "`--out" in r.stderr and "bytes free" in r.stderr and "Traceback" not in r.stderr
    assert list(d.iterdir()) == []


def test_a_disk_that_fills_mid_run_ends_it_cleanly(small_disk):
    """160 kB: room for the start (FIRST_WRITE_BYTES), not for the default run (about 280 kB)."""
    d = small_disk("160k")
    out = d / "run"
    r = absorber(next_domain_id(), "run", "--controller", "passive", "--out", str(out), timeout=180)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr and "No space left on device" in r.stderr
    assert "refused a write" in r.stderr.splitlines()[0]
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith((".part", ".tmp")) for n in names), names
    assert not list(d.glob("run.partial-*"))  # committed: what was recorded is in the run folder
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] is False and "refused a write" in s["aborted"]
    assert any("No space left on device" in e for e in s["errors"])
