"""PlantNode: the rig over ROS 2 — the core `Plant` stepped one control step per message exchange.

Lockstep (default): publish sample k, wait for the command stamped with sample k's stamp, then
integrate step k. Realtime: sample k goes out at wall time ``t0 + k dt / real_time_factor``; a
command must arrive before sample k+1 is due. A missing or late command is a missed deadline: the
valve holds its last command. Sample 0 is repeated until the controller first answers (handshake),
which is not a miss. The loop, the stop rule and the scoring are those of `absorber_ros.sim`.
"""

from __future__ import annotations

import json
import math
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import AccelStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState, Temperature
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from absorber_ros.cli import json_clean
from absorber_ros.control import STAGES, StepCommand
from absorber_ros.errors import AbsorberError
from absorber_ros.metrics import STOP_VELOCITY_FRACTION
from absorber_ros.oracle import feasible_optimum
from absorber_ros.physics.plant import Plant, StepResult, ValveCommand
from absorber_ros.ros import params as rp
from absorber_ros.ros import wire
from absorber_ros.ros.convert import (
    SensorMessages,
    diagnostics,
    dt_ns_of,
    qos,
    relative,
    spec,
    stamp_ns,
)
from absorber_ros.ros.fastwait import TakeSet, collect_when_idle, held_collector, scheduler
from absorber_ros.ros.schema import PLANT_PARAMS
from absorber_ros.sim import TraceBuilder, summarize
from absorber_ros.topics import SIGNAL_FIELDS

SENSOR_TOPICS = (("sensors/p1", FluidPressure), ("sensors/p2", FluidPressure), ("sensors/T1", Temperature),
                 ("sensors/T2", Temperature), ("sensors/acceleration", AccelStamped),
                 ("sensors/displacement", JointState))
NAME = "absorber_ros: plant_node"


SIGNAL_GRACE_S = 0.5
"""How long the plant waits after the last command for the controller signals still in flight."""
EXECUTOR_SLACK_NS = 1_000_000
"""Realtime: the executor runs mid-run only when the next sample is due at least this far ahead."""

