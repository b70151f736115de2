"""ROS 2 node-suite benchmark: lockstep throughput, realtime latency and misses, fastest real-time rate.

    PYTHONPATH=. python benchmarks/bench_ros.py [--quick]

Starts plant_node and controller_node as separate processes (localhost, their own ROS_DOMAIN_ID),
keeps them up, and runs repeated impacts through the `start_impact` / `reset` services, changing
`control.step` and `real_time_factor` through the parameter services between runs. Each run's
numbers come from the plant's summary.json (latency: plant publishes sample k -> plant receives
the command for k, wall time). The realtime runs at real_time_factor 0.1 repeat under SCHED_FIFO 50
where that is permitted. Two floors are measured in the same run: a busy loop pinned to each CPU
(gaps = time the machine took the CPU away) and a bare rclpy ping-pong, back to back and paced at
the realtime period. Writes bench_ros.{json,md} (benchmarks/common.py: results/local/, or results/ with
--update-results). The nodes run on your ROS_DOMAIN_ID (else 39), the ping-pong on the next domain.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from common import COMMAND, write_results  # noqa: E402

from absorber_ros.launcher import _params_file, node_argv, ros_env, stop  # noqa: E402
from absorber_ros.passive_run import forget_kept_runs  # noqa: E402
from absorber_ros.ros.graph import Probe  # noqa: E402
from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402

DOMAIN = int(os.environ.get("ROS_DOMAIN_ID") or 39)
"""The nodes' domain: yours (`ROS_DOMAIN_ID`), else 39; the bare ping-pong takes the next one."""
PINGPONG_DOMAIN = DOMAIN + 1 if DOMAIN < 232 else DOMAIN - 1


class Session:
    """A plant/controller process pair kept up for repeated impacts."""

    def __init__(self, timing: str, out: Path, executor: str = "fast", domain: int = DOMAIN, sched_fifo: int = 0
                 ) -> None:
        self.out = out
        out.mkdir(parents=True, exist_ok=True)
        env = ros_env()
        env["ROS_DOMAIN_ID"] = str(domain)
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
        common = {"scenario": "default", "executor": executor}
        cp = _params_file(out / "c.yaml", "controller_node", {**common, "strategy": "passive", "use_sim_time": True})
        pp = _params_file(out / "p.yaml", "plant_node", {**common, "timing": timing, "out_dir": str(out),
                                                           "controller_label": "passive"})
        self.logs = [open(out / "controller.log", "w"), open(out / "plant.log", "w")]  # noqa: SIM115
        self.procs = [subprocess.Popen(node_argv(sys.executable, m, p, sched_fifo), env=env, stdout=f,
                                       stderr=subprocess.STDOUT)
                      for m, p, f in (("controller_node", cp, self.logs[0]), ("plant_node", pp, self.logs[1]))]
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        self.probe = Probe(domain, "bench_ros")
        n = self.probe.node
        self.start = n.create_client(Trigger, "/absorber/start_impact")
        self.reset = n.create_client(Trigger, "/absorber/reset")
        self.pc = {k: AsyncParameterClient(n, f"/absorber/{k}") for k in ("plant_node", "controller_node")}
        assert self.start.wait_for_service(timeout_sec=30.0), "plant_node did not come up"
        for c in self.pc.values():
            assert c.wait_for_services(timeout_sec=30.0)

    def _wait(self, fut: Any, timeout: float = 30.0) -> Any:
        assert self.probe.spin_until(fut.done, timeout), "service call timed out"
        return fut.result()

    def set(self, node: str, **params: Any) -> None:
        res = self._wait(self.pc[node].set_parameters([Parameter(k.replace("__", "."), value=v)
                                                       for k, v in params.items()]))
        bad = [r.reason for r in res.results if not r.successful]
        assert not bad, bad

    def run(self, timeout: float = 120.0) -> dict[str, Any]:
        path = self.out / "summary.json"
        if path.exists():
            path.unlink()
        self._wait(self.reset.call_async(Trigger.Request()))
        r = self._wait(self.start.call_async(Trigger.Request()))
        assert r.success, r.message
        t_end = time.monotonic() + timeout
        while not path.exists():
            assert time.monotonic() < t_end, "run did not complete"
            assert all(p.poll() is None for p in self.procs), "a node died"
            self.probe.executor.spin_once(timeout_sec=0.02)
        return json.loads(path.read_text())

    def close(self) -> None:
        self.probe.close()
        for p in reversed(self.procs):
            stop(p)
        for f in self.logs:
            f.close()


