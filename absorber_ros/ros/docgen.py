"""Generate `msgs_doc/` (the ROS interface contract as tables) from `topics.py` and `schema.py`.

``python -m absorber_ros.ros.docgen [DIR]`` rewrites the files; `tests/test_ros_contract.py` fails
when they are out of date, and compares them with the topics the live nodes create. No rclpy here.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..params import load_scenario
from ..topics import NS, SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS
from .schema import CONTROLLER_PARAMS, PLANT_PARAMS, ParamSpec, param_specs

SERVICES = (
    (f"{NS}/start_impact", "std_srvs/srv/Trigger", "plant_node",
     "start one impact (after a completed run: reset implicitly); the impact begins once the subscribers "
     "required by `wait_for_controller` / `wait_for_subscribers` are there"),
    (f"{NS}/reset", "std_srvs/srv/Trigger", "plant_node",
     "abort any run, rebuild the rig from the current parameters (changed scenario parameters take effect "
     "here), state idle"),
)

PROTOCOL = """# The lockstep protocol and timing modes

Stamps are exact integer nanoseconds of simulated time: sample *k* is stamped `k * dt_ns`
(`dt_ns = round(control.step * 1e9)`); `/clock` carries the same time. Time starts at 0 with the
rig at rest; the object hits at `impact.time` (rounded to a step).

