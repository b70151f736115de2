"""Helpers of the fault tests: the CLI as a real process on its own domain, and finding its children."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def env(domain: int, **extra: str) -> dict[str, str]:
    e = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
             PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    e.update(extra)
    return e


def absorber(domain: int, *argv: str, cwd: Path | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "absorber_ros", *argv], cwd=cwd or ROOT, env=env(domain), capture_output=True,
                          text=True, timeout=timeout)


def start(domain: int, *argv: str, cwd: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen([PY, "-m", "absorber_ros", *argv], cwd=cwd or ROOT, env=env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def pids_with(fragment: str) -> list[int]:
    """PIDs whose command line contains `fragment` (a run folder path names a run's processes uniquely)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if fragment in cmd and int(d.name) != os.getpid():
            out.append(int(d.name))
    return out


def wait_for(cond: Any, timeout: float, step: float = 0.05) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(step)
    return bool(cond())


def running_plant(out: Path) -> bool:
    """The run into `out` has started its impact (its plant logged the run start, in the staging folder)."""
    for log in out.parent.glob(f"{out.name}.partial-*/plant_node.log"):
        try:
            if re.search(r": run \S+ started", log.read_text()):
                return True
        except OSError:
            pass
    return False


def started(p: subprocess.Popen, out: Path, timeout: float = 60) -> None:
    """Wait until the run `p` writes into `out` has started its impact (`running_plant`); fails with the run's
    output when it ended first or did not start in `timeout`."""
    if wait_for(lambda: running_plant(out) or p.poll() is not None, timeout) and running_plant(out):
        return
    if p.poll() is None:
        p.kill()
    o, e = p.communicate(timeout=30)
    raise AssertionError(f"the run into {out} did not start in {timeout:g} s (exit {p.returncode}):\n{o}\n{e}")


def summary(out: Path) -> dict[str, Any]:
    return json.loads((out / "summary.json").read_text())