def core_rate(step: float = 1e-4) -> float:
    s = load_scenario("default", {"control.step": step})
    simulate(s)
    forget_kept_runs()  # the same passive run again would be a lookup
    t = time.perf_counter()
    m = simulate(s).metrics
    return m["steps"] / (time.perf_counter() - t)


def lockstep(tmp: Path, runs: int, executor: str) -> dict[str, Any]:
    ses = Session("lockstep", tmp / f"lockstep_{executor}", executor)
    try:
        rates, lat = [], []
        for _ in range(runs):
            s = ses.run()
            rates.append(s["steps_per_wall_s"])
            lat.append(s["latency_us"])
            assert s["missed_deadlines"] == 0
        return {"executor": executor, "runs": runs, "steps_per_run": s["steps"],
                "steps_per_wall_s_median": statistics.median(rates), "steps_per_wall_s_all": rates,
                "latency_us_median_of_runs": statistics.median(x["median"] for x in lat),
                "latency_us_p99_of_runs": statistics.median(x["p99"] for x in lat)}
    finally:
        ses.close()


def realtime(tmp: Path, rtf: float, steps: list[float], min_steps: int, post_stop: float | None = None,
             sched_fifo: int = 0) -> list[dict[str, Any]]:
    ses = Session("realtime", tmp / f"realtime_{rtf:g}_{post_stop}_{sched_fifo}", sched_fifo=sched_fifo)
    out = []
    try:
        ses.set("plant_node", real_time_factor=rtf)
        if post_stop is not None:  # longer runs (rest after the stop) so that per-run start-up matters less
            for node in ("plant_node", "controller_node"):
                ses.set(node, control__post_stop=post_stop, control__duration_max=post_stop + 0.1)
        for dt in steps:
            sub = max(2, round(dt / 5e-5))  # the plant's RK4 sub-step stays 50 µs at every control rate
            for node in ("plant_node", "controller_node"):
                ses.set(node, control__step=dt, control__substeps=sub)
            n = missed = overruns = 0
            lat: list[float] = []
            med: list[float] = []
            runs = 0
            while n < min_steps:
                s = ses.run()
                runs += 1
                n += s["steps"] - 1
                missed += s["missed_deadlines"]
                overruns += s["overruns"]
                lat.append(s["latency_us"]["p99"])
                med.append(s["latency_us"]["median"])
            out.append({"real_time_factor": rtf, "sched_fifo": sched_fifo, "post_stop_s": post_stop,
                        "control_step_s": dt, "control_rate_hz": 1.0 / dt, "runs": runs,
                        "steps": n, "missed_deadlines": missed, "missed_share": missed / n,
                        "overruns": overruns, "latency_us_median_median_of_runs": float(np.median(med)),
                        "latency_us_p99_median_of_runs": float(np.median(lat)),
                        "latency_us_p99_max_of_runs": float(np.max(lat))})
            print(json.dumps(out[-1]), flush=True)
    finally:
        ses.close()
    return out


