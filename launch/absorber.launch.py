"""Launch one recorded impact: plant_node, controller_node and the MCAP recorder (full ROS 2 Jazzy install).

    ros2 launch absorber_ros absorber.launch.py scenario:=default strategy:=assumed_kinematics timing:=lockstep
    ros2 launch absorber_ros absorber.launch.py namespace:=rig2 record:=false

Every run is recorded (`record:=true`): the recorder writes ``<out_dir>/run.mcap``, and the plant
waits for it (`wait_for_subscribers` = 1) before the impact. Without `out_dir` the run goes to
``runs/<UTC time>_<scenario>_<strategy>/`` in the current folder, named the way rosbag2 names its
default bag folder (``2026_12_15-19_25_03_default_assumed_kinematics``). A folder that already holds
a recording is refused unless `overwrite:=true`.

`namespace` puts all nodes into that namespace; outside the default ``absorber`` the clock and the
diagnostics move into it too (``/rig2/clock``), as `absorber_ros.topics.contract` says, so two rigs on
one domain share nothing. The launch ends when the plant exits after the run (`exit_when_done`), and
stops the recorder, which then finishes its file with the plant's summary. Outside ROS, `absorber run`
does the same.
"""

import json
import time
from pathlib import Path

from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch_ros.actions import Node

from absorber_ros.launcher import RUN_TIME_FORMAT, RUNS_DIR
from launch import LaunchDescription

ARGS = (
    ("scenario", "default", "scenario name or YAML path"),
    ("strategy", "assumed_kinematics", "controller name (see absorber_ros.control)"),
    ("timing", "lockstep", "lockstep or realtime"),
    ("real_time_factor", "1.0", "realtime mode: simulated seconds per wall second"),
    ("namespace", "absorber", "namespace of the rig's nodes and topics (clock and diagnostics move into it "
                              "outside the default)"),
    ("record", "true", "record every topic of the rig into <out_dir>/run.mcap (the plant waits for the recorder)"),
    ("out_dir", "", "folder for run.mcap, summary.json and trace.csv ('' = runs/<UTC time>_<scenario>_<strategy>/)"),
    ("overwrite", "false", "replace a recording already in out_dir"),
    ("wait_for_subscribers", "0", "extra subscribers (recorders) per data topic before the impact, besides ours"),
    ("live", "false", "serve the rig's topics to Foxglove (live_view node; add wait_for_subscribers:=1 to start the "
                      "impact only once it subscribed)"),
    ("live_address", "127.0.0.1:8765", "the live view's WebSocket HOST:PORT (loopback by default; 0 = a free port)"),
    ("prefix", "", "command prefix of both nodes, e.g. 'chrt -f 50' for SCHED_FIFO (absorber run --sched-fifo)"),
)
DEFAULT_NS = "absorber"
RECORDING = "run.mcap"
TIME_FORMAT = RUN_TIME_FORMAT
"""rosbag2's default bag name format, in UTC: the same run-folder rule as `absorber run`."""


def _true(text: str) -> bool:
    return text.strip().lower() in ("true", "1", "yes", "on")


def default_out_dir(scenario: str, strategy: str, now: float | None = None, cwd: Path | None = None) -> Path:
    """``runs/<UTC time>_<scenario>_<strategy>`` under `cwd` (a scenario path contributes its stem)."""
    stamp = time.strftime(TIME_FORMAT, time.gmtime(time.time() if now is None else now))
    return (cwd or Path.cwd()) / RUNS_DIR / f"{stamp}_{Path(scenario).stem}_{strategy}"


def _run_metadata(scenario: str, strategy: str, timing: str, rtf: str) -> dict:
    """What `absorber analyze` needs to rebuild the run (as `absorber run` stores it), or a note why not."""
    try:
        from absorber_ros.params import load_scenario
        from absorber_ros.runinfo import run_metadata

        return run_metadata(load_scenario(scenario), strategy, timing=timing, real_time_factor=float(rtf),
                            started_by="ros2 launch absorber_ros absorber.launch.py")
    except Exception as exc:  # the plant refuses a bad scenario itself, naming the key
        return {"scenario": scenario, "controller": strategy, "started_by": "ros2 launch", "error": str(exc)}


