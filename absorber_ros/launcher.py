"""Start the nodes as separate OS processes over DDS, run one impact, shut them down, read the summary.

No rclpy here: the launcher only manages processes. `ProcessSpec` entries are started in order; the
plant is last, so every other process (controller, recorder, ...) is up before it waits for its
subscribers (`wait_for_subscribers` = the number of extra processes that subscribe to all data
topics, e.g. the MCAP recorder). Add a process with `extra=[ProcessSpec(...)]` or a `PROCESS_HOOKS` entry.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from .errors import AbsorberError


class RunError(AbsorberError):
    """A node crashed, refused its parameters, or the run did not complete."""


@dataclass(frozen=True)
class ProcessSpec:
    """One process of a run: its name, argv, and whether it subscribes to every plant data topic."""

    name: str
    argv: tuple[str, ...]
    subscribes_all: bool = False
    """Counts towards the plant's `wait_for_subscribers` (a recorder does; a monitor may not)."""
    must_exit_zero: bool = True


@dataclass
class RunConfig:
    """What `absorber run` runs."""

    scenario: str = "default"
    controller: str = "passive"
    overrides: list[str] = field(default_factory=list)
    out_dir: Path | None = None
    timing: str = "lockstep"
    real_time_factor: float = 1.0
    command_timeout: float = 2.0
    timeout: float = 300.0
    """Wall seconds the whole run may take."""
    plant_params: dict[str, Any] = field(default_factory=dict)
    controller_params: dict[str, Any] = field(default_factory=dict)
    python: str = sys.executable
    sched_fifo: int = 0
    """SCHED_FIFO priority (1-99) for plant_node and controller_node, through `chrt`; 0 = the normal
    scheduler. The recorder stays normal, so it never takes the CPU from the loop."""


@dataclass
class RunOutcome:
    summary: dict[str, Any]
    out_dir: Path
    logs: dict[str, str]


PROCESS_HOOKS: list[Callable[[RunConfig, Path], ProcessSpec | None]] = []
"""Callables that may add a process to every run (given the config and the run's out dir)."""


def ros_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The caller's environment with localhost-only discovery unless the caller chose otherwise."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def _params_file(path: Path, node: str, params: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump({f"/absorber/{node}": {"ros__parameters": params}}, sort_keys=False))
    return path


def node_argv(python: str, module: str, params_file: Path, sched_fifo: int = 0) -> tuple[str, ...]:
    """The command line of one node; under ``chrt -f PRIO`` (all its threads, DDS's included) if `sched_fifo`."""
    if not 0 <= sched_fifo <= 99:
        raise RunError(f"`sched_fifo` = {sched_fifo} is outside [0, 99] (0 = normal scheduling)")
    prefix: tuple[str, ...] = ()
    if sched_fifo:
        chrt = shutil.which("chrt")
        if chrt is None:
            raise RunError("`sched_fifo` needs the `chrt` command (util-linux), which is not on PATH")
        prefix = (chrt, "-f", str(sched_fifo))
    return (*prefix, python, "-m", module, "--ros-args", "--params-file", str(params_file))


def _tail(path: Path, n: int = 30) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n:])


def stop(proc: subprocess.Popen[bytes], grace: float = 5.0) -> int | None:
    """SIGINT, wait `grace` s, then SIGKILL; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return proc.returncode


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def run_nodes(cfg: RunConfig, extra: Sequence[ProcessSpec] = ()) -> RunOutcome:
    """Run one impact over ROS 2 with plant_node, controller_node and `extra` processes."""
    out = Path(cfg.out_dir) if cfg.out_dir is not None else Path(tempfile.mkdtemp(prefix="absorber_run_"))
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    if summary_path.exists():
        summary_path.unlink()
    extras = list(extra) + [p for p in (h(cfg, out) for h in PROCESS_HOOKS) if p is not None]
    common = {"scenario": str(cfg.scenario), "overrides": list(cfg.overrides)}
    # the controller follows /clock; the plant is the clock (its stamps are the simulated time itself)
    ctrl_params = {**common, "use_sim_time": True, "strategy": cfg.controller, **cfg.controller_params}
    plant_params = {
        **common, "timing": cfg.timing, "real_time_factor": float(cfg.real_time_factor),
        "command_timeout": float(cfg.command_timeout), "auto_start": True, "exit_when_done": True,
        "out_dir": str(out), "controller_label": cfg.controller,
        "wait_for_subscribers": sum(1 for p in extras if p.subscribes_all), **cfg.plant_params,
    }
    specs = [
        ProcessSpec("controller_node", node_argv(cfg.python, "controller_node",
                                                 _params_file(out / "controller_params.yaml", "controller_node",
                                                              ctrl_params), cfg.sched_fifo)),
        *extras,
        ProcessSpec("plant_node", node_argv(cfg.python, "plant_node",
                                            _params_file(out / "plant_params.yaml", "plant_node", plant_params),
                                            cfg.sched_fifo)),
    ]
    env = ros_env()

    def _term(signum: int, frame: Any) -> None:  # a killed launcher still stops its nodes (finally below)
        raise KeyboardInterrupt

    old_term = signal.signal(signal.SIGTERM, _term) if _main_thread() else None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    files: list[TextIO] = []
    try:
        for sp in specs:
            logs[sp.name] = out / f"{sp.name}.log"
            fh = open(logs[sp.name], "w")  # noqa: SIM115 - closed in finally
            files.append(fh)
            procs[sp.name] = subprocess.Popen(sp.argv, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                              stdin=subprocess.DEVNULL)
        plant = procs["plant_node"]
        t_end = time.monotonic() + cfg.timeout
        failed: str | None = None
        while plant.poll() is None:
            for name, p in procs.items():
                if name != "plant_node" and p.poll() is not None:
                    failed = f"{name} exited with code {p.returncode} during the run"
                    break
            if failed or time.monotonic() > t_end:
                failed = failed or f"the run did not complete within {cfg.timeout:g} s"
                break
            time.sleep(0.02)
        if failed is None and plant.returncode != 0:
            failed = f"plant_node exited with code {plant.returncode}"
    finally:
        codes = {}
        for sp in reversed(specs):  # plant first, then the others (recorder last of all)
            if sp.name in procs:
                codes[sp.name] = stop(procs[sp.name])
        for f in files:
            f.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    if failed is None:
        for sp in specs:
            c = codes.get(sp.name)
            if sp.must_exit_zero and c not in (0, None, -signal.SIGINT, 130):
                failed = f"{sp.name} exited with code {c} at shutdown"
                break
    if failed is None and not summary_path.is_file():
        failed = "plant_node wrote no summary"
    if failed is not None:
        shown = "\n".join(f"--- {n} ({logs[n]}):\n{_tail(logs[n])}" for n in procs)
        raise RunError(f"{failed}\n{shown}")
    summary = json.loads(summary_path.read_text())
    return RunOutcome(summary, out, {n: str(p) for n, p in logs.items()})