def pingpong_role(role: str, nmsg: int, period_ms: float = 0.0, rounds: int = 5000) -> None:
    """Floor measurement: `nmsg` FluidPressure messages out on separate topics, one back (rclpy, TakeSet).

    `period_ms` > 0 paces the rounds like the realtime plant (one round per period, sleeping in the
    wait set in between); 0 runs them back to back."""
    import rclpy
    from sensor_msgs.msg import FluidPressure

    from absorber_ros.ros.convert import qos
    from absorber_ros.ros.fastwait import TakeSet
    from absorber_ros.topics import DATA_QOS

    rclpy.init()
    n = rclpy.create_node(f"pingpong_{role}")
    q = qos(DATA_QOS)
    if role == "echo":
        pub = n.create_publisher(FluidPressure, "pp_back", q)
        cnt = [0]

        def cb(m: FluidPressure) -> None:
            cnt[0] += 1
            if cnt[0] % nmsg == 0:
                pub.publish(m)

        ts = TakeSet(n, [n.create_subscription(FluidPressure, f"pp_fwd{i}", cb, q) for i in range(nmsg)])
        try:
            while ts.poll(100_000_000) >= 0:
                pass
        except KeyboardInterrupt:
            pass
        return
    pubs = [n.create_publisher(FluidPressure, f"pp_fwd{i}", q) for i in range(nmsg)]
    got: list[int] = []
    ts = TakeSet(n, [n.create_subscription(FluidPressure, "pp_back", lambda m: got.append(time.perf_counter_ns()),
                                           q)])
    t_end = time.monotonic() + 30
    while (any(p.get_subscription_count() == 0 for p in pubs) or n.count_publishers("pp_back") == 0) and \
            time.monotonic() < t_end:
        time.sleep(0.05)
    time.sleep(1.0)
    lat = []
    m = FluidPressure()
    period = int(period_ms * 1e6)
    start = time.perf_counter_ns()
    for k in range(rounds):
        due = start + k * period
        while period and time.perf_counter_ns() < due:
            ts.poll(max(0, due - time.perf_counter_ns()))
        got.clear()
        t0 = time.perf_counter_ns()
        for p in pubs:
            p.publish(m)
        while not got:
            ts.poll(100_000_000)
        lat.append((got[0] - t0) * 1e-3)
    arr = np.array(lat)
    print(json.dumps({"median_us": float(np.median(arr)), "p99_us": float(np.percentile(arr, 99)),
                      "max_us": float(arr.max()), "rounds": int(arr.size), "period_ms": period_ms,
                      "over_500us": int(np.count_nonzero(arr > 500)), "over_1ms": int(np.count_nonzero(arr > 1e3)),
                      "over_10ms": int(np.count_nonzero(arr > 1e4))}))


def pingpong(nmsg: int, period_ms: float = 0.0) -> dict[str, float]:
    env = ros_env()
    env["ROS_DOMAIN_ID"] = str(PINGPONG_DOMAIN)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    me = [sys.executable, str(Path(__file__).resolve())]
    echo = subprocess.Popen([*me, "--pingpong", "echo", str(nmsg)], env=env)
    try:
        r = subprocess.run([*me, "--pingpong", "ping", str(nmsg), "--period-ms", str(period_ms)], env=env,
                           capture_output=True, text=True, timeout=120)
    finally:
        stop(echo)
    return json.loads(r.stdout.strip().splitlines()[-1])


GAP_PROBE = """
import json, os, sys, time
os.sched_setaffinity(0, {int(sys.argv[1])})
end = time.perf_counter_ns() + int(float(sys.argv[2]) * 1e9)
prev = time.perf_counter_ns()
gaps = []
while prev < end:
    t = time.perf_counter_ns()
    if t - prev > 100_000:
        gaps.append(t - prev)
    prev = t
print(json.dumps(gaps))
"""