class PlantNode(Node):
    """Publishes the rig's sensors, truth and clock; follows the valve command; scores each run."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant_node", namespace="absorber", **kwargs)
        rp.declare(self, PLANT_PARAMS)
        self.s, self.specs = rp.load_node_scenario(self)
        self.timing = str(rp.value(self, "timing"))
        self.exit_code = 0
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        def pub(short: str, typ: type) -> Any:
            t = spec(short)
            return self.create_publisher(typ, relative(t.name), qos(t.qos))

        self.sensor_pubs = [pub(n, t) for n, t in SENSOR_TOPICS]
        self.pub_actual = pub("valve/actual", JointState)
        self.pub_truth = pub("truth", JointState)
        self.pub_clock = pub("/clock", ClockMsg)
        self.pub_diag = pub("/diagnostics", DiagnosticArray)
        self.data_pubs = [*self.sensor_pubs, self.pub_actual, self.pub_truth]
        cmd = spec("valve/command")
        self.loop_subs = [self.create_subscription(JointTrajectory, relative(cmd.name), self._on_command,
                                                   qos(cmd.qos), raw=True)]
        self.cmd_topic = self.resolve_topic_name(relative(cmd.name))
        sig = spec("controller/signals")
        if rp.value(self, "record_signals"):
            self.loop_subs.append(self.create_subscription(JointState, relative(sig.name), self._on_signals,
                                                           qos(sig.qos)))
        self.create_service(Trigger, "start_impact", self._srv_start)
        self.create_service(Trigger, "reset", self._srv_reset)
        self.add_on_set_parameters_callback(self._on_params)
        self._pending: Any = None
        self._setup(self.s)
        self._watch = self.create_timer(0.005, self._on_watch, clock=self._steady)
        self.state = "idle"
        self._start_wall = time.monotonic()
        if rp.value(self, "auto_start"):
            self.state = "waiting"
        self.get_logger().info(f"scenario {self.s.name}: dt {self.s.control.step:g} s, timing {self.timing}, "
                               f"scheduler {scheduler()}; "
                               f"{'waiting for subscribers' if self.state == 'waiting' else 'idle'}")

    # ------------------------------------------------------------------ run state
    def _setup(self, s: Any) -> None:
        self.s = s
        self.plant = Plant(s)
        warm = self.plant.warm_up()
        if warm > 0.01:
            self.get_logger().info(f"plant kernel ready ({warm:.2f} s to compile or load)")
        self.dt_ns = dt_ns_of(s.control.step)
        sp = s.sensors
        self.msgs = SensorMessages([sp.pressure.noise ** 2, sp.pressure.noise ** 2, sp.temperature.noise ** 2,
                                    sp.temperature.noise ** 2])
        self.lo, self.hi = s.valve.area_min, s.valve.area_max
        self.n_max = self.plant.impact_step + int(math.ceil(s.control.duration_max / s.control.step))
        self.n_post = int(round(s.control.post_stop / s.control.step))
        self.v_stop = STOP_VELOCITY_FRACTION * s.impact.velocity
        self._clear()

    def _clear(self) -> None:
        self.k = 0
        self.res: StepResult | None = None
        self.next_res: StepResult | None = None
        self.rows: list[tuple[Any, Any, ValveCommand]] = []
        self.signals: dict[int, tuple[float, ...]] = {}
        self.latency_ns: list[int] = []
        self.missed = self.bad = self.late = self.overruns = 0
        self.missed_steps: list[int] = []
        self.answered = False
        self.stop_at: int | None = None
        self.last_cmd = ValveCommand.constant(self.lo)
        self.t_pub = 0
        self.t0 = 0
        self.last_diag_k = -1
        self.summary: dict[str, Any] | None = None
        self._finish_by = 0.0
        self.wall0 = 0.0

    def _ready(self) -> bool:
        extra = int(rp.value(self, "wait_for_subscribers"))
        ctrl = 1 if rp.value(self, "wait_for_controller") else 0
        for i, p in enumerate(self.data_pubs):
            need = extra + (ctrl if i < len(self.sensor_pubs) else 0)
            if p.get_subscription_count() < need:
                return False
        return not ctrl or self.loop_subs[0].get_publisher_count() >= 1  # matched, not just in the graph

    def _begin(self) -> None:
        if self._pending is not None:
            self._setup(self._pending)
            self._pending = None
        self._clear()
        self.rng = np.random.default_rng(self.s.control.seed)
        self.res = self.plant.initial(self.rng)
        self.state = "running"
        self.wall0 = time.monotonic()
        self._publish(self.res)
        self._diag("ok", "run started", force=True)

    # ------------------------------------------------------------------ hot path
    def _publish(self, res: StepResult) -> None:
        """Sample `res`: the six sensor topics first (the controller starts on them), then /clock, truth and
        the actual opening, sent while the controller computes."""
        ns = res.sample.step * self.dt_ns
        m = self.msgs
        m.fill(ns, res.sample, res.truth)
        self.t_pub = time.perf_counter_ns()
        for p, msg in zip(self.sensor_pubs, m.sensors, strict=True):
            p.publish(msg)
        self.pub_clock.publish(m.clock)
        self.pub_truth.publish(m.truth)
        self.pub_actual.publish(m.actual)

    def _on_command(self, buf: bytes) -> None:
        """A valve command, taken raw (`wire.trajectory_profile`)."""
        now = time.perf_counter_ns()
        if self.state != "running" or self.res is None:
            return
        try:
            ns, prof = wire.trajectory_profile(buf)
            cmd = ValveCommand(prof, self.k)
        except (AbsorberError, wire.WireError) as exc:
            self.bad += 1
            self._diag("warn", f"bad valve command for step {self.k}: {exc}; holding the last command", force=True)
            return
        expect = self.k * self.dt_ns
        if ns != expect or self.next_res is not None:
            if ns < expect or self.next_res is not None:
                self.late += 1
            return
        if not self.answered:
            self.answered = True
            self.t0 = now
        self.latency_ns.append(now - self.t_pub)
        if self.timing == "realtime" and now > self._deadline():
            self.late += 1
            return
        self.last_cmd = cmd
        self._advance(cmd)

    def _period_ns(self) -> float:
        return self.dt_ns / float(rp.value(self, "real_time_factor"))

    def _due_next(self) -> int:
        """Realtime: wall time (perf_counter ns) at which sample k+1 is due."""
        return self.t0 + int((self.k + 1) * self._period_ns())

    def _deadline(self) -> int:
        """Realtime: the command for sample k must arrive by the time sample k+1 is due, and the controller
        always gets at least one period after sample k went out (a late plant is an overrun, not a miss)."""
        return max(self._due_next(), self.t_pub + int(self._period_ns()))

    def _advance(self, cmd: ValveCommand) -> None:
        res = self.res
        assert res is not None
        k = self.k
        self.rows.append((res.truth, res.sample, cmd))
        nxt = self.plant.step(res.state, cmd.clipped(self.lo, self.hi), self.rng)
        tr = nxt.truth
        if self.stop_at is None and tr.t > self.plant.impact_time and tr.v <= self.v_stop:
            self.stop_at = k
        done = (self.stop_at is not None and k - self.stop_at >= self.n_post) or k + 1 >= self.n_max
        if done:
            self.res = nxt
            self.state = "finishing"  # the last steps' signals may still be on their way (_on_watch)
            self._finish_by = time.monotonic() + SIGNAL_GRACE_S
            return
        if self.timing == "realtime":
            self.next_res = nxt
            self._periodic_diag()  # in the slack before the next due time, off the sensor-to-command path
            return
        self.k = k + 1
        self.res = nxt
        self._publish(nxt)
        self._periodic_diag()

    def _on_tick(self) -> None:
        """Realtime: publish sample k+1 when due; a command still missing at its deadline is a miss."""
        if self.state != "running" or not self.answered:
            return
        now = time.perf_counter_ns()
        if self.next_res is None:
            if now < self._deadline():
                return
            self.missed += 1
            self.missed_steps.append(self.k)
            self._advance(self._hold())
            if self.state != "running":
                return
        elif now < self._due_next():
            return
        if now - self._due_next() > self._period_ns():
            self.overruns += 1
        assert self.next_res is not None
        self.k += 1
        self.res, self.next_res = self.next_res, None
        self._publish(self.res)

    def _hold(self) -> ValveCommand:
        return ValveCommand.constant(self.last_cmd.profile[-1], self.k)

    def _on_signals(self, msg: JointState) -> None:
        if self.state in ("running", "finishing"):
            self.signals[stamp_ns(msg.header.stamp)] = tuple(msg.position)

    # ------------------------------------------------------------------ watchdog, start, finish
    def _on_watch(self) -> None:
        if self.state == "waiting":
            if self._ready():
                self._begin()
            elif time.monotonic() - self._start_wall > float(rp.value(self, "start_timeout")):
                if not rp.value(self, "auto_start"):  # a manual start just gives up and reports it
                    self.state = "idle"
                    self._diag("error", "start_impact gave up: the subscribers did not appear within "
                               "start_timeout", force=True)
                    return
                self._fail("subscribers did not appear within start_timeout "
                           f"({rp.value(self, 'start_timeout')} s): need the controller on every sensor topic "
                           f"and {rp.value(self, 'wait_for_subscribers')} extra subscriber(s) per data topic")
            return
        if self.state == "finishing":
            have = all(sample.step * self.dt_ns in self.signals for _, sample, _ in self.rows)
            if have or not rp.value(self, "record_signals") or time.monotonic() > self._finish_by:
                self._finish()
            return
        if self.state != "running":
            return
        now = time.perf_counter_ns()
        timeout_ns = float(rp.value(self, "command_timeout")) * 1e9
        if not self.answered:
            if now - self.t_pub > min(timeout_ns, 0.25e9):
                if time.monotonic() - self.wall0 > float(rp.value(self, "start_timeout")):
                    self._fail("the controller never answered sample 0 (no valve command within start_timeout)")
                    return
                self._publish(self.res)  # handshake: repeat sample 0 until the controller answers
            return
        if self.timing == "lockstep" and now - self.t_pub > timeout_ns:
            self.missed += 1
            self.missed_steps.append(self.k)
            self._diag("warn", f"missed deadline at step {self.k}: no command within {timeout_ns * 1e-9:g} s; "
                       "holding the last command", force=True)
            self._advance(self._hold())

    def _fail(self, reason: str) -> None:
        self.get_logger().error(reason)
        self._diag("error", reason, force=True)
        self.state = "failed"
        self.exit_code = 1
        self._shutdown_soon()

    def _finish(self) -> None:
        res = self.res
        assert res is not None
        # the final state closes the recorded run: truth, actual opening and clock only (no sensor
        # sample, so the controller is not asked for another command)
        self.msgs.fill(res.sample.step * self.dt_ns, res.sample, res.truth)
        self.pub_clock.publish(self.msgs.clock)
        self.pub_truth.publish(self.msgs.truth)
        self.pub_actual.publish(self.msgs.actual)
        wall = time.monotonic() - self.wall0
        tb = TraceBuilder()
        for truth, sample, cmd in self.rows:
            sig = self.signals.get(sample.step * self.dt_ns)
            if sig is not None and len(sig) == len(SIGNAL_FIELDS):
                st = int(sig[3]) if math.isfinite(sig[3]) else -1
                out = StepCommand(cmd, STAGES[st] if 0 <= st < len(STAGES) else "", sig[0], sig[1], sig[2])
                us = sig[4]
            else:
                out = StepCommand(cmd, "")
                us = math.nan
            tb.add(truth, sample, out, us)
        tb.add(res.truth, res.sample, None, math.nan)
        trace = tb.build(self.plant.impact_time, self.s.control.step, res.state.bottomed, self.s.rig.stroke)
        label = str(rp.value(self, "controller_label")) or "unknown"
        m = summarize(self.s, trace, label, feasible_optimum(self.s))
        lat = np.array(self.latency_ns, dtype=float) * 1e-3
        m["missed_deadlines"] = self.missed
        m["latency_us"] = ({"median": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                            "max": float(np.max(lat))} if lat.size else {"median": None, "p99": None, "max": None})
        steps = len(self.rows)
        m["timing"] = self.timing
        m["real_time_factor"] = float(rp.value(self, "real_time_factor")) if self.timing == "realtime" else None
        m["period_us"] = self._period_ns() * 1e-3 if self.timing == "realtime" else None
        m["missed_deadline_share"] = self.missed / steps if steps else 0.0
        m["missed_steps"] = self.missed_steps[:100]
        m["bad_commands"] = self.bad
        m["late_commands"] = self.late
        m["overruns"] = self.overruns
        m["wall_time_s"] = wall
        m["steps_per_wall_s"] = steps / wall if wall > 0 else None
        self.summary = m
        out_dir = str(rp.value(self, "out_dir"))
        if out_dir:
            d = Path(out_dir)
            d.mkdir(parents=True, exist_ok=True)
            trace.write_csv(d / "trace.csv")
            np.savetxt(d / "latency_us.csv", lat, fmt="%.3f", header="sensor-to-command latency per step, us (wall)")
            tmp = d / "summary.json.tmp"
            tmp.write_text(json.dumps(json_clean(m), indent=2))
            tmp.replace(d / "summary.json")
        self.state = "done"
        self._diag("ok" if self.missed == 0 else "warn", f"run complete: {steps} steps, {self.missed} missed "
                   "deadlines", force=True)
        self.get_logger().info(f"run complete: {steps} steps in {wall:.3f} s, missed {self.missed}, "
                               f"peak deceleration {m['peak_deceleration']:.3f} m/s^2")
        if m["period_us"] is not None and lat.size and float(np.median(lat)) > m["period_us"]:
            self.get_logger().warn(f"the wall period dt / real_time_factor ({m['period_us']:.0f} us) is shorter than "
                                   f"the loop's sensor-to-command latency (median {np.median(lat):.0f} us): "
                                   "lower real_time_factor or raise control.step")
        if rp.value(self, "exit_when_done"):
            self._shutdown_soon()

    def _shutdown_soon(self) -> None:
        for p in (*self.data_pubs, self.pub_diag):
            if p.get_subscription_count():
                p.wait_for_all_acked(Duration(seconds=0.5))  # let the recorders get the tail
        self.create_timer(0.05, self._shutdown, clock=self._steady)

    def _shutdown(self) -> None:
        from rclpy.utilities import try_shutdown

        try_shutdown(context=self.context)

    # ------------------------------------------------------------------ diagnostics
    def _periodic_diag(self) -> None:
        if self.k - self.last_diag_k >= int(rp.value(self, "diagnostics_period")):
            self._diag("ok" if self.missed == 0 and self.bad == 0 else "warn", "running")

    def _diag(self, level: str, message: str, force: bool = False) -> None:
        self.last_diag_k = self.k
        vals = {"state": self.state, "scenario": self.s.name, "timing": self.timing, "step": self.k,
                "missed_deadlines": self.missed, "bad_commands": self.bad, "late_commands": self.late,
                "overruns": self.overruns}
        self.pub_diag.publish(diagnostics(self.k * self.dt_ns, NAME, level, message, vals))

    # ------------------------------------------------------------------ services and parameters
    def _srv_start(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self.state in ("running", "waiting"):
            resp.success, resp.message = False, f"a run is already {self.state}"
            return resp
        if self.state == "done" and self._pending is None:
            self._pending = self.s
        self.state = "waiting"
        self._start_wall = time.monotonic()
        resp.success = True
        resp.message = "impact starts as soon as the subscribers are there" if not self._ready() else "impact started"
        return resp

    def _srv_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        was = self.state
        self._setup(self._pending if self._pending is not None else self.s)
        self._pending = None
        self.state = "idle"
        resp.success, resp.message = True, f"rig reset (was {was}); scenario {self.s.name}"
        self._diag("ok", "rig reset", force=True)
        return resp

    def _on_params(self, params: list[Any]) -> SetParametersResult:
        names = {sp.name for sp in self.specs}
        changes = {p.name: p.value for p in params if p.name in names}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            self._pending = rp.scenario_with(self, self.specs, changes)
        except AbsorberError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True, reason="applied at the next reset or start")

    def spin(self, executor: Any) -> None:
        """Spin until shutdown. While a run is on (executor `fast`), wait on the loop's own wait set and
        wake at each deadline; the executor (services, parameters) runs between runs, and mid-run at most
        once a second where it fits (`_executor_fits`)."""
        if rp.value(self, "executor") != "fast":
            if self.timing == "lockstep":
                executor.spin()
                return
            while self.context.ok():
                executor.spin_once(timeout_sec=self._timeout_s())
                self._on_tick()
            return
        with closing(TakeSet(self, self.loop_subs)) as fast, held_collector():
            last = time.monotonic()
            while self.context.ok():
                if self.state != "running":
                    collect_when_idle()
                    executor.spin_once(timeout_sec=0.005)
                    continue
                if fast.poll(int(self._timeout_s() * 1e9)) < 0:
                    break
                if self.timing == "realtime":
                    self._on_tick()
                else:
                    self._on_watch()
                now = time.monotonic()
                if now - last > 1.0 and self._executor_fits():
                    last = now
                    executor.spin_once(timeout_sec=0.0)

    def _executor_fits(self) -> bool:
        """Whether one executor round (~0.2 ms measured, services and parameters) fits here without delaying
        a step: always in lockstep; in realtime only while waiting for a due time at least 1 ms away."""
        if self.timing != "realtime":
            return True
        return self.next_res is not None and self._due_next() - time.perf_counter_ns() > EXECUTOR_SLACK_NS

    def _timeout_s(self) -> float:
        """Time to the next thing the loop must do (a realtime due time or the lockstep timeout), <= 10 ms."""
        if self.state != "running" or not self.answered:
            return 0.005
        now = time.perf_counter_ns()
        if self.timing == "realtime":
            due = self._deadline() if self.next_res is None else self._due_next()
            return min(0.01, max(0.0, (due - now) * 1e-9))
        return min(0.01, max(0.0, float(rp.value(self, "command_timeout")) - (now - self.t_pub) * 1e-9))
