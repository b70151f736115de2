"""ControllerNode: assembles each step's sensor sample by stamp and runs the selected controller.

It subscribes to the six sensor topics only (never the truth) and hands every value, with the run id
its frame carries, to the ROS-free `SampleAssembler`, which binds to one plant run, resets the
controller only on that plant's next run, and drops foreign messages (counted). The answer is the
valve command for that step (stamped with the sample's stamp, framed with the run id) plus the signal
vector; a controller that raises falls back to the safe area. A strategy or scenario change during
an impact is deferred to the next run.

A managed (lifecycle) node: `configure` loads the scenario, builds the controller and compiles its
kernel, and creates the publishers; `activate` subscribes to the sensor topics (so a plant that waits
for its controller never starts against one still compiling or inactive); `deactivate` unsubscribes,
refused while a run is on. With `autostart` (default) it configures and activates itself.
"""

from __future__ import annotations

import math
import signal
import time
from contextlib import ExitStack, closing
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import FluidPressure, JointState, Temperature
from trajectory_msgs.msg import JointTrajectory

from absorber_ros.assembly import SampleAssembler
from absorber_ros.control import STAGES, ControllerConfig, StepCommand, controller_names, make_controller
from absorber_ros.control import kernel as control_kernel
from absorber_ros.errors import AbsorberError, ScenarioError
from absorber_ros.lifeline import watch_parent
from absorber_ros.physics.kernel import COMPILE_NOTE
from absorber_ros.physics.plant import SENSOR_CHANNELS, SensorSample, ValveCommand
from absorber_ros.ros import params as rp
from absorber_ros.ros import wire
from absorber_ros.ros.convert import (
    CommandMessage,
    SignalMessage,
    diagnostics,
    dt_ns_of,
    qos,
    relative,
    spec,
)
from absorber_ros.ros.entry import STOP, Transitions, constructed, running, start_managed
from absorber_ros.ros.fastwait import IDLE_WAIT_S, TakeSet, collect_when_idle, held_collector, scheduler
from absorber_ros.ros.partner import Gate, Partner, graph_lookup
from absorber_ros.ros.schema import CONTROLLER_PARAMS
from absorber_ros.topics import celsius_to_kelvin

NAME = "absorber_ros: controller_node"
NAN = math.nan


CHANNELS = (("sensors/p1", FluidPressure), ("sensors/p2", FluidPressure), ("sensors/T1", Temperature),
            ("sensors/T2", Temperature), ("sensors/acceleration", AccelStamped), ("sensors/displacement", JointState))
"""The six sensor topics in `SensorSample` order; each is taken raw and read by `wire.READERS`."""
N_CH = len(CHANNELS)


def ensure_safe(out: Any, cfg: ControllerConfig, step: int) -> tuple[StepCommand, str]:
    """The controller's answer if it is a usable `StepCommand`, else the safe area and the reason."""
    if not isinstance(out, StepCommand):
        return StepCommand(ValveCommand.constant(cfg.safe_area, step), "safe",
                           fault=f"controller returned {type(out).__name__}"), "bad controller output"
    return out, ""