def cpu_gaps(seconds: float = 10.0) -> dict[str, Any]:
    """The machine's own floor: a busy loop pinned to each CPU at once records every gap over 100 µs
    between two clock reads, i.e. time the CPU was taken away (hypervisor, kernel) with nothing to wait on."""
    cpus = sorted(os.sched_getaffinity(0))
    procs = [subprocess.Popen([sys.executable, "-c", GAP_PROBE, str(c), str(seconds)], stdout=subprocess.PIPE,
                              text=True) for c in cpus]
    out = {}
    for c, p in zip(cpus, procs, strict=True):
        g = np.array(json.loads(p.communicate()[0]), dtype=float) * 1e-6  # ms
        out[str(c)] = {"seconds": seconds, "gaps_over_0.1ms_per_s": float(g.size / seconds),
                       "gaps_over_0.5ms_per_s": float(np.count_nonzero(g > 0.5) / seconds),
                       "gaps_over_1ms_per_s": float(np.count_nonzero(g > 1.0) / seconds),
                       "gaps_over_10ms_per_s": float(np.count_nonzero(g > 10.0) / seconds),
                       "max_gap_ms": float(g.max()) if g.size else 0.0,
                       "time_lost_share": float(g.sum() * 1e-3 / seconds)}
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer runs")
    ap.add_argument("--pingpong", nargs=2, metavar=("ROLE", "N"), help=argparse.SUPPRESS)
    ap.add_argument("--period-ms", type=float, default=0.0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.pingpong:
        pingpong_role(args.pingpong[0], int(args.pingpong[1]), args.period_ms)
        return 0
    tmp = Path(tempfile.mkdtemp(prefix="bench_ros_"))
    runs = 3 if args.quick else 8
    min_steps = 1000 if args.quick else 3000
    res: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                       "platform": platform.platform()},
                           "command": COMMAND, "domains": [DOMAIN, PINGPONG_DOMAIN]}
    res["core_in_process_steps_per_s"] = core_rate()
    print("core", res["core_in_process_steps_per_s"], flush=True)
    res["cpu_gaps"] = cpu_gaps(5.0 if args.quick else 20.0)
    print("cpu gaps", res["cpu_gaps"], flush=True)
    res["pingpong"] = {str(k): pingpong(k) for k in (1, 6)}
    res["pingpong_paced_1ms"] = pingpong(6, 1.0)
    print("pingpong", res["pingpong"], res["pingpong_paced_1ms"], flush=True)
    res["lockstep"] = [lockstep(tmp, runs, ex) for ex in ("fast", "single")]
    print(json.dumps(res["lockstep"]), flush=True)
    res["realtime_rtf_0.1"] = realtime(tmp, 0.1, [1e-4], min_steps)
    if subprocess.run(["chrt", "-f", "50", "true"], capture_output=True).returncode == 0:  # allowed here
        res["realtime_rtf_0.1"] += realtime(tmp, 0.1, [1e-4], min_steps, sched_fifo=50)
    res["realtime_rtf_1.0"] = realtime(tmp, 1.0, [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3], min_steps)
    res["realtime_rtf_1.0"] += realtime(tmp, 1.0, [5e-3, 1e-2], min_steps // 2, post_stop=0.3)
    ok = [r for r in res["realtime_rtf_1.0"] if r["missed_share"] <= 1e-3]
    res["fastest_rate_rtf_1.0_hz"] = max((r["control_rate_hz"] for r in ok), default=None)
    write_results("bench_ros", res, markdown(res))
    return 0


def markdown(res: dict[str, Any]) -> str:
    lines = ["# ROS 2 node suite benchmark", "", f"`{res['command']}` — {res['machine']['cpus']} CPUs, Python "
             f"{res['machine']['python']}, {res['machine']['platform']}", "",
             f"In-process core loop (`absorber sim`, default scenario, passive): "
             f"{res['core_in_process_steps_per_s']:.0f} steps/s.", "",
             "## Lockstep (full topic set, default scenario, passive; target >= 1000 steps/s)", "",
             "| executor | runs | steps/run | steps per wall s (median) | all runs | latency median µs | latency p99 µs |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["lockstep"]:
        lines.append(f"| {r['executor']} | {r['runs']} | {r['steps_per_run']} | {r['steps_per_wall_s_median']:.0f} | "
                     f"{', '.join(f'{x:.0f}' for x in r['steps_per_wall_s_all'])} | "
                     f"{r['latency_us_median_of_runs']:.0f} | {r['latency_us_p99_of_runs']:.0f} |")
    if "cpu_gaps" in res:
        lines += ["", "Floor of the machine itself — a busy loop pinned to each CPU, all CPUs at once, records every gap "
                  "over 0.1 ms between two clock reads (time the CPU was taken away; nothing to wait on):", "",
                  "| CPU | gaps > 0.1 ms /s | > 0.5 ms /s | > 1 ms /s | > 10 ms /s | max gap | time lost |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for c, g in res["cpu_gaps"].items():
            lines.append(f"| {c} | {g['gaps_over_0.1ms_per_s']:.1f} | {g['gaps_over_0.5ms_per_s']:.1f} | "
                         f"{g['gaps_over_1ms_per_s']:.1f} | {g['gaps_over_10ms_per_s']:.2f} | {g['max_gap_ms']:.1f} ms | "
                         f"{g['time_lost_share'] * 100:.2f} % |")
    if "pingpong" in res:
        pp = res["pingpong"]
        lines += ["", f"Floor on this machine — bare rclpy ping-pong between two processes (reliable, same QoS): "
                  f"1 message: median {pp['1']['median_us']:.0f} µs, p99 {pp['1']['p99_us']:.0f} µs; "
                  f"6 messages out, 1 back: median {pp['6']['median_us']:.0f} µs, p99 {pp['6']['p99_us']:.0f} µs.",
                  "", "Stalls of the bare transport (same ping-pong): " + "; ".join(
                      f"{k} message(s): max {pp[k]['max_us'] / 1e3:.1f} ms, {pp[k]['over_1ms']} of {pp[k]['rounds']} "
                      f"rounds over 1 ms, {pp[k]['over_10ms']} over 10 ms" for k in ("1", "6")) + "."]
    if "pingpong_paced_1ms" in res:
        pp = res["pingpong_paced_1ms"]
        lines += ["", f"Paced like the realtime plant at 0.1 ms and real_time_factor 0.1 (6 messages out, 1 back, one "
                  f"round per 1 ms): median {pp['median_us']:.0f} µs, p99 {pp['p99_us']:.0f} µs, "
                  f"{pp['over_500us'] / pp['rounds'] * 100:.1f} % of rounds over 0.5 ms, "
                  f"{pp['over_1ms'] / pp['rounds'] * 100:.2f} % over 1 ms (the bare transport's own missed-deadline "
                  f"share at this period), max {pp['max_us'] / 1e3:.1f} ms."]
    lines += ["", "## Realtime", "",
              "| real_time_factor | scheduler | control step | rate Hz | post_stop | steps | missed share | overruns | "
              "latency median µs (median of runs) | latency p99 µs (median / max of runs) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in res["realtime_rtf_0.1"] + res["realtime_rtf_1.0"]:
        ps = "scenario" if r.get("post_stop_s") is None else f"{r['post_stop_s']:g} s"
        sched = f"SCHED_FIFO {r['sched_fifo']}" if r.get("sched_fifo") else "normal"
        lines.append(f"| {r['real_time_factor']:g} | {sched} | {r['control_step_s'] * 1e3:g} ms | {r['control_rate_hz']:.0f} | {ps} | "
                     f"{r['steps']} | {r['missed_share'] * 100:.2f} % | {r['overruns']} | "
                     f"{r['latency_us_median_median_of_runs']:.0f} | {r['latency_us_p99_median_of_runs']:.0f} / "
                     f"{r['latency_us_p99_max_of_runs']:.0f} |")
    lines += ["", f"Fastest control rate with real_time_factor 1.0 and <= 0.1 % missed deadlines: "
              f"{res['fastest_rate_rtf_1.0_hz'] or 'none of the tested rates'}"
              + (" Hz" if res["fastest_rate_rtf_1.0_hz"] else "") + ".", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
