"""Start the nodes as separate OS processes over DDS, run one impact, shut them down, read the summary.

No rclpy here: the launcher only manages processes. `ProcessSpec` entries are started in order; the
plant is last, so every other process (controller, recorder, ...) is up before it waits for its
subscribers (`wait_for_subscribers` = the number of extra processes that subscribe to all data
topics, e.g. the MCAP recorder). Add a process with `extra=[ProcessSpec(...)]`.

The run folder is written as a whole or not at all: every process writes into a staging folder next
to it, which replaces the run folder when the run ends (complete, failed or aborted: what was recorded
is kept). A run the nodes refuse before it starts (exit 2) leaves nothing. An existing run folder is
replaced only with `overwrite`. Each child gets `ABSORBER_PARENT_PID`, so it stops when the launcher
dies, even by SIGKILL (`absorber_ros.lifeline`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from .errors import STORAGE_ERRNOS, AbsorberError
from .lifeline import PARENT_ENV
from .paths import OutputPathError, check_free_space, check_output_dir
from .paths import commit_dir as commit_run
from .signals import Terminated
from .topics import NS, check_namespace

SCHED_FIFO_RANGE = (0, 99)
"""`sched_fifo` priorities (chrt -f): 0 = the normal scheduler."""
RUN_TIME_FORMAT = "%Y_%m_%d-%H_%M_%S"
"""The UTC time in a default run folder's name: rosbag2's bag-name format (``rosbag2_2026_12_15-19_25_03``)."""
RUNS_DIR = "runs"
"""Where runs go without `out_dir`: ``runs/<UTC time>_<scenario>_<strategy>/`` in the current folder."""


class RunError(AbsorberError):
    """A node crashed, the run was aborted, or it did not complete (exit 1)."""

    def __init__(self, message: str, summary: dict[str, Any] | None = None, out_dir: Path | None = None) -> None:
        super().__init__(message)
        self.summary = summary
        self.out_dir = out_dir


class RunRefused(AbsorberError):
    """The run was refused before it started (a bad parameter, another run on the domain): nothing written."""


@dataclass(frozen=True)
class ProcessSpec:
    """One process of a run: its name, argv, and whether it subscribes to every plant data topic."""

    name: str
    argv: tuple[str, ...]
    subscribes_all: bool = False
    """Counts towards the plant's `wait_for_subscribers` (a recorder does; a monitor may not)."""
    must_exit_zero: bool = True
    essential: bool = True
    """False: the run goes on if it dies (the live view: a viewer's crash must not end the run)."""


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
    namespace: str = "absorber"
    domain_id: int | None = None
    """ROS_DOMAIN_ID of the nodes (None: the caller's)."""
    overwrite: bool = False
    """Replace an existing run folder (else it is refused)."""
    sched_fifo: int = 0
    """SCHED_FIFO priority (1-99) for plant_node and controller_node, through `chrt`; 0 = the normal
    scheduler. The recorder stays normal, so it never takes the CPU from the loop."""


@dataclass
class RunOutcome:
    summary: dict[str, Any]
    out_dir: Path
    logs: dict[str, str]


def default_run_dir(scenario: str, controller: str, now: float | None = None, base: Path | None = None) -> Path:
    """``runs/<UTC time>_<scenario>_<strategy>`` (rosbag2's ``rosbag2_<time>`` habit), unique if taken."""
    stem = Path(scenario).stem if scenario.endswith((".yaml", ".yml")) else scenario
    stamp = time.strftime(RUN_TIME_FORMAT, time.gmtime(time.time() if now is None else now))
    root = (base or Path.cwd()) / RUNS_DIR
    cand = root / f"{stamp}_{stem}_{controller}"
    i = 1
    while cand.exists():
        i += 1
        cand = root / f"{stamp}_{stem}_{controller}_{i}"
    return cand


def check_run_dir(out: Path, overwrite: bool, flag: str = "--out", overwrite_flag: str = "--overwrite") -> None:
    """Refuse (`RunRefused`, before anything is written) an output that is a file, a folder holding files
    without `overwrite`, or a place that cannot be written (`paths.check_output_dir`). The one refusal rule
    of `absorber run` and the launch file; `flag` / `overwrite_flag` are the names the user typed."""
    try:
        check_output_dir(out, flag)
        check_free_space(out, flag)
    except OutputPathError as exc:
        raise RunRefused(str(exc)) from None
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise RunRefused(f"`{flag}` {out} already holds files (a previous run?); nothing was touched. Give "
                         f"{overwrite_flag} to replace it as a whole, or another {flag}")


