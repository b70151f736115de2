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

plant_node and controller_node are managed (lifecycle) nodes, started with `autostart:=false`; this
file drives their transitions: it configures both (scenario, compiled kernels, safe area, topics),
activates the controller once configured, and activates the plant only when the controller is active
(subscribed, its kernel compiled) and the plant configured; the active plant starts the impact when
the recorder and the controller subscribe to its topics. No run starts against a controller that is
still compiling. A node that refuses a transition (its log says why) fails the launch.

The launch ends when the plant exits after the run. It fails (exit 1, the reason as its last error
line, ``summary.json`` with ``complete: false``) when a node dies or refuses its parameters, or the
run does not complete; `ros2 launch` alone would exit 0 then. Each node stops with this launch
process, even when it is killed by SIGKILL (`absorber_ros.lifeline`).
"""

import json
import os
import signal

from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction, RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessExit, OnProcessIO
from launch.events import Shutdown, matches_action
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from absorber_ros.launcher import (
    LAUNCH_ARGS,
    SUMMARY,
    LaunchPlan,
    commit_run,
    mark_incomplete,
    params_file,
    plan_launch,
)
from absorber_ros.lifeline import PARENT_ENV
from launch import LaunchDescription

CLEAN_EXIT = (0, -signal.SIGINT, 130)
"""Exit codes of a node stopped by the launch's SIGINT after the run."""
RETRY_S = 10.0
"""A transition request whose start the node has not reported (its transition event) within this many seconds is
sent again: launch_ros sends it once, and a request sent while discovery still matches the service can be lost
(seen here: a controller never configured). A repeat that crosses a slow transition is refused by the node."""
READY_TIMEOUT_S = 300.0
"""The plant must be active this long after the start (a cold start compiles the kernels: 35 s seen on a loaded
2-core machine), else the launch fails naming the nodes' states."""
STARTED = {"configure": ("configuring", "inactive", "activating", "active"), "activate": ("activating", "active")}


class LaunchFailed(RuntimeError):
    """Raised from an action of the launch (an exception escaping one is the only way to make `ros2 launch` exit
    non-zero in launch 3.4)."""