def nodes(context, *_args, **_kwargs) -> list:
    """The rig's processes for the launch arguments in `context` (an OpaqueFunction)."""
    cfg = {name: str(context.launch_configurations.get(name, default)) for name, default, _ in ARGS}
    ns = "/" + cfg["namespace"].strip("/")
    remaps = [] if ns == "/" + DEFAULT_NS else [("/clock", f"{ns}/clock"), ("/diagnostics", f"{ns}/diagnostics")]
    record = _true(cfg["record"])
    out_dir = Path(cfg["out_dir"]).resolve() if cfg["out_dir"] else (
        default_out_dir(cfg["scenario"], cfg["strategy"]) if record else None)
    wait = int(cfg["wait_for_subscribers"] or 0) + (1 if record else 0)
    if record and (out_dir / RECORDING).exists() and not _true(cfg["overwrite"]):
        why = (f"out_dir {out_dir} holds a recording already ({RECORDING}); choose another out_dir, or pass "
               "overwrite:=true to replace it. Nothing was started or written.")
        return [LogInfo(msg=f"absorber.launch.py: error: {why}"), EmitEvent(event=Shutdown(reason=why))]
    controller = Node(
        package="absorber_ros", executable="controller_node", namespace=ns, output="screen", remappings=remaps,
        prefix=cfg["prefix"], parameters=[{"scenario": cfg["scenario"], "strategy": cfg["strategy"],
                                           "use_sim_time": True}],
    )
    plant = Node(
        package="absorber_ros", executable="plant_node", namespace=ns, output="screen", remappings=remaps,
        prefix=cfg["prefix"], parameters=[{
            "scenario": cfg["scenario"], "timing": cfg["timing"], "real_time_factor": cfg["real_time_factor"],
            "out_dir": str(out_dir or ""), "wait_for_subscribers": wait,
            "controller_label": cfg["strategy"], "auto_start": True, "exit_when_done": True,
        }],  # the plant is the clock: it publishes /clock, its stamps are the simulated time
    )
    actions = [controller, plant,
               RegisterEventHandler(OnProcessExit(target_action=plant, on_exit=[EmitEvent(event=Shutdown(
                   reason="the plant finished the run"))]))]
    if record:
        out_dir.mkdir(parents=True, exist_ok=True)
        meta = out_dir / "run_metadata.json"
        meta.write_text(json.dumps(_run_metadata(cfg["scenario"], cfg["strategy"], cfg["timing"],
                                                 cfg["real_time_factor"]), indent=1, default=str))
        argv = ["--out", str(out_dir / RECORDING), "--namespace", ns.strip("/"), "--metadata-json", str(meta),
                "--result-json", str(out_dir / "summary.json"), "--counts-json", str(out_dir / "recording.json")]
        if _true(cfg["overwrite"]):
            argv.append("--overwrite")
        recorder = Node(package="absorber_ros", executable="recorder", name="absorber_recorder", namespace=ns,
                        output="screen", arguments=argv)
        # a recorder that cannot record ends the launch: no unrecorded run
        actions[0:0] = [recorder, RegisterEventHandler(OnProcessExit(target_action=recorder, on_exit=[EmitEvent(
            event=Shutdown(reason="the recorder exited"))]))]
    if _true(cfg["live"]):
        actions.append(Node(package="absorber_ros", executable="live_view", name="absorber_live_view", namespace=ns,
                            output="screen", arguments=["--address", cfg["live_address"], "--namespace",
                                                        ns.strip("/")]))
    return actions


def generate_launch_description() -> LaunchDescription:
    args = [DeclareLaunchArgument(name, default_value=default, description=doc) for name, default, doc in ARGS]
    return LaunchDescription([*args, OpaqueFunction(function=nodes)])