class ControllerNode(Transitions, LifecycleNode):
    """Runs one `Controller` against the sensor topics; publishes its command, signals and diagnostics."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller_node", namespace="absorber", **kwargs)
        constructed(self, self._construct)

    def _construct(self) -> None:
        """What lives as long as the process: parameters, the parent watch; then `autostart`."""
        rp.declare(self, CONTROLLER_PARAMS)
        self.exit_code = 0
        self.configured = self.active = False
        self.sensor_subs: list[Any] = []
        self._subs_gen = 0
        self.add_on_set_parameters_callback(self._on_params)
        watch_parent(self._on_parent_death, death_signal=signal.SIGUSR1, handle=True)
        start_managed(self)

    # ------------------------------------------------------------------ lifecycle
    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._unsubscribe()
        STOP.request("lifecycle shutdown")
        return TransitionCallbackReturn.SUCCESS

    def _activate(self) -> str | None:
        """Subscribe to the six sensor topics: from now on the plant sees its controller."""
        for i, (short, typ) in enumerate(CHANNELS):
            t = spec(short)
            self.sensor_subs.append(self.create_subscription(typ, relative(t.name), self._make_cb(i, t.type),
                                                             qos(t.qos), raw=True))
        self._subs_gen += 1
        self.active = True
        self.get_logger().info(f"active: {self.controller.name} answers the sensor topics")
        return None

    def _deactivate(self) -> str | None:
        if self._mid_run():
            return f"run {self.run_tag} is on; deactivate when it has ended"
        self._unsubscribe()
        self.get_logger().info("inactive: not subscribed to the sensor topics")
        return None

    def _unsubscribe(self) -> None:
        for s in self.sensor_subs:
            self.destroy_subscription(s)
        self.sensor_subs = []
        self._subs_gen += 1
        self.active = False

    def _unconfigure(self) -> None:
        """Destroy what `configure` created (also a half-done configure): back to unconfigured."""
        self._unsubscribe()
        for name in ("pub_cmd", "pub_sig", "pub_diag"):
            if name in self.__dict__:
                self.destroy_publisher(self.__dict__.pop(name))
        self.configured = False

    def _configure(self) -> None:
        """`configure`: the scenario, the controller and its compiled kernel, the publishers."""
        self.s, self.specs = rp.load_node_scenario(self)
        strategy = str(rp.value(self, "strategy"))
        if strategy not in controller_names():
            raise ScenarioError("strategy", f"{strategy!r} is not one of {', '.join(controller_names())}")
        self._build(self.s, strategy)
        cmd, sig = spec("valve/command"), spec("controller/signals")
        self.pub_cmd = self.create_publisher(JointTrajectory, relative(cmd.name), qos(cmd.qos))
        self.pub_sig = self.create_publisher(JointState, relative(sig.name), qos(sig.qos))
        d = spec("/diagnostics")
        self.pub_diag = self.create_publisher(DiagnosticArray, d.name, qos(d.qos))
        self.gate = Gate(Partner([self.resolve_topic_name(relative(spec(c).name)) for c, _ in CHANNELS], "plant_node",
                                 self.get_namespace(), graph_lookup(self)), self._partner_report, writers_known=False)
        self.asm = SampleAssembler(self._answer)
        self.asm.on_new_run = self._on_new_run
        self.run_tag = ""
        self._deferred = False
        """A change waits for the next run, which is then built from the parameters as they are at its start."""
        self.steps = self.faults = self.bad_inputs = self.bad_messages = 0
        self.last_fault = ""
        self.last_notes: tuple[str, ...] = ()
        self.bridged = 0
        self.last_diag = -(10**9)
        self.in_fault = False
        self.configured = True
        self.get_logger().info(f"scenario {self.s.name}, strategy {self.controller.name}, scheduler {scheduler()}; "
                               "configured (inactive)")

    def _on_parent_death(self) -> None:
        """The launcher died (signal handler or watch thread): only ask the loop to stop (`StopRequest`)."""
        STOP.request("the launching process died")

    def _partner_report(self, level: str, message: str) -> None:
        self.get_logger().warn(message)
        self._diag(0, level, message)

    def _on_new_run(self, tag: str) -> None:
        """Sample 0 of a new run of the bound plant (or of the first plant): a clean controller."""
        if self._deferred:  # the parameters as they are now: every change in the order received
            self._deferred = False
            self._build(rp.scenario_with(self, self.specs, {}), str(rp.value(self, "strategy")))
            self.get_logger().info(f"controller rebuilt for the new run: {self.controller.name}")
        self.gate.new_run()
        self.controller.reset()
        self.run_tag = tag

    def _build(self, s: Any, strategy: str) -> None:
        self.s = s
        self.diag_period = int(rp.value(self, "diagnostics_period"))
        self.cfg = ControllerConfig.from_scenario(s)
        self.controller = make_controller(strategy, s, self.cfg)
        self.controller.reset()
        if not hasattr(self, "controller_built") and control_kernel.cold():
            self.get_logger().info(COMPILE_NOTE)
        self.controller_built = True
        warm = control_kernel.warm_up((s, strategy))  # not on the first steps after the impact (realtime deadlines)
        if warm > 0.01:
            self.get_logger().info(f"controller kernel ready ({warm:.2f} s to compile or load)")
        self.dt = s.control.step
        self.dt_ns = dt_ns_of(self.dt)
        self.cmd_msg = CommandMessage(self.dt)
        self.sig_msg = SignalMessage()

    def _make_cb(self, i: int, type_name: str) -> Any:
        read = wire.READERS[type_name]
        kelvin = CHANNELS[i][1] is Temperature  # the message carries °C, the core works in K

        def cb(buf: bytes, info: Any) -> None:
            if not self.gate.admit(i, info):  # not the plant's writer: foreign, whatever run id it copies
                self.asm.n.foreign += 1
                return
            try:
                ns, v = read(buf)
                tag = wire.frame_tag(buf)
            except wire.WireError as exc:  # no stamp to file it under: the sample goes out incomplete
                self.bad_messages += 1
                self.last_fault = f"unreadable {CHANNELS[i][0]} message: {exc}"
                return
            self.asm.add(ns, i, celsius_to_kelvin(v) if kelvin else v, tag, time.perf_counter_ns())
        return cb

    # ------------------------------------------------------------------ answer
    def _answer(self, ns: int, vals: list[float]) -> None:
        step = (ns + self.dt_ns // 2) // self.dt_ns
        sample = SensorSample(step * self.dt, step, *vals)
        t0 = time.perf_counter_ns()
        reason = ""
        try:
            out, reason = ensure_safe(self.controller.step(sample), self.cfg, step)
        except Exception as exc:  # the node keeps running whatever the controller does
            out = StepCommand(ValveCommand.constant(self.cfg.safe_area, step), "safe",
                              fault=f"controller raised {type(exc).__name__}: {exc}")
            reason = "controller raised"
        us = (time.perf_counter_ns() - t0) * 1e-3
        prof = out.command.profile
        if not all(math.isfinite(a) for a in prof):
            prof = (self.cfg.safe_area,)
            reason = reason or "non-finite command"
        tag = self.run_tag
        self.pub_cmd.publish(self.cmd_msg.fill(ns, prof, tag))
        st = STAGES.index(out.stage) if out.stage in STAGES else -1
        fault = bool(out.fault) or bool(reason)
        self.pub_sig.publish(self.sig_msg.fill(ns, (out.a_opt, out.dF, out.a_pred, float(st), us, float(fault),
                                                     out.A_act_pred, out.M_eq, float(self.asm.n.foreign)),
                                               tag))
        if out.notes and out.notes != self.last_notes:  # e.g. a saturated pressure channel bridged by the model
            self.bridged += 1
            self._diag(ns, "warn", f"step {step}: {'; '.join(out.notes)}")
        self.last_notes = out.notes
        self.steps += 1
        bad = [SENSOR_CHANNELS[j] for j, x in enumerate(vals) if not math.isfinite(x)]
        if bad:
            self.bad_inputs += 1
        if fault or bad:
            self.faults += fault
            self.last_fault = out.fault or reason or f"missing/NaN sensor value: {', '.join(bad)}"
            if bad and out.fault == "":
                self.last_fault = f"missing/NaN sensor value: {', '.join(bad)}"
            if not self.in_fault:
                self.in_fault = True
                self._diag(ns, "warn", f"step {step}: {self.last_fault}; commanding {prof[0]:.4g} m^2")
                return
        elif self.in_fault:
            self.in_fault = False
            self._diag(ns, "ok", f"step {step}: inputs valid again")
            return
        if self.steps - self.last_diag >= self.diag_period:
            self._diag(ns, "warn" if self.in_fault else "ok", "running")

    def _diag(self, ns: int, level: str, message: str) -> None:
        self.last_diag = self.steps
        vals = {"strategy": self.controller.name, "steps": self.steps, "faults": self.faults,
                "bad_inputs": self.bad_inputs, "incomplete_samples": self.asm.n.incomplete,
                "stale_messages": self.asm.n.stale, "foreign_messages": self.asm.n.foreign, "run_id": self.run_tag,
                "unreadable_messages": self.bad_messages,
                "last_fault": self.last_fault, "safe_area": self.cfg.safe_area, "bridged_episodes": self.bridged}
        self.pub_diag.publish(diagnostics(ns, NAME, level, message, vals))

    # ------------------------------------------------------------------ parameters
    def _on_params(self, params: list[Any]) -> SetParametersResult:
        if (why := rp.runtime_refusal(self, params)) is not None:
            return SetParametersResult(successful=False, reason=why)
        names = {sp.name for sp in self.specs} if self.configured else set()
        changes = {p.name: p.value for p in params if p.name in names}
        strategy = next((p.value for p in params if p.name == "strategy"), None)
        if not changes and strategy is None:
            return SetParametersResult(successful=True)
        if not self.configured:  # read at configure
            if strategy is not None and strategy not in controller_names():
                return SetParametersResult(successful=False, reason=str(ScenarioError(
                    "strategy", f"{strategy!r} is not one of {', '.join(controller_names())}")))
            return SetParametersResult(successful=True, reason="applied at configure")
        try:
            s = rp.scenario_with(self, self.specs, changes)  # every earlier change too, deferred or not
            if strategy is not None and strategy not in controller_names():
                raise ScenarioError("strategy", f"{strategy!r} is not one of {', '.join(controller_names())}")
            name = str(strategy if strategy is not None else rp.value(self, "strategy"))
            make_controller(name, s)  # refuse a strategy that cannot be built for this scenario, now
        except (AbsorberError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if self._mid_run():
            self._deferred = True
            self.get_logger().info(f"parameter change accepted; a run is on: {name} from the plant's next run")
            return SetParametersResult(successful=True, reason="a run is on: applied at the next run")
        self._build(s, name)
        self._deferred = False
        self.get_logger().info(f"controller rebuilt: {self.controller.name}")
        return SetParametersResult(successful=True)

    def _mid_run(self) -> bool:
        """Within an impact: the bound run sent something in the last second."""
        return self.configured and self.asm.tag is not None and \
            time.perf_counter_ns() - self.asm.last_seen < 1_000_000_000

    def spin(self, executor: Any) -> None:
        """Spin until shutdown; with executor `fast` the sensor topics are taken from their own wait set
        and the executor runs when idle or every 10 ms (parameters, /clock)."""
        if rp.value(self, "executor") != "fast":
            while running(self.context):
                executor.spin_once(timeout_sec=0.01)
            return
        with ExitStack() as stack, held_collector():
            last = time.monotonic()
            gen, fast = -1, None
            while running(self.context):
                if gen != self._subs_gen:  # (de)activated: the wait set on the current subscriptions
                    stack.close()
                    gen, fast = self._subs_gen, None
                    if self.sensor_subs:
                        fast = stack.enter_context(closing(TakeSet(self, self.sensor_subs, list(self.services))))
                        self.gate.writers_known = fast.writers_known
                if fast is None:  # inactive: any request, parameter or stop wakes the executor
                    collect_when_idle()
                    executor.spin_once(timeout_sec=IDLE_WAIT_S)
                    continue
                between_runs = self.asm.idle() and not self._mid_run()  # a sample, request or stop wakes it
                n = fast.poll(int(IDLE_WAIT_S * 1e9) if between_runs else 10_000_000)
                if n < 0:
                    break
                idle = n == 0 and self.asm.idle()
                if idle:
                    collect_when_idle()
                now = time.monotonic()
                if idle or now - last > 1.0:
                    last = now
                    executor.spin_once(timeout_sec=0.0)