| # | plant_node | controller_node |
| --- | --- | --- |
| 0 | waits until every sensor topic has the controller as subscriber (`wait_for_controller`), every data topic has `wait_for_subscribers` further subscribers (recorders), and the command topic has a publisher; then starts (`auto_start`, or the `start_impact` service) | subscribes to the six sensor topics |
| 1 | publishes sample *k*: `sensors/p1`, `p2`, `T1`, `T2`, `acceleration`, `displacement` (all stamped `k dt_ns`) | collects the six messages with one stamp into a `SensorSample` (T in K, NaN = missing) |
| 2 | waits for the command stamped `k dt_ns` | runs the controller, publishes `valve/command` (header.stamp = the sample's stamp) and `controller/signals` |
| 3 | publishes `/clock`, `truth`, `valve/actual` of sample *k* (off the sensor-to-command path), integrates step *k* under the command through the actuator model (`Plant.step`), *k* += 1, back to 1 | — |
| end | after the stop rule of `absorber sim` (stop + `control.post_stop`, or `control.duration_max`): writes `summary.json`, `trace.csv` to `out_dir`, publishes a final diagnostic, exits if `exit_when_done` | keeps running; a stamp 0 again means a new run (controller reset) |

* **Handshake**: until the first command arrives, sample 0 is re-published every 0.25 s (not a miss);
  the controller treats a repeated stamp 0 as a new run. `start_timeout` bounds the wait.
* **lockstep** (default): a command that does not arrive within `command_timeout` wall seconds is a
  **missed deadline**: the valve holds its last command (its last profile value), the miss is counted
  (diagnostics, `missed_deadlines` in the summary) and the run goes on. Deterministic: the numbers
  equal the in-process `absorber sim` of the same scenario and seed.
* **realtime**: after the handshake, sample *k* is due at wall time `t0 + k P` with
  `P = dt / real_time_factor` (`period_us` in the summary; a `P` shorter than the loop's own
  sensor-to-command latency makes most steps miss, and the plant and `absorber run` say so). The
  command for sample *k* must arrive by the time sample *k*+1 is due, and never sooner than one
  period `P` after sample *k* actually went out; else it is a missed deadline (hold, count; a
  command arriving later is counted in `late_commands` and ignored). The
  plant integrates as soon as the command arrives and publishes the next sample when it is due; a
  sample published more than one period late is an `overrun` (the plant's, not the controller's).
  After an overrun the plant catches up as fast as the loop goes, skipping no sample, and the
  controller still gets one period per sample. `summary.json` lists the first 100 `missed_steps`;
  `latency_us.csv` holds every step's latency. While a realtime run is on, the plant serves its
  services and parameter changes only when the next sample is due at least 1 ms ahead (an executor
  round costs ~0.2 ms), so at short periods a service call waits for the end of the run.
* **Incomplete samples**: if a newer stamp completes while an older one is still missing a channel,
  the older one is answered with NaN for the missing channels (counted as `incomplete_samples`).
* **Bad input**: a NaN/missing sensor value or a controller that raises never stops the controller
  node: the core controllers answer with their fault/safe area; an exception or a non-finite command
  falls back to `ControllerConfig.safe_area` (`controller.safe_area`, default `passive.area`). Each
  fault is reported on `/diagnostics` (WARN, `last_fault`) at once, then every `diagnostics_period`
  steps. A malformed valve command (no points, empty or non-finite positions) is refused by the plant
  (`bad_commands`, WARN) and treated like a missing one. Both nodes take their per-step topics raw
  and read the standard CDR themselves; bytes that do not parse as the topic's type are counted
  (`unreadable_messages` in the controller's diagnostics, `bad_commands` in the plant's) and dropped.
* **Latency** (`latency_us` in the summary): wall time from the plant publishing sample *k* to the
  plant receiving the command for *k*, per step (median, p99, max).
"""


def _qos(t: object) -> str:
    q = t.qos  # type: ignore[attr-defined]
    return f"{q.reliability}, {q.durability}, {q.history} {q.depth}"


def topics_md() -> str:
    rows = ["# Topics", "",
            f"Names under `{NS}` are relative to the nodes' namespace (remap with `--ros-args -r __ns:=/other`).",
            "Every message is stamped with the simulated time of its sample (exact ns); NaN = missing value.", "",
            "| name | type | unit | frame | rate | QoS | publisher | subscribers | meaning |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for t in TOPICS:
        rows.append(f"| `{t.name}` | `{t.type}` | {t.unit} | {t.frame or '—'} | {t.rate} | {_qos(t)} | {t.publisher} "
                    f"| {', '.join(t.subscribers) or '— (analysis, recorders)'} | {t.description} |")
    rows += ["", "## Named vectors (`sensor_msgs/msg/JointState`: `name[i]` labels `position[i]`)", "",
             "| topic | names, in order |", "| --- | --- |",
             f"| `{NS}/truth` | {', '.join(TRUTH_FIELDS)} |",
             f"| `{NS}/controller/signals` | {', '.join(SIGNAL_FIELDS)} |", "",
             "Truth: SI units, temperatures in K, `impacted`/`bottomed` 0 or 1. Signals: `a_opt` and `a_pred` "
             "m/s², `dF` N, `stage` = index into `absorber_ros.control.STAGES`, `compute_us` µs, `fault` 0/1.", "",
             "Message fields: FluidPressure `fluid_pressure` Pa (`variance` = noise²); Temperature `temperature` °C; "
             "AccelStamped `accel.linear.x`; JointState displacement `position[0]` (joint `piston`); valve "
             "actual `position[0]` (joint `valve`); JointTrajectory command: joint `valve`, n points at "
             "`time_from_start` = j dt/(n-1) (one point = constant over the step), `positions[0]` = area m².", ""]
    return "\n".join(rows)


def _default(sp: ParamSpec) -> str:
    v = sp.default
    if sp.kind is float and isinstance(v, float) and math.isnan(v):
        return "NaN (not set)"
    if sp.kind is list:
        return "[]"
    if sp.kind is str:
        return f"`{v}`" if v else "''"
    return f"`{v!r}`" if sp.kind is not bool else f"`{str(v).lower()}`"


def _table(specs: list[ParamSpec] | tuple[ParamSpec, ...]) -> list[str]:
    rows = ["| name | type | default | range | unit | meaning |", "| --- | --- | --- | --- | --- | --- |"]
    for sp in specs:
        typ = "string[]" if sp.kind is list else sp.ros_type
        rows.append(f"| `{sp.name}` | {typ} | {_default(sp)} | {sp.range_text() or '—'} | {sp.unit or '—'} | "
                    f"{sp.doc} |")
    return rows


def parameters_md() -> str:
    gen = param_specs(load_scenario("default"))
    out = ["# Parameters", "",
           "`scenario`, `overrides`, `timing` and `executor` are read-only (fixed at start). controller_node "
           "also takes `use_sim_time` (the launcher sets it true; the plant is the clock and needs none). A value outside its range, of the wrong type, or one "
           "the scenario validation refuses is rejected with the reason and the old value kept; at start it "
           "makes the node exit with code 2 naming the parameter.", "",
           "## plant_node", "", *_table(PLANT_PARAMS), "",
           "## controller_node", "", *_table(CONTROLLER_PARAMS), "",
           "## Scenario parameters (both nodes)", "",
           "Generated from the scenario dataclasses (`absorber_ros.params`): declared with the values of the "
           "loaded `scenario` (+ `overrides`) as defaults (shown: `default`), a `ParameterDescriptor` "
           "(description, unit, `FloatingPointRange`/`IntegerRange`). plant_node applies changes at the next "
           "reset/start; controller_node rebuilds its controller at once. Optional values are NaN when not set. "
           "Lists (`impact.pulses`) and `impact.second` come only from the scenario file or `overrides`.", "",
           *_table(gen), ""]
    return "\n".join(out)


def services_md() -> str:
    rows = ["# Services", "", "| name | type | server | meaning |", "| --- | --- | --- | --- |"]
    for name, typ, server, doc in SERVICES:
        rows.append(f"| `{name}` | `{typ}` | {server} | {doc} |")
    rows += ["", "Both nodes also offer the standard rclpy parameter services (`~/get_parameters`, "
             "`~/set_parameters`, `~/describe_parameters`, `~/list_parameters`, ...).", ""]
    return "\n".join(rows)


def write(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    files = {"topics.md": topics_md(), "parameters.md": parameters_md(), "services.md": services_md(),
             "protocol.md": PROTOCOL}
    paths = []
    for name, text in files.items():
        p = out / name
        p.write_text(text)
        paths.append(p)
    return paths


def expected() -> dict[str, str]:
    return {"topics.md": topics_md(), "parameters.md": parameters_md(), "services.md": services_md(),
            "protocol.md": PROTOCOL}


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m absorber_ros.ros.docgen",
                                 description="Write the interface contract (topics, parameters, services, protocol).")
    ap.add_argument("out", nargs="?", default="msgs_doc", help="output directory (default: msgs_doc)")
    for p in write(Path(ap.parse_args().out)):
        print(p)
