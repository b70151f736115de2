"""Launch one recorded impact: plant_node, controller_node and the MCAP recorder (ROS 2 Jazzy).

    ros2 launch absorber_ros absorber.launch.py scenario:=default strategy:=assumed_kinematics timing:=lockstep
    ros2 launch absorber_ros absorber.launch.py namespace:=rig2 record:=false
    ros2 launch absorber_ros absorber.launch.py --show-args

The arguments, their types and ranges, the run folder and what each node gets are `absorber run`'s
own (`absorber_ros.launcher.LAUNCH_ARGS`, `plan_launch`): every argument is checked before anything
starts (a bad one fails the launch naming it and what is allowed; nothing is written); the run
goes to ``runs/<UTC time>_<scenario>_<strategy>/`` unless `out_dir` is given, and a folder holding
files is refused unless `overwrite:=true`. The processes write into ``OUT.partial-<pid>/``, renamed
to the run folder when they have all exited.

The launch ends when the plant exits after the run. It fails (exit 1, the reason as its last error
line, ``summary.json`` with ``complete: false``) when a node dies or refuses its parameters, or the
run does not complete; `ros2 launch` alone would exit 0 then. Each node stops with this launch
process, even when it is killed by SIGKILL (`absorber_ros.lifeline`).
"""

import json
import os
import signal

from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown
from launch_ros.actions import Node

from absorber_ros.launcher import LAUNCH_ARGS, SUMMARY, LaunchPlan, commit_run, mark_incomplete, plan_launch
from absorber_ros.lifeline import PARENT_ENV
from launch import LaunchDescription

CLEAN_EXIT = (0, -signal.SIGINT, 130)
"""Exit codes of a node stopped by the launch's SIGINT after the run."""


class LaunchFailed(RuntimeError):
    """Raised from an event handler: the one way to make `ros2 launch` exit non-zero (launch 3.4)."""


class RunWatch:
    """Follows the run's processes: the last error line of each, the first failure, the end of the run."""

    def __init__(self, plan: LaunchPlan) -> None:
        self.plan = plan
        self.alive: set[str] = set()
        self.errors: dict[str, str] = {}
        self.failure: str | None = None
        self.ending = False

    def watch(self, name: str, action: Node) -> list:
        """The event handlers of process `name`."""
        self.alive.add(name)
        return [RegisterEventHandler(OnProcessIO(target_action=action, on_stderr=lambda ev: self._on_io(name, ev),
                                                 on_stdout=lambda ev: self._on_io(name, ev))),
                RegisterEventHandler(OnProcessExit(target_action=action,
                                                   on_exit=lambda ev, ctx: self._on_exit(name, ev.returncode)))]

    def _on_io(self, name: str, event) -> None:
        for line in event.text.decode(errors="replace").splitlines():
            if ": error: " in line or "[ERROR]" in line:
                self.errors[name] = line.split(": error: ", 1)[-1].split("]: ", 1)[-1].strip()

    def _reason(self, name: str, code: int, when: str) -> str:
        why = self.errors.get(name)
        return f"{name} exited with code {code} {when}" + (f": {why}" if why else "")

    def _summary(self) -> dict | None:
        try:
            d = json.loads((self.plan.staging / SUMMARY).read_text())
        except (OSError, ValueError):
            return None
        return d if isinstance(d, dict) else None

    def _on_exit(self, name: str, code: int) -> list:
        self.alive.discard(name)
        actions: list = []
        if self.failure is None:
            if name == "plant_node":
                s = self._summary()
                if code != 0:
                    self.failure = self._reason(name, code, "during the run" if s is None else "after the run")
                    if s is not None and s.get("aborted"):
                        self.failure = f"run aborted: {s['aborted']}"
                elif s is None or not s.get("complete"):
                    self.failure = "the run did not complete: plant_node wrote no complete summary"
            elif not self.ending:
                self.failure = self._reason(name, code, "during the run")
            elif code not in CLEAN_EXIT:
                self.failure = self._reason(name, code, "at shutdown")
            if self.failure is not None:
                cfg = self.plan.cfg
                mark_incomplete(self.plan.staging, self.failure, cfg.scenario, cfg.controller)
        if not self.ending:  # the first process to end ends the launch (the plant's end is the normal one)
            self.ending = True
            actions.append(EmitEvent(event=Shutdown(reason=self.failure or "the run is complete")))
        if not self.alive:
            commit_run(self.plan.staging, self.plan.out)
            if self.failure is not None:
                raise LaunchFailed(f"absorber.launch.py: the run failed: {self.failure}; what was recorded is in "
                                   f"{self.plan.out}")
            actions.append(LogInfo(msg=f"absorber.launch.py: run complete; run folder {self.plan.out}"))
        return actions


def _typed(params: dict) -> dict:
    """The node parameters as launch_ros takes them: typed values; an empty list left out (launch_ros cannot
    pass one; the node's default is the empty list)."""
    return {k: v for k, v in params.items() if not (isinstance(v, list) and not v)}


def nodes(context, *_args, **_kwargs) -> list:
    """The rig's processes for the launch arguments in `context` (an OpaqueFunction); a bad argument raises
    here (`RunRefused`), before anything is started or written."""
    values = {a.name: str(context.launch_configurations.get(a.name, a.default)) for a in LAUNCH_ARGS}
    plan = plan_launch(values)
    watch = RunWatch(plan)
    common = {"namespace": plan.namespace, "output": "screen", "remappings": plan.remappings,
              "additional_env": {PARENT_ENV: str(os.getpid()), "PYTHONUNBUFFERED": "1"}}
    controller = Node(package="absorber_ros", executable="controller_node", name="controller_node",
                      prefix=plan.prefix, parameters=[_typed(plan.controller_params)], **common)
    # the plant is the clock: it publishes /clock, its stamps are the simulated time
    plant = Node(package="absorber_ros", executable="plant_node", name="plant_node", prefix=plan.prefix,
                 parameters=[_typed(plan.plant_params)], **common)
    actions: list = [LogInfo(msg=f"absorber.launch.py: scenario {plan.cfg.scenario}, strategy {plan.cfg.controller}, "
                                 f"timing {plan.cfg.timing}; run folder {plan.out}")]
    if plan.recorder_argv:  # the recorder first: the plant waits for it; a recorder that cannot record ends the run
        recorder = Node(package="absorber_ros", executable="recorder", name="absorber_recorder",
                        arguments=plan.recorder_argv, **{**common, "remappings": []})
        actions += [recorder, *watch.watch("recorder", recorder)]
    actions += [controller, *watch.watch("controller_node", controller), plant, *watch.watch("plant_node", plant)]
    return actions


def generate_launch_description() -> LaunchDescription:
    args = [DeclareLaunchArgument(a.name, default_value=a.default, description=a.doc) for a in LAUNCH_ARGS]
    return LaunchDescription([*args, OpaqueFunction(function=nodes)])
