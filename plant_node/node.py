"""PlantNode: the rig over ROS 2 — topic I/O around the ROS-free `PlantSession` (absorber_ros.session).

The session owns the protocol (handshake, lockstep and realtime pacing, the watchdog, run identity,
finishing); the node turns its messages into session calls, publishes what the session asks for, and
writes each run's trace and summary. Parameters are read once into a typed `PlantConfig`; a change
applies at the next start or reset (msgs_doc/protocol.md).

A managed (lifecycle) node, as nodes standing for hardware are: `configure` loads the scenario, compiles
the kernel, tunes the safe area and creates the topics (`_configure`); `activate` makes it ready for
impacts (with `auto_start`, the impact starts once the subscribers are there); an inactive plant
publishes nothing and refuses `start_impact`; `deactivate` is refused while a run is on (`reset`
aborts one); `shutdown` mid-run writes the run as aborted. With `autostart` (default) it configures
and activates itself at start-up.
"""

from __future__ import annotations

import json
import os
import signal
import time
from contextlib import ExitStack, closing
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState, Temperature
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from absorber_ros.errors import AbsorberError, ScenarioError
from absorber_ros.lifeline import parent_alive, parent_pid_from_env, watch_parent
from absorber_ros.params import Scenario
from absorber_ros.physics import kernel as plant_kernel
from absorber_ros.physics.plant import Plant, StepResult
from absorber_ros.ros import params as rp
from absorber_ros.ros import wire
from absorber_ros.ros.convert import (
    CountingPublisher,
    SensorMessages,
    diagnostics,
    dt_ns_of,
    qos,
    relative,
    sent_ranges,
    spec,
    stamp_ns,
)
from absorber_ros.ros.entry import STOP, Transitions, constructed, running, start_managed, state_label, transition
from absorber_ros.ros.fastwait import IDLE_WAIT_S, TakeSet, collect_when_idle, held_collector, idle_wait, scheduler
from absorber_ros.ros.partner import Gate, Partner, graph_lookup
from absorber_ros.ros.schema import PLANT_PARAMS, PlantConfig
from absorber_ros.safety import safe_area_for
from absorber_ros.session import PlantSession, State
from absorber_ros.summary import json_clean

SENSOR_TOPICS = (("sensors/p1", FluidPressure), ("sensors/p2", FluidPressure), ("sensors/T1", Temperature),
                 ("sensors/T2", Temperature), ("sensors/acceleration", AccelStamped),
                 ("sensors/displacement", JointState))
NAME = "absorber_ros: plant_node"
PEER_SETTLE_S = 3.0
"""A plant starts its first run no sooner than this after it joined the graph, so that discovery has shown
it any other run on its domain and namespace (measured here: up to ~3 s on a loaded 2-core machine)."""
ACK_GRACE_S = 10.0
"""At the end, how long the plant waits in all for its subscribers (recorders) to acknowledge everything."""
EXECUTOR_SLACK_NS = 1_000_000
"""Realtime: the executor runs mid-run only when the next sample is due at least this far ahead."""