def staging_dir(out: Path) -> Path:
    """A fresh, empty ``OUT.partial-<pid>`` beside `out`: every process of the run writes there."""
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = out.with_name(f"{out.name}.partial-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    return staging


def ros_arguments(namespace: str) -> tuple[str, ...]:
    """`--ros-args` remaps that put a node in `namespace` (clock and diagnostics too, if not the default)."""
    ns = check_namespace(namespace)
    if ns == NS:
        return ()
    return ("-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock", "-r", f"/diagnostics:={ns}/diagnostics")


def ros_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The caller's environment with localhost-only discovery unless the caller chose otherwise."""
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def same_copy(env: dict[str, str]) -> dict[str, str]:
    """`env` for the processes this launcher starts with ``python -m`` (the nodes, the recorder), so that they import
    the absorber_ros, plant_node and controller_node this launcher imported: ``python -m`` puts the current folder
    first on a child's path, where a checkout (or any package of those names) ran other code than the launcher's (an
    installed launcher's nodes were a checkout's). ``PYTHONSAFEPATH=1`` leaves the folder out; this copy's folder
    goes first on ``PYTHONPATH`` unless it is a site-packages folder, which the child has anyway."""
    import site
    import sysconfig

    root = str(Path(__file__).resolve().parent.parent)
    sites = {str(Path(p).resolve()) for p in (*site.getsitepackages(), site.getusersitepackages(),
                                              sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"])}
    out = dict(env, PYTHONSAFEPATH="1")
    if root not in sites:
        out["PYTHONPATH"] = os.pathsep.join([root, *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    return out


def params_file(folder: Path, node: str, params: dict[str, Any], namespace: str = "absorber") -> Path:
    """`params` of the node `namespace`/`node` as a ROS 2 parameter file in the run's `folder`
    (``controller_params.yaml``, ``plant_params.yaml``), for `absorber run` and the launch file alike."""
    ns = check_namespace(namespace)
    path = folder / f"{node.split('_')[0]}_params.yaml"
    path.write_text(yaml.safe_dump({f"{ns}/{node}": {"ros__parameters": params}}, sort_keys=False))
    return path


def node_argv(python: str, module: str, params_file: Path, sched_fifo: int = 0,
              namespace: str = "absorber") -> tuple[str, ...]:
    """The command line of one node; under ``chrt -f PRIO`` (all its threads, DDS's included) if `sched_fifo`."""
    lo, hi = SCHED_FIFO_RANGE
    if not lo <= sched_fifo <= hi:
        raise RunRefused(f"`sched_fifo` = {sched_fifo} is outside [{lo}, {hi}] (0 = normal scheduling)")
    prefix: tuple[str, ...] = ()
    if sched_fifo:
        chrt = shutil.which("chrt")
        if chrt is None:
            raise RunError("`sched_fifo` needs the `chrt` command (util-linux), which is not on PATH")
        prefix = (chrt, "-f", str(sched_fifo))
    return (*prefix, python, "-m", module, "--ros-args", "--params-file", str(params_file),
            *ros_arguments(namespace))


def _tail(path: Path, n: int = 30) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n:])


SHUTDOWN_GRACE_S = 10.0
"""How long a node has to exit after SIGINT before it is killed. A loaded 2-core machine once took over
5 s to stop controller_node after a complete run; a node still alive 3 s after the signal writes its
threads' stacks to its log (`ros.entry.SHUTDOWN_REPORT_S`), which a failed run's message shows."""


def stop(proc: subprocess.Popen[bytes], grace: float = SHUTDOWN_GRACE_S) -> int | None:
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


def run_nodes(cfg: RunConfig, extra: Sequence[ProcessSpec] | None = None,
              extra_for: Any = None) -> RunOutcome:
    """Run one impact over ROS 2 with plant_node, controller_node and `extra` processes.

    `extra_for(cfg, folder)` may build the extra processes for the staging folder (the recorder)."""
    out = Path(cfg.out_dir) if cfg.out_dir is not None else default_run_dir(cfg.scenario, cfg.controller)
    check_run_dir(out, cfg.overwrite)
    staging = staging_dir(out)
    _reserve_summary(staging)
    try:
        outcome = _run_in(cfg, staging, list(extra or ()) + list(extra_for(cfg, staging) if extra_for else ()))
    except RunRefused:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    except RunError as exc:
        commit_run(staging, out)
        exc.out_dir = out
        raise
    except BaseException as exc:
        commit_run(staging, out)  # interrupted (a signal: `absorber_ros.signals`): keep what was recorded
        why = exc.args[0] if isinstance(exc, Terminated) else "Ctrl-C" if isinstance(exc, KeyboardInterrupt) else \
            type(exc).__name__
        print(f"absorber run: stopped by {why}; the run, marked aborted, is in {out}", file=sys.stderr, flush=True)
        raise
    commit_run(staging, out)
    outcome.out_dir = out
    outcome.logs = {n: str(out / Path(p).name) for n, p in outcome.logs.items()}
    return outcome


SUMMARY_RESERVE = 4096
"""Bytes of ``summary.json`` written when a run starts (a placeholder the plant's own summary replaces): the room
for the failure's summary when the disk fills mid-run (`_stub_summary` writes it over the placeholder)."""


def _reserve_summary(folder: Path) -> None:
    text = json.dumps({"complete": False, "aborted": "the run did not finish (placeholder written by absorber run "
                       "as it started)", "placeholder": True})
    (folder / "summary.json").write_text(text.ljust(SUMMARY_RESERVE))


def _read_summary(path: Path) -> dict[str, Any] | None:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and not d.get("placeholder") else None


def node_parameters(cfg: RunConfig, out: Path | None, subscribers: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """(controller_node, plant_node) parameters of one run writing into `out` (None: nowhere), the plant
    waiting for `subscribers` recorders: the one home of what each node gets (`absorber run`, the launch file)."""
    common = {"scenario": str(cfg.scenario), "overrides": list(cfg.overrides)}
    # the controller follows /clock; the plant is the clock (its stamps are the simulated time itself)
    ctrl_params = {**common, "use_sim_time": True, "strategy": cfg.controller, **cfg.controller_params}
    plant_params = {
        **common, "timing": cfg.timing, "real_time_factor": float(cfg.real_time_factor),
        "command_timeout": float(cfg.command_timeout), "auto_start": True, "exit_when_done": True,
        "out_dir": str(out or ""), "controller_label": cfg.controller,
        "wait_for_subscribers": int(subscribers), **cfg.plant_params,
    }
    return ctrl_params, plant_params


def recorder_process(cfg: RunConfig, out: Path) -> ProcessSpec:
    """The `ProcessSpec` of the recorder for run config `cfg` writing into `out` (`absorber run`)."""
    from .run_recording import recorder_arguments

    argv = (cfg.python, "-m", "absorber_ros.ros.recorder", *recorder_arguments(cfg, out, "absorber run"))
    return ProcessSpec("recorder", argv, subscribes_all=True)


def _process_specs(cfg: RunConfig, out: Path, extras: list[ProcessSpec]) -> list[ProcessSpec]:
    """Controller, the extras (recorder), plant last; their parameter files written into `out`."""
    ctrl_params, plant_params = node_parameters(cfg, out, sum(1 for p in extras if p.subscribes_all))
    ns = cfg.namespace

    def node(name: str, params: dict[str, Any]) -> ProcessSpec:
        f = params_file(out, name, params, ns)
        return ProcessSpec(name, node_argv(cfg.python, name, f, cfg.sched_fifo, ns))

    return [node("controller_node", ctrl_params), *extras, node("plant_node", plant_params)]


def _supervise(specs: list[ProcessSpec], env: dict[str, str], out: Path, timeout: float
               ) -> tuple[str | None, dict[str, int | None], dict[str, Path]]:
    """Start `specs` in order, wait for the plant (or a crash, or `timeout`), stop them all, plant first.

    Returns what failed (None: nothing), every exit code and every log file."""

    def _term(signum: int, frame: Any) -> None:  # a killed launcher still stops its nodes (finally below)
        raise Terminated(signum)

    # the CLI's policy (`absorber_ros.signals`) is in place under `absorber run`; a bare caller gets the same unwinding
    bare = _main_thread() and signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None)
    old_term = signal.signal(signal.SIGTERM, _term) if bare else None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    files: list[TextIO] = []
    failed: str | None = None
    codes: dict[str, int | None] = {}
    try:
        for sp in specs:
            logs[sp.name] = out / f"{sp.name}.log"
            fh = open(logs[sp.name], "w")  # noqa: SIM115 - closed in finally
            files.append(fh)
            procs[sp.name] = subprocess.Popen(sp.argv, env=env, stdout=fh, stderr=subprocess.STDOUT,
                                              stdin=subprocess.DEVNULL)
        plant = procs["plant_node"]
        t_end = time.monotonic() + timeout
        while plant.poll() is None and failed is None:
            essential = {sp.name for sp in specs if sp.essential}
            dead = [n for n, p in procs.items() if n != "plant_node" and n in essential and p.poll() is not None]
            if dead:
                failed = f"{dead[0]} exited with code {procs[dead[0]].returncode} during the run"
            elif time.monotonic() > t_end:
                failed = f"the run did not complete within {timeout:g} s"
            time.sleep(0.02)
        if failed is None and plant.returncode != 0:
            failed = f"plant_node exited with code {plant.returncode}"
    finally:
        for sp in reversed(specs):  # plant first, then the others (recorder last of all)
            if sp.name in procs:
                codes[sp.name] = stop(procs[sp.name])
        for f in files:
            f.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    if failed is None:
        clean = (0, None, -signal.SIGINT, 130)
        bad = [sp.name for sp in specs if sp.must_exit_zero and codes.get(sp.name) not in clean]
        if bad:
            failed = f"{bad[0]} exited with code {codes[bad[0]]} at shutdown"
    return failed, codes, logs


def _run_in(cfg: RunConfig, out: Path, extras: list[ProcessSpec]) -> RunOutcome:
    """One run with every process writing into `out`: the outcome, or `RunRefused` / `RunError`."""
    specs = _process_specs(cfg, out, extras)
    env = same_copy(ros_env())
    env[PARENT_ENV] = str(os.getpid())
    if cfg.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(cfg.domain_id)
    failed, codes, logs = _supervise(specs, env, out, cfg.timeout)
    summary = _read_summary(out / "summary.json")
    if summary is not None and summary.get("aborted"):
        failed = f"run aborted: {summary['aborted']}"
    elif failed is None and summary is None:
        failed = "plant_node wrote no summary"
    if failed is None:
        assert summary is not None
        return RunOutcome(summary, out, {n: str(p) for n, p in logs.items()})
    shown = "\n".join(f"--- {n} ({p.name}):\n{_tail(p)}" for n, p in logs.items())
    if summary is None and any(codes.get(n) == 2 for n in ("plant_node", "controller_node")):
        raise RunRefused(f"{_refusal(logs) or failed}; nothing was written\n{shown}")
    if any(os.strerror(e) in _tail(p, 50) for p in logs.values() for e in STORAGE_ERRNOS):
        failed += f" (the disk of the run folder refused a write: {shutil.disk_usage(out).free} bytes free now)"
    if summary is None:
        summary = _stub_summary(out, failed, logs, cfg)
    raise RunError(f"{failed}\n{shown}", summary)


def _stub_summary(out: Path, failed: str, logs: dict[str, Path], cfg: RunConfig) -> dict[str, Any] | None:
    """A failed run whose plant wrote no summary (its disk filled, it crashed) still says so (`mark_incomplete`),
    with the ERROR lines of the plant and the recorder."""
    errors = [line.split("]: ", 1)[-1] for n in ("plant_node", "recorder")
              for line in _tail(logs.get(n, Path("/nonexistent")), 50).splitlines() if "[ERROR]" in line
              or ": error: " in line]
    return mark_incomplete(out, failed, cfg.scenario, cfg.controller, errors,
                           note="written by absorber run: the plant wrote no summary of its own")


def _refusal(logs: dict[str, Path]) -> str | None:
    """The refusing node's own one-line reason (`... error: ...` or an ERROR log line)."""
    for name in ("plant_node", "controller_node"):
        for line in _tail(logs.get(name, Path("/nonexistent")), 50).splitlines():
            if ": error: " in line or "[ERROR]" in line:
                return f"{name}: {line.split(': error: ', 1)[-1].split(']: ', 1)[-1]}"
    return None


SUMMARY = "summary.json"


def mark_incomplete(folder: Path, reason: str, scenario: str, controller: str, errors: Sequence[str] = (),
                    note: str = "") -> dict[str, Any] | None:
    """A failed run whose plant wrote no summary still gets one: ``complete: false``, the reason (and the
    nodes' `errors`), written over the placeholder `_reserve_summary` left (no new room needed on a full disk).
    A real summary is kept; None when none could be written (then there is no half summary.json either)."""
    f = Path(folder) / SUMMARY
    if f.exists() and _read_summary(f) is not None:
        return None
    doc: dict[str, Any] = {"complete": False, "aborted": reason, "scenario": scenario, "controller": controller}
    if errors:
        doc["errors"] = list(errors)
    if note:
        doc["note"] = note
    data = json.dumps(doc, indent=2).encode()
    try:
        if f.is_file() and len(data) <= f.stat().st_size:  # over the placeholder
            with open(f, "r+b") as fh:
                fh.write(data)
                fh.truncate(len(data))
        else:
            tmp = f.with_name(SUMMARY + ".tmp")
            tmp.write_bytes(data)
            tmp.replace(f)
    except OSError:
        f.unlink(missing_ok=True)
        return None
    return doc


# ---------------------------------------------------------------- the launch file's arguments
@dataclass(frozen=True)
class LaunchArg:
    """One argument of launch/absorber.launch.py: its default (a string, as launch passes it), what it is
    for, and how its text becomes a typed value (`parse` raises ValueError saying what is allowed)."""

    name: str
    default: str
    doc: str
    parse: Any


def _choice(*allowed: str) -> Any:
    def parse(text: str) -> str:
        if text not in allowed:
            raise ValueError(f"{text!r} is not one of {', '.join(allowed)}")
        return text
    return parse


def _bool(text: str) -> bool:
    v = text.strip().lower()
    if v not in ("true", "false"):
        raise ValueError(f"{text!r} is not a boolean; allowed: true, false")
    return v == "true"


def _number(kind: type, param: str) -> Any:
    """A number in the range of the plant parameter `param` (its one home: `ros.schema.PLANT_PARAMS`)."""
    from .ros.schema import PLANT_PARAMS

    sp = next(p for p in PLANT_PARAMS if p.name == param)

    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise ValueError(f"{text!r} is not {'a number' if kind is float else 'an integer'}; allowed "
                             f"{sp.range_text()}") from None
        lo_ok = sp.lo is None or (v > sp.lo if sp.lo_open else v >= sp.lo)
        if not (math.isfinite(v) and lo_ok and (sp.hi is None or v <= sp.hi)):
            raise ValueError(f"{text!r} is outside {sp.range_text()}")
        return v
    return parse


def _scenario(text: str) -> str:
    from .scenario_file import load_scenario

    load_scenario(text)  # ScenarioError names the key, or lists the known scenarios
    return text


def _strategy(text: str) -> str:
    from .control import controller_names

    if text and text not in controller_names():
        raise ValueError(f"{text!r} is not one of {', '.join(controller_names())} ('' = the scenario's)")
    return text


def _namespace(text: str) -> str:
    from .ros.names import check_namespace as check_ros_namespace  # rclpy's validators, as `absorber run`

    return check_ros_namespace(text).strip("/")


def _text(text: str) -> str:
    return text


def _live_address(text: str) -> str:
    from .live import check_bindable, parse_address

    check_bindable(parse_address(text, "live_address"), "live_address")  # LiveError (a ValueError) says why
    return text


LAUNCH_ARGS: tuple[LaunchArg, ...] = (
    LaunchArg("scenario", "default", "scenario name (default, elastic, noisy, ...) or YAML path", _scenario),
    LaunchArg("strategy", "", "controller (absorber_ros.control; '' = the scenario's controller.strategy)", _strategy),
    LaunchArg("timing", "lockstep", "lockstep or realtime", _choice("lockstep", "realtime")),
    LaunchArg("real_time_factor", "1.0", "realtime mode: simulated seconds per wall second, (0, 100]",
              _number(float, "real_time_factor")),
    LaunchArg("command_timeout", "2.0", "lockstep: wall seconds before a missing command is a missed deadline",
              _number(float, "command_timeout")),
    LaunchArg("abort_after", "10.0", "watchdog: abort the run after this many wall seconds without a command",
              _number(float, "abort_after")),
    LaunchArg("namespace", NS.strip("/"), "namespace of the rig's nodes and topics (its clock and diagnostics move "
              "into it outside the default)", _namespace),
    LaunchArg("record", "true", "record every topic of the rig into <out_dir>/run.mcap (the plant waits for the "
              "recorder); false: summary.json and trace.csv only", _bool),
    LaunchArg("out_dir", "", "run folder ('' = runs/<UTC time>_<scenario>_<strategy>/ here); one holding files is "
              "refused unless overwrite:=true", _text),
    LaunchArg("overwrite", "false", "replace the run folder out_dir as a whole", _bool),
    LaunchArg("wait_for_subscribers", "0", "extra subscribers (recorders) per data topic before the impact, besides "
              "ours", _number(int, "wait_for_subscribers")),
    LaunchArg("prefix", "", "command prefix of both nodes, e.g. 'chrt -f 50' for SCHED_FIFO", _text),
    LaunchArg("live", "false", "serve the rig's topics to Foxglove (the live_view node; add wait_for_subscribers:=1 to "
              "start the impact only once it subscribed)", _bool),
    LaunchArg("live_address", "127.0.0.1:8765", "the live view's WebSocket HOST:PORT (loopback by default; port 0 = "
              "a free one; ports below 1024 refused)", _live_address),
)
"""The launch file declares exactly these (`ros2 launch absorber_ros absorber.launch.py --show-args`)."""
LAUNCHED_BY = "ros2 launch absorber_ros absorber.launch.py"


def parse_launch_args(values: dict[str, str]) -> dict[str, Any]:
    """Every launch argument typed and checked; `RunRefused` names the first bad one and what is allowed."""
    out: dict[str, Any] = {}
    for a in LAUNCH_ARGS:
        text = str(values.get(a.name, a.default))
        try:
            out[a.name] = a.parse(text)
        except ValueError as exc:  # (ScenarioError is one: it names the scenario key itself)
            raise RunRefused(f"launch argument `{a.name}`: {exc}; nothing was started or written") from None
    return out


@dataclass
class LaunchPlan:
    """What the launch file starts, all decided before anything starts (`plan_launch`)."""

    cfg: RunConfig
    out: Path
    """The run folder (as `absorber run`'s: always one; `record:=false` only leaves out the recorder)."""
    staging: Path
    """Where the processes write until the run ends (``OUT.partial-<pid>``), then renamed to `out`."""
    namespace: str
    remappings: list[tuple[str, str]]
    controller_params: dict[str, Any]
    plant_params: dict[str, Any]
    recorder_argv: list[str]
    prefix: str


def plan_launch(values: dict[str, str], cwd: Path | None = None) -> LaunchPlan:
    """The launch file's run for its argument `values`: the same rules as `absorber run` (run folder name,
    refusal, node parameters, what is recorded). Refuses (`RunRefused`) before anything is written."""
    from .run_recording import recorder_arguments
    from .scenario_file import load_scenario

    a = parse_launch_args(values)
    strategy = a["strategy"] or load_scenario(a["scenario"]).controller.strategy
    cfg = RunConfig(scenario=a["scenario"], controller=strategy, timing=a["timing"],
                    real_time_factor=a["real_time_factor"], command_timeout=a["command_timeout"],
                    namespace=a["namespace"], overwrite=a["overwrite"],
                    plant_params={"abort_after": a["abort_after"]})
    ns = check_namespace(cfg.namespace)
    remaps = [] if ns == NS else [("/clock", f"{ns}/clock"), ("/diagnostics", f"{ns}/diagnostics")]
    out = Path(a["out_dir"]).expanduser() if a["out_dir"] else default_run_dir(cfg.scenario, strategy, base=cwd)
    out = out if out.is_absolute() else (cwd or Path.cwd()) / out
    try:
        check_run_dir(out, cfg.overwrite, "out_dir", "overwrite:=true")
    except RunRefused as exc:
        raise RunRefused(f"launch argument `out_dir`: {exc}; nothing was started or written") from None
    staging = staging_dir(out)
    cfg.out_dir = out
    ctrl, plant = node_parameters(cfg, staging, int(a["record"]) + a["wait_for_subscribers"])
    argv = recorder_arguments(cfg, staging, LAUNCHED_BY) if a["record"] else []
    return LaunchPlan(cfg, out, staging, ns, remaps, ctrl, plant, argv, a["prefix"])