class RunWatch:
    """Follows the run's processes: the last error line of each, the first failure, the end of the run."""

    def __init__(self, plan: LaunchPlan) -> None:
        self.plan = plan
        self.alive: set[str] = set()
        self.errors: dict[str, str] = {}
        self.failure: str | None = None
        self.ending = False
        self.ready: set[str] = set()
        self.states: dict[str, str] = {}

    def request(self, name: str, node: LifecycleNode, what: str) -> list:
        """Ask `node` for transition `what` now, and again every `RETRY_S` until the node reports its start."""
        tid = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE}[what]

        def again(ctx) -> list:
            if self.ending or self.states.get(name) in STARTED[what]:
                return []
            return [LogInfo(msg=f"absorber.launch.py: {name} has not started to {what} yet: asking again"),
                    *self.request(name, node, what)]
        return [EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=tid)),
                TimerAction(period=RETRY_S, actions=[OpaqueFunction(function=again)])]

    def managed(self, name: str, node: LifecycleNode, then: list | None = None) -> list:
        """Configure `node` now; `then` once it is configured; a refused transition fails the run."""
        def record(ctx) -> None:
            self.states[name] = ctx.locals.event.goal_state

        def fail(what: str) -> OpaqueFunction:
            return OpaqueFunction(function=lambda ctx: self._fail(f"{name} refused to {what}", name))

        def on(start: str, goal: str, entities: list) -> RegisterEventHandler:
            return RegisterEventHandler(OnStateTransition(target_lifecycle_node=node, start_state=start,
                                                          goal_state=goal, entities=entities))
        return [RegisterEventHandler(OnStateTransition(target_lifecycle_node=node,
                                                       entities=[OpaqueFunction(function=record)])),
                on("configuring", "inactive", then or []), on("configuring", "unconfigured", [fail("configure")]),
                on("activating", "inactive", [fail("activate")]), *self.request(name, node, "configure")]

    def when_ready(self, name: str, plant: LifecycleNode) -> OpaqueFunction:
        """`name` (the plant configured, the controller active) is ready; with both, activate the plant."""
        def ready(ctx) -> list:
            self.ready.add(name)
            if self.ready >= {"plant_node", "controller_node"} and not self.ending:
                return [LogInfo(msg="absorber.launch.py: controller active, plant configured: activating the plant "
                                    "(the impact starts when the recorder and the controller subscribe)"),
                        *self.request("plant_node", plant, "activate")]
            return []
        return OpaqueFunction(function=ready)

    def deadline(self) -> TimerAction:
        """Fail the launch if the plant is not active `READY_TIMEOUT_S` after the start (a hung transition)."""
        def check(ctx) -> list:
            if self.states.get("plant_node") in ("active", "deactivating", "inactive") and "plant_node" in self.ready \
                    and self.states.get("controller_node") == "active":
                return []
            states = ", ".join(f"{n} {self.states.get(n, 'unconfigured')}" for n in ("controller_node", "plant_node"))
            return self._fail(f"the rig was not ready within {READY_TIMEOUT_S:g} s ({states})", "")
        return TimerAction(period=READY_TIMEOUT_S, actions=[OpaqueFunction(function=check)])

    def _fail(self, reason: str, name: str) -> list:
        if self.failure is not None or self.ending:
            return []
        why = self.errors.get(name)
        self.failure = reason + (f": {why}" if why else "")
        cfg = self.plan.cfg
        mark_incomplete(self.plan.staging, self.failure, cfg.scenario, cfg.controller)
        self.ending = True
        return [EmitEvent(event=Shutdown(reason=self.failure))]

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
            if self.failure is not None:  # raised in a task of its own, once every handler has seen this exit
                actions.append(TimerAction(period=0.0, cancel_on_shutdown=False,
                                           actions=[OpaqueFunction(function=self._raise)]))
            else:
                actions.append(LogInfo(msg=f"absorber.launch.py: run complete; run folder {self.plan.out}"))
        return actions

    def _raise(self, ctx) -> None:
        raise LaunchFailed(f"absorber.launch.py: the run failed: {self.failure}; what was recorded is in "
                           f"{self.plan.out}")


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
    managed = {"autostart": False}  # this file drives the transitions
    # parameter files in the run folder, as `absorber run` writes them (launch_ros turns a dict into a file of its
    # own in /tmp that it never removes: two a node, every launch)
    files = {name: str(params_file(plan.staging, name, {**_typed(params), **managed}, plan.namespace))
             for name, params in (("controller_node", plan.controller_params), ("plant_node", plan.plant_params))}
    controller = LifecycleNode(package="absorber_ros", executable="controller_node", name="controller_node",
                               prefix=plan.prefix, parameters=[files["controller_node"]], **common)
    # the plant is the clock: it publishes /clock, its stamps are the simulated time
    plant = LifecycleNode(package="absorber_ros", executable="plant_node", name="plant_node", prefix=plan.prefix,
                          parameters=[files["plant_node"]], **common)
    actions: list = [LogInfo(msg=f"absorber.launch.py: scenario {plan.cfg.scenario}, strategy {plan.cfg.controller}, "
                                 f"timing {plan.cfg.timing}; run folder {plan.out}")]
    if plan.recorder_argv:  # the recorder first: the plant waits for it; a recorder that cannot record ends the run
        recorder = Node(package="absorber_ros", executable="recorder", name="absorber_recorder",
                        arguments=plan.recorder_argv, **{**common, "remappings": []})
        actions += [recorder, *watch.watch("recorder", recorder)]
    if values["live"].strip().lower() == "true":  # a viewer: not watched, its end never ends the run
        actions.append(Node(package="absorber_ros", executable="live_view", name="absorber_live_view",
                            arguments=["--address", values["live_address"], "--namespace",
                                       plan.namespace.strip("/")], **{**common, "remappings": []}))
    actions += [controller, *watch.watch("controller_node", controller), plant, *watch.watch("plant_node", plant)]
    actions += watch.managed("controller_node", controller, watch.request("controller_node", controller, "activate"))
    actions.append(RegisterEventHandler(OnStateTransition(target_lifecycle_node=controller, start_state="activating",
                                                          goal_state="active",
                                                          entities=[watch.when_ready("controller_node", plant)])))
    actions += watch.managed("plant_node", plant, [watch.when_ready("plant_node", plant)])
    actions.append(watch.deadline())
    return actions


def generate_launch_description() -> LaunchDescription:
    args = [DeclareLaunchArgument(a.name, default_value=a.default, description=a.doc) for a in LAUNCH_ARGS]
    return LaunchDescription([*args, OpaqueFunction(function=nodes)])