class PlantNode(Transitions, LifecycleNode):
    """Publishes the rig's sensors, truth and clock; follows its controller's valve commands; scores each run."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant_node", namespace="absorber", **kwargs)
        constructed(self, self._construct)

    def _construct(self) -> None:
        """What lives as long as the process: parameters, services, the parent watch; then `autostart`."""
        rp.declare(self, PLANT_PARAMS)
        self.exit_code = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.configured = self.active = self.waiting = False
        self._subs_gen = 0
        self._pending: Scenario | None = None
        self._params_changed = False
        self._parent_gone = False
        self.summary: dict[str, Any] | None = None
        self.own_services = [self.create_service(Trigger, "start_impact", self._srv_start),
                             self.create_service(Trigger, "reset", self._srv_reset)]
        self.add_on_set_parameters_callback(self._on_params)
        watch_parent(self._on_parent_death, death_signal=signal.SIGUSR1, handle=True)
        start_managed(self)

    # ------------------------------------------------------------------ lifecycle
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return transition(self, "shutdown", self._lifecycle_shutdown)

    def _run_on(self) -> bool:
        return self.configured and self.session.state in (State.RUNNING, State.FINISHING)

    def _activate(self) -> str | None:
        self.active = True
        self.waiting = self.cfg.auto_start
        self._start_wall = time.monotonic()
        self.get_logger().info("active: " + ("the impact starts once the subscribers are there" if self.waiting
                                             else "ready for start_impact"))
        return None

    def _deactivate(self) -> str | None:
        if self._run_on():
            return (f"run {self.session.run_tag} is on (step {self.session.k}); it ends by itself, or `reset` "
                    "aborts it (written as aborted)")
        self.active = self.waiting = False
        self.get_logger().info("inactive: publishes nothing, refuses start_impact")
        return None

    def _unconfigure(self) -> None:
        """Destroy what `configure` created (also a half-done configure): back to unconfigured."""
        self.active = self.waiting = self.configured = False
        pubs = [*getattr(self, "data_pubs", ()),
                *(getattr(self, n) for n in ("pub_clock", "pub_diag") if hasattr(self, n))]
        for p in pubs:  # the rclpy publisher inside each `CountingPublisher`
            self.destroy_publisher(p.pub if isinstance(p, CountingPublisher) else p)
        for s in getattr(self, "loop_subs", ()):
            self.destroy_subscription(s)
        if hasattr(self, "_watch"):
            self.destroy_timer(self._watch)
        for name in ("data_pubs", "sensor_pubs", "pub_clock", "pub_diag", "pub_truth", "pub_actual", "loop_subs",
                     "_watch"):
            self.__dict__.pop(name, None)
        self._subs_gen += 1

    def _lifecycle_shutdown(self) -> str | None:
        """`shutdown`: a run that is on is written as aborted; then the process ends (`StopRequest`)."""
        if self._run_on():
            self.session.abort("lifecycle shutdown mid-run")
            self._finish(publish=False)
        STOP.request("lifecycle shutdown")
        return None

    def _configure(self) -> None:
        """`configure`: the scenario, the kernel, the safe area, the topics and the session."""
        self._born = time.monotonic()
        self.s, self.specs = rp.load_node_scenario(self)

        def pub(short: str, typ: type) -> Any:
            t = spec(short)
            return CountingPublisher(self.create_publisher(typ, relative(t.name), qos(t.qos)))

        self.sensor_pubs = [pub(n, t) for n, t in SENSOR_TOPICS]
        self.pub_actual = pub("valve/actual", JointState)
        self.pub_truth = pub("truth", JointState)
        self.pub_clock = pub("/clock", ClockMsg)
        self.pub_diag = pub("/diagnostics", DiagnosticArray)
        self.data_pubs = [*self.sensor_pubs, self.pub_actual, self.pub_truth]
        cmd = spec("valve/command")
        self.loop_subs = [self.create_subscription(JointTrajectory, relative(cmd.name), self._on_command,  # type: ignore[arg-type]
                                                   qos(cmd.qos), raw=True)]
        self.cmd_topic = self.resolve_topic_name(relative(cmd.name))
        self.sensor_topic = self.resolve_topic_name(relative(spec("sensors/p1").name))
        sig = spec("controller/signals")
        self.loop_subs.append(self.create_subscription(JointState, relative(sig.name), self._on_signals,  # type: ignore[arg-type]
                                                       qos(sig.qos)))
        self.gate = Gate(Partner((self.cmd_topic, self.resolve_topic_name(relative(sig.name))), "controller_node",
                                 self.get_namespace(), graph_lookup(self)), self._partner_report, writers_known=False)
        self._pending = None
        self._params_changed = False
        self.__dict__.pop("session", None)  # a new configure: a new plant id
        self._setup(self.s)
        self._watch = self.create_timer(0.005, self._on_watch, clock=self._steady)
        self._start_wall = time.monotonic()
        self.last_diag_k = -1
        self.summary = None
        self._written = 0
        self._subs_gen += 1
        self.configured = True
        # ASCII only: launch_testing prints the output of a process that died before its tests ended decoded as ASCII
        # (a "mm²" here turned such a report into a UnicodeDecodeError)
        self.get_logger().info(f"scenario {self.s.name}: dt {self.s.control.step:g} s, timing "
                               f"{self.cfg.session.pacing}, safe area {self.cfg.session.safe_area * 1e6:.3f} mm^2, "
                               f"hold {self.cfg.session.hold_steps} steps, scheduler {scheduler()}; configured "
                               "(inactive)")

    # ------------------------------------------------------------------ setup
    def _setup(self, s: Scenario) -> None:
        self.s = s
        if not hasattr(self, "session") and plant_kernel.cold():
            self.get_logger().info(plant_kernel.COMPILE_NOTE)
        plant = Plant(s)
        warm = plant.warm_up()
        if warm > 0.01:
            self.get_logger().info(f"plant kernel ready ({warm:.2f} s to compile or load)")
        self.cfg = PlantConfig.from_values({sp.name: rp.value(self, sp.name) for sp in PLANT_PARAMS}, s,
                                           safe_area_for(s), self._where())
        self.dt_ns = dt_ns_of(s.control.step)
        sp = s.sensors
        self.msgs = SensorMessages([sp.pressure.noise ** 2, sp.pressure.noise ** 2, sp.temperature.noise ** 2,
                                    sp.temperature.noise ** 2])
        old = getattr(self, "session", None)
        self.session = PlantSession(s, self.cfg.session, self, plant,
                                    plant_id=old.plant_id if old is not None else None)
        if old is not None:
            self.session.runs = old.runs

    @property
    def state(self) -> State:
        return self.session.state

    def _ready(self) -> bool:
        if time.monotonic() - self._born < PEER_SETTLE_S:
            return False
        extra = self.cfg.wait_for_subscribers
        ctrl = 1 if self.cfg.wait_for_controller else 0
        for i, p in enumerate(self.data_pubs):
            need = extra + (ctrl if i < len(self.sensor_pubs) else 0)
            if p.get_subscription_count() < need:
                return False
        if self.pub_clock.get_subscription_count() < self._clock_need(extra):  # else a recorder misses the first ticks
            return False
        return not ctrl or self.loop_subs[0].get_publisher_count() >= 1  # matched, not just in the graph

    def _clock_need(self, extra: int) -> int:
        """Subscribers /clock must have matched: the `extra` ones, plus the controller's own where it follows the
        simulated clock (``use_sim_time``, as `absorber run` starts it), which alone must not count as a recorder."""
        ns = self.get_namespace()
        ctrl = sum(1 for e in self.get_subscriptions_info_by_topic(self.pub_clock.topic_name)
                   if e.node_name == "controller_node" and e.node_namespace == ns)
        return extra + ctrl

    def _missing(self) -> str:
        """What `_ready` still waits for, in words."""
        extra, ctrl = self.cfg.wait_for_subscribers, 1 if self.cfg.wait_for_controller else 0
        short = [p.topic_name for i, p in enumerate(self.data_pubs)
                 if p.get_subscription_count() < extra + (ctrl if i < len(self.sensor_pubs) else 0)]
        if self.pub_clock.get_subscription_count() < self._clock_need(extra):
            short.append(self.pub_clock.topic_name)
        if ctrl and self.loop_subs[0].get_publisher_count() < 1:
            short.append(f"{self.cmd_topic} (no publisher)")
        if short:
            return f"no controller_node / too few subscribers on {', '.join(short)}"
        return "discovery settling" if time.monotonic() - self._born < PEER_SETTLE_S else "the subscribers"

    def _peer_problem(self, starting: bool = False) -> str | None:
        """Another plant or controller on this domain and namespace: the runs would mix. Before a run,
        a second publisher of the sensor topics counts too (a node name may still be undiscovered)."""
        ns = self.get_namespace()
        names = self.get_node_names_and_namespaces()
        plants = sum(1 for n, s in names if n == "plant_node" and s == ns)
        ctrls = sum(1 for n, s in names if n == "controller_node" and s == ns)
        if starting:
            plants = max(plants, self.count_publishers(self.sensor_topic))
        if plants <= 1 and ctrls <= 1:
            return None
        return f"another absorber run is on {self._where()} ({plants} plant_node and {ctrls} controller_node there)"

    def _where(self) -> str:
        dom = os.environ.get("ROS_DOMAIN_ID", "0")
        return (f"ROS_DOMAIN_ID {dom}, namespace {self.get_namespace()}: runs on one domain and namespace mix their "
                "messages. Use another domain (absorber run --domain-id N) or namespace (absorber run --namespace NS)")

    def _begin(self) -> None:
        if self._pending is not None or self._params_changed:
            self._setup(self._pending if self._pending is not None else self.s)
            self._pending = None
            self._params_changed = False
        problem = self._peer_problem(starting=True)
        if problem is not None:
            self._refuse(problem)
            return
        self.waiting = False
        self.summary = None
        self.wall0 = time.monotonic()
        for p in (*self.data_pubs, self.pub_clock):
            p.begin()
        self.session.begin(time.perf_counter_ns())
        self.gate.new_run()
        self.gate.watch(0)
        self._diag("ok", f"run {self.session.run_tag} started", force=True)
        self.get_logger().info(f"run {self.session.run_tag} started")

    # ------------------------------------------------------------------ Port (what the session asks)
    def publish(self, res: StepResult, run_tag: str) -> None:
        """Sample `res`: the six sensor topics first (the controller starts on them), then /clock, truth and
        the actual opening, sent while the controller computes."""
        m = self.msgs
        if m.tag != run_tag:
            m.set_run(run_tag)
        m.fill(res.sample.step * self.dt_ns, res.sample, res.truth)
        for p, msg in zip(self.sensor_pubs, m.sensors, strict=True):
            p.publish(msg)
        self.pub_clock.publish(m.clock)
        self.pub_truth.publish(m.truth)
        self.pub_actual.publish(m.actual)

    def report(self, level: str, message: str) -> None:
        if level == "error":
            self.get_logger().error(message)
        self._diag(level, message, force=True)

    def _partner_report(self, level: str, message: str) -> None:
        self.get_logger().warn(message)
        self._diag(level, message, force=True)

    # ------------------------------------------------------------------ hot path
    def _on_command(self, buf: bytes, info: Any) -> None:
        """A valve command, taken raw (`wire.trajectory_profile`), from the controller's writer only."""
        now = time.perf_counter_ns()
        sess = self.session
        if sess.state is not State.RUNNING:
            return
        if not self.gate.admit(0, info):
            sess.on_foreign_writer()
            return
        try:
            ns, prof = wire.trajectory_profile(buf)
            tag = wire.frame_tag(buf)
        except (AbsorberError, wire.WireError) as exc:
            sess.on_bad_command(str(exc))
            return
        sess.on_command(ns, tag, prof, now)
        self._after_session()
        self._periodic_diag()

    def _on_signals(self, msg: JointState, info: Any) -> None:
        if not self.gate.admit(1, info):
            self.session.on_foreign_writer()
            return
        tag = msg.header.frame_id.split("/", 1)[0] if "/" in msg.header.frame_id else ""
        self.session.on_signals(stamp_ns(msg.header.stamp), tag, tuple(msg.position))

    def _after_session(self) -> None:
        """Act on a state the session reached: finish, abort, fail."""
        st = self.session.state
        if st is State.DONE or st is State.ABORTED:
            self._finish()
        elif st is State.FAILED:
            self._fail(self.session.abort_reason or "run failed")

    # ------------------------------------------------------------------ watchdog, start, finish
    def _on_watch(self) -> None:
        if self.waiting:
            if self._ready():
                self._begin()
            elif time.monotonic() - self._start_wall > self.cfg.session.start_timeout_s:
                if not self.cfg.auto_start:  # a manual start keeps waiting, and says so once per start_timeout
                    self._start_wall = time.monotonic()
                    self._partner_report("warn", f"start_impact waits: {self._missing()} after start_timeout "
                                         f"({self.cfg.session.start_timeout_s:g} s); the impact starts as soon "
                                         "as they are there (reset cancels)")
                    return
                self.waiting = False
                self._fail("subscribers did not appear within start_timeout "
                           f"({self.cfg.session.start_timeout_s} s): need the controller on every sensor topic "
                           f"and {self.cfg.wait_for_subscribers} extra subscriber(s) per data topic")
            return
        sess = self.session
        if sess.state in (State.RUNNING, State.FINISHING):
            sess.tick(time.perf_counter_ns())
            self._after_session()

    def _refuse(self, reason: str) -> None:
        """Refused before the run began: nothing written, exit 2."""
        self._stop_with(2, reason)

    def _fail(self, reason: str) -> None:
        """The run could not go on (no controller, no subscribers): exit 1."""
        self._stop_with(1, reason)

    def _stop_with(self, code: int, reason: str) -> None:
        self.get_logger().error(reason)
        self._diag("error", reason, force=True)
        self.waiting = False
        self.exit_code = code
        self._shutdown_soon()

    def _on_parent_death(self) -> None:
        """The launcher died (signal handler or watch thread): only record it and ask the loop to stop
        (`StopRequest`); `destroy_node` then writes the run, marked aborted."""
        self._parent_gone = True
        STOP.request("the launching process died")

    def _write(self, d: Path, trace: Any, summary: dict[str, Any]) -> None:
        d.mkdir(parents=True, exist_ok=True)
        trace.write_csv(d / "trace.csv")
        lat = np.asarray(self.session.latency_ns, dtype=float) * 1e-3
        np.savetxt(d / "latency_us.csv", lat, fmt="%.3f", header="sensor-to-command latency per step, us (wall)")
        tmp = d / "summary.json.tmp"
        tmp.write_text(json.dumps(json_clean(summary), indent=2))
        tmp.replace(d / "summary.json")

    def destroy_node(self) -> None:
        """A stop mid-run (SIGINT, SIGTERM, the launcher's death) still writes the run, marked aborted."""
        sess = self.session if self.configured else None
        if sess is not None and sess.runs and self._written != sess.runs and \
                sess.state in (State.RUNNING, State.FINISHING, State.ABORTED):
            ppid = parent_pid_from_env()
            gone = self._parent_gone or (ppid is not None and not parent_alive(ppid))
            sess.abort("the launching process died" if gone else "the plant was stopped mid-run (signal or shutdown)")
            self._finish(publish=False)
        super().destroy_node()

    def _finish(self, publish: bool = True) -> None:
        sess = self.session
        self._written = sess.runs
        if sess.refused:  # another run met this one before its impact: nothing to keep, a refusal
            self._refuse(sess.abort_reason or "another run on this rig's topics")
            return
        res = sess.res
        if publish and self.context.ok():
            # the final state closes the recorded run: truth, actual opening and clock only (no sensor
            # sample, so the controller is not asked for another command)
            self.msgs.fill(res.sample.step * self.dt_ns, res.sample, res.truth)
            self.pub_clock.publish(self.msgs.clock)
            self.pub_truth.publish(self.msgs.truth)
            self.pub_actual.publish(self.msgs.actual)
        wall = time.monotonic() - self.wall0
        label = self.cfg.controller_label or "unknown"
        aborted = sess.state is State.ABORTED
        trace, summ = sess.finish(label, wall)
        m = summ.to_dict()
        m["published_seq"] = sent_ranges((*self.data_pubs, self.pub_clock))  # what a recorder must hold
        self.summary = m
        if self.cfg.out_dir:
            try:
                self._write(Path(self.cfg.out_dir), trace, m)
            except OSError as exc:
                self.get_logger().error(f"could not write the run to {self.cfg.out_dir}: {exc}")
                self.exit_code = 1
        steps = summ.run.steps
        missed = summ.timing.missed_deadlines if summ.timing else 0
        if aborted:
            self.exit_code = 1
            if publish and self.context.ok():
                self._diag("error", f"run aborted after {steps} steps: {sess.abort_reason}", force=True)
            self.get_logger().error(f"run aborted after {steps} steps: {sess.abort_reason}")
        else:
            self._diag("ok" if missed == 0 else "warn", f"run complete: {steps} steps, {missed} missed deadlines",
                       force=True)
            self.get_logger().info(f"run complete: {steps} steps in {wall:.3f} s, missed {missed}, "
                                   f"peak deceleration {m['peak_deceleration']:.3f} m/s^2")
            t = summ.timing
            if t is not None and t.period_us is not None and t.latency_us.median is not None \
                    and t.latency_us.median > t.period_us:
                self.get_logger().warn(f"the wall period dt / real_time_factor ({t.period_us:.0f} us) is shorter "
                                       f"than the loop's sensor-to-command latency (median {t.latency_us.median:.0f}"
                                       " us): lower real_time_factor or raise control.step")
        if not publish:
            return
        if self.cfg.exit_when_done or self._parent_gone:
            self._shutdown_soon()
        else:
            sess.state = State.IDLE

    def _shutdown_soon(self) -> None:
        # let the recorders get the tail: a stalled one catches up from the publishers' history, for up to
        # ACK_GRACE_S in all (what it still lacks then, it reports: recording.json `missing`)
        t_end = time.monotonic() + ACK_GRACE_S
        for p in (*self.data_pubs, self.pub_clock, self.pub_diag):
            if p.get_subscription_count():
                p.wait_for_all_acked(Duration(seconds=max(0.05, t_end - time.monotonic())))
        self.create_timer(0.05, self._shutdown, clock=self._steady)

    def _shutdown(self) -> None:
        from rclpy.utilities import try_shutdown

        try_shutdown(context=self.context)

    # ------------------------------------------------------------------ diagnostics
    def _periodic_diag(self) -> None:
        if self.session.k - self.last_diag_k >= self.cfg.diagnostics_period:
            self.gate.watch(0, self.count_publishers(self.cmd_topic))  # a second command writer, reported at once
            c = self.session.c
            clean = c.missed == 0 and c.bad == 0 and c.foreign == 0
            self._diag("ok" if clean else "warn", "running")

    def _diag(self, level: str, message: str, force: bool = False) -> None:
        sess = self.session
        self.last_diag_k = sess.k
        c = getattr(sess, "c", None)
        vals: dict[str, object] = {"state": str(sess.state), "scenario": self.s.name,
                                   "timing": str(self.cfg.session.pacing), "step": sess.k,
                                   "run_id": sess.run_tag if sess.runs else ""}
        if c is not None:
            vals.update(missed_deadlines=c.missed, bad_commands=c.bad, late_commands=c.late,
                        foreign_messages=c.foreign, safe_fallback_steps=c.safe, overruns=c.overruns,
                        clamped_commands=sess.run.clamped if sess.run is not None else 0)
        if self.context.ok() and self.active:  # (a stop mid-run still reports through the log; inactive: silent)
            self.pub_diag.publish(diagnostics(sess.k * self.dt_ns, NAME, level, message, vals))

    # ------------------------------------------------------------------ services and parameters
    def _srv_start(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if not self.active:
            resp.success, resp.message = False, (f"plant_node is {state_label(self)}: start_impact needs it active "
                                                 f"(ros2 lifecycle set {self.get_fully_qualified_name()} activate)")
            return resp
        if self.state in (State.RUNNING, State.FINISHING) or self.waiting:
            resp.success, resp.message = False, "a run is already " + ("waiting" if self.waiting else "running")
            return resp
        self.waiting = True
        self._start_wall = time.monotonic()
        resp.success = True
        resp.message = "impact starts as soon as the subscribers are there" if not self._ready() else "impact started"
        return resp

    def _srv_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if not self.configured:
            resp.success, resp.message = False, f"plant_node is {state_label(self)}: nothing to reset (configure it)"
            return resp
        was = self.state
        self.waiting = False
        if was in (State.RUNNING, State.FINISHING):
            self.session.abort("run aborted by reset")
            self._finish()
        self._setup(self._pending if self._pending is not None else self.s)
        self._pending = None
        self._params_changed = False
        resp.success, resp.message = True, f"rig reset (was {was}); scenario {self.s.name}"
        if not (self.cfg.exit_when_done and was in (State.RUNNING, State.FINISHING)):
            self._diag("ok", "rig reset", force=True)
        return resp

    def _on_params(self, params: list[Any]) -> SetParametersResult:
        if (why := rp.runtime_refusal(self, params)) is not None:
            return SetParametersResult(successful=False, reason=why)
        names = {sp.name for sp in self.specs} if self.configured else set()
        changes = {p.name: p.value for p in params if p.name in names}
        own = {sp.name: sp for sp in PLANT_PARAMS}
        for p in params:
            sp = own.get(p.name)
            if sp is not None and sp.choices:
                try:
                    rp.check_choice(sp, p.value)
                except ScenarioError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        if any(p.name in own for p in params):
            self._params_changed = True
        if changes:
            try:
                self._pending = rp.scenario_with(self, self.specs, changes)
            except AbsorberError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if self._run_on():
            self.get_logger().info(f"parameter change accepted, applied at the next start: "
                                   f"{', '.join(p.name for p in params)}")
        return SetParametersResult(successful=True, reason="applied at the next start")

    def spin(self, executor: Any) -> None:
        """Spin until shutdown. While a run is on (executor `fast`), wait on the loop's own wait set and
        wake at each deadline; the executor (services, parameters) runs between runs, mid-run at once when
        a request to the plant's own services waits (`reset` aborts the run then), else at most once a
        second where it fits (`PlantSession.has_slack`)."""
        if rp.value(self, "executor") != "fast":
            while running(self.context):
                wake = self.session.next_wakeup_ns(time.perf_counter_ns()) * 1e-9 if self.configured else 0.005
                executor.spin_once(timeout_sec=wake)
                if self.configured:
                    self._on_watch()
            return
        with ExitStack() as stack, held_collector():
            last = time.monotonic()
            gen = -1
            while running(self.context):
                if not self.configured:  # any request, parameter or stop wakes the executor
                    collect_when_idle()
                    executor.spin_once(timeout_sec=IDLE_WAIT_S)
                    continue
                sess = self.session
                if sess.state is not State.RUNNING:
                    collect_when_idle()
                    executor.spin_once(timeout_sec=idle_wait(self._watch, sess.state is State.IDLE
                                                             and not self.waiting))
                    continue
                if gen != self._subs_gen:  # (re)configured: the loop's wait set on the new subscriptions
                    stack.close()
                    fast = stack.enter_context(closing(TakeSet(self, self.loop_subs, self.own_services)))
                    gen, self.gate.writers_known = self._subs_gen, fast.writers_known
                if fast.poll(sess.next_wakeup_ns(time.perf_counter_ns())) < 0:
                    break
                sess.tick(time.perf_counter_ns())
                self._after_session()
                now = time.monotonic()
                if fast.service_ready or (now - last > 1.0 and sess.has_slack(time.perf_counter_ns(),
                                                                               EXECUTOR_SLACK_NS)):
                    last = now
                    executor.spin_once(timeout_sec=0.0)

