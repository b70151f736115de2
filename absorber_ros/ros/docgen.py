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
| 0 | refuses to start (exit 2) if another `plant_node` or `controller_node` is on its domain and namespace, or another node publishes its sensor topics; else waits until every sensor topic has the controller as subscriber (`wait_for_controller`), every data topic has `wait_for_subscribers` further subscribers (recorders), and the command topic has a publisher; then starts (`auto_start`, or the `start_impact` service) | subscribes to the six sensor topics |
| 1 | publishes sample *k*: `sensors/p1`, `p2`, `T1`, `T2`, `acceleration`, `displacement` (all stamped `k dt_ns`, framed `<run id>/<frame>`) | collects the six messages with one stamp and its run's id into a `SensorSample` (T in K, NaN = missing) |
| 2 | waits for the command stamped `k dt_ns` and framed `<run id>/valve` | runs the controller, publishes `valve/command` (header.stamp = the sample's stamp, header.frame_id = `<run id>/valve`) and `controller/signals` (`<run id>/controller`) |
| 3 | publishes `/clock`, `truth`, `valve/actual` of sample *k* (off the sensor-to-command path), integrates step *k* under the command through the actuator model (`Plant.step`), *k* += 1, back to 1 | — |
| end | after the stop rule of `absorber sim` (stop + `control.post_stop`, or `control.duration_max`): writes `trace.csv`, `latency_us.csv`, then `summary.json` to `out_dir`, publishes a final diagnostic, exits if `exit_when_done` | keeps running; sample 0 of its plant's next run resets it |

* **Identity**: at each start the plant picks a run id `<plant id>-<n>` (8 hex digits, then the run
  number) and frames every per-step message with it as a tf prefix: `header.frame_id` =
  `<run id>/<frame>` (`3fa2c9d1-1/chamber1`). The controller binds to the run of the first sample 0
  it sees, answers in it (`<run id>/valve`), and resets only on sample 0 of the same plant's next
  run (or of another plant once its own has been silent for 1 s). Sensor messages of any other run,
  or without a run id, are dropped and counted (`foreign` in `controller/signals`, `foreign_messages`
  on `/diagnostics`); so are commands with another run id at the plant. A command framed with the id
  of *another plant's* run means two rigs share the topics: the plant aborts its run.
* **Handshake**: until the first command arrives, sample 0 is re-published every 0.25 s (not a miss);
  the controller answers a repeated sample 0 of its run again. `start_timeout` bounds the wait.
* **lockstep** (default): a command that does not arrive within `command_timeout` wall seconds is a
  **missed deadline**: the watchdog acts (below), the miss is counted (diagnostics, `missed_deadlines`
  in the summary) and the run goes on. Deterministic: the numbers equal the in-process `absorber sim`
  of the same scenario and seed.
* **realtime**: after the handshake, sample *k* is due at wall time `t0 + k P` with
  `P = dt / real_time_factor` (`period_us` in the summary; a `P` shorter than the loop's own
  sensor-to-command latency makes most steps miss, and the plant and `absorber run` say so). The
  command for sample *k* must arrive by the time sample *k*+1 is due, and never sooner than one
  period `P` after sample *k* actually went out; else it is a missed deadline (the watchdog acts; a
  command arriving later is counted in `late_commands` and ignored). The
  plant integrates as soon as the command arrives and publishes the next sample when it is due; a
  sample published more than one period late is an `overrun` (the plant's, not the controller's).
  After an overrun the plant catches up as fast as the loop goes, skipping no sample, and the
  controller still gets one period per sample. `summary.json` lists the first 100 `missed_steps`;
  `latency_us.csv` holds every step's latency. While a realtime run is on, the plant serves its
  services and parameter changes only when the next sample is due at least 1 ms ahead (an executor
  round costs ~0.2 ms), so at short periods a service call waits for the end of the run.
* **Watchdog**: a missed step holds the last command (its last profile value) for at most
  `hold_steps` steps (default: 1 ms of simulated time, 10 steps at 0.1 ms); after that the valve goes
  to the **safe area** until commands return (`safe_fallback_steps`, WARN). The safe area is
  `controller.safe_area` if the scenario sets it, else the passive area tuned for the scenario's own
  mass and velocity (`absorber tune-passive`, 7.12 mm² on the default impact): the largest constant
  opening that still stops the object within the stroke, so a stall at any moment ends at worst like
  the best passive absorber, never bottomed. No command for `abort_after` wall seconds (default 10 s)
  aborts the run.
* **Parameter changes** on either node apply at the next start: plant parameters and scenario keys at
  the next `start_impact` or `reset`, the controller's `strategy` and scenario keys at its plant's next
  run (the set call succeeds and the node logs that the change waits). A run is never rebuilt in flight.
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

## Faults

Every fault ends in a clear refusal or a safe, reported fallback; the run summary's keys (`summary.md`)
and `/diagnostics` (WARN or ERROR) say which.

| fault | plant_node | controller_node | reported as |
| --- | --- | --- | --- |
| another run on the same domain and namespace | refuses to start (exit 2; `absorber run` writes nothing); mid-run, commands of another plant's run abort the run | — | exit 2 with the domain, the namespace, `--domain-id` and `--namespace` |
| a stray message on a sensor topic (no or another run id, any stamp) | — | dropped, never reset by it | `foreign_messages` (signals `foreign`, diagnostics) |
| a foreign command (no or another run id) | dropped, never applied | — | `foreign_messages`, WARN |
| a well-formed command outside `[area_min, area_max]` | clamped to the range | — | `clamped_commands`, WARN in diagnostics |
| a malformed command (no points, empty or non-finite positions, bytes not CDR) | refused, treated as missing | — | `bad_commands`, WARN |
| a command for a past step, or after its realtime deadline | ignored | — | `late_commands` |
| no command in time (controller slow, stalled, dead) | holds `hold_steps`, then the safe area | — | `missed_deadlines`, `safe_fallback_steps`, WARN |
| no command for `abort_after` s | aborts: writes `trace.csv` and `summary.json` (`complete: false`, `aborted: "<reason>"`), ERROR; exit 1 with `exit_when_done` | — | `complete`, `aborted` |
| NaN / missing sensor value, a controller that raises or returns garbage | — | answers the safe area or the controller's own fault handling | WARN, `faults`, `last_fault` |
| `reset` mid-run | aborts the run (`aborted: "run aborted by reset"`), written like any abort; `absorber run` ends at once, exit 1 | — | `aborted` |
| SIGINT / SIGTERM / SIGHUP mid-run (SIGHUP: the terminal closed on the whole process group) | writes the run as aborted, exit 1 | exits | `aborted`; `absorber run` commits the run folder and exits 128 + the signal (exit codes below) |
| `ROS_DOMAIN_ID` (inherited or `--domain-id`) not an integer in [0, 232] | refuses before `rclpy.init`: one line, exit 2 | the same | `absorber run` / `absorber record` refuse it up front (exit 2, nothing written), naming `--domain-id` or `$ROS_DOMAIN_ID` |
| a namespace rclpy refuses (non-ASCII, too long for the rig's longest name) | refuses its `__ns:=` remap before `rclpy.init`: exit 2 | the same | exit 2 naming `--namespace` (`absorber_ros.ros.names.check_namespace`: rclpy's `validate_namespace`, and `validate_full_topic_name` of every topic and service the rig creates; the launch file's arguments take the same function) |
| a number the model cannot compute (`impact.mass` or `controller.mass` below K·h², the closed gas spring at the RK4 sub-step; an integer of any length out of range) | refused (exit 2; `ros2 param set` refused with the same message) | the same | the key and the smallest value that works (`params.min_mass`) |
| the disk of the run folder fills mid-run | writes what fits, one ERROR line (no `trace.csv.part` left), exit 1 | — | `absorber run` exits 1; `summary.json` (written over a placeholder reserved at the start) says `complete: false`, why and each process's `errors`; the recorder stops with one line, its completed chunks recoverable. A folder without `paths.FIRST_WRITE_BYTES` free is refused up front (exit 2) |
| the launcher dies (even SIGKILL) | parent-death watch (`ABSORBER_PARENT_PID`, `PR_SET_PDEATHSIG`): writes the run as aborted, exits within 1 s | exits | the staging folder `OUT.partial-<pid>` keeps the run; the recording is closed or recoverable |
| a parameter that cannot change mid-run | deferred to the next start (above) | `strategy` deferred to the next run | the node's log |

### Commands: inputs, outputs, signals

| fault | every `absorber` command |
| --- | --- |
| an input that is not a regular file (a device such as `/dev/zero`, a FIFO, a socket, a folder; symbolic links followed) for `analyze`, `replay`, `sweep-report` or `--scenario` | refused at once naming its kind (exit 2); a recording is read through a read-only map, never copied whole into memory |
| a recording of a rig in another namespace (`absorber run --namespace rig_a`) | `analyze` and `replay` (both modes) read the namespace from the `absorber_run` record, else from the topics; a file holding several rigs needs `--namespace` (exit 2 naming them) |
| `absorber sweep --scheduler tcp://HOST:PORT` that is no Dask scheduler (a web server, a silent acceptor, garbage) | refused within the connect timeout (`campaign.runner.CONNECT_TIMEOUT_S`), naming `--scheduler`, nothing run (exit 2) |
| `sweep-report` on a folder whose `results.parquet` belongs to another campaign | refused (exit 2) naming what does not match: the campaign fingerprint the sweep stamps into the table, or, for an unstamped table, its columns, strategies and run numbers |
| `analyze --out`, `compare --out`, `sweep-report` killed, interrupted or out of disk space mid-write | the files are staged in `DIR/.absorber-partial-<pid>` (a new DIR: a sibling, renamed as a whole) and put in place only once all are written: DIR keeps its earlier report whole; a dead process's staging folder goes with the next call |
| a second (or third) signal during a command's cleanup | the second is reported and does not interrupt the cleanup; a third, or a cleanup longer than `signals.CLEANUP_S`, ends the process at once with the first signal's code (children end by their lifeline) |
| a library that swallows a signal (CasADi's IPOPT interface turns Ctrl-C into a warning) | the signal is raised again once the call returns (`signals.kept_through`): `sim --controller nmpc` stops, reporting no numbers |

Exit codes (every `absorber` command; `absorber_ros.signals` for the signals):

| code | meaning |
| --- | --- |
| 0 | done: a complete run, a complete recording analysed or replayed, every run of a sweep finished (error rows counted) |
| 1 | `absorber run`: the run failed or was aborted (the run folder keeps what was recorded, its summary says `complete: false` and why); any command: its disk refused a write (full, read-only, over quota), with the file and the reason, not a traceback |
| 2 | refused, nothing written: a bad flag, scenario, name, number, path or input (`absorber run`: an output folder holding a run without `--overwrite`, another run on the domain and namespace, no room for the first writes); `absorber sweep`: also a cluster that is not one or failed mid-sweep (its journal keeps the finished runs: `--resume`) |
| 3 | `analyze` / `replay`: a recording of a run that did not complete, or a damaged, truncated or partly malformed one, used as far as it goes |
| 130 | SIGINT (Ctrl-C, once or more); `absorber record` and `absorber replay` take Ctrl-C as their normal end instead: 0 (replay: 3 if partial), with their counts |
| 143 | SIGTERM |
| 129 | SIGHUP (the terminal closed) |

A signal ends every command within a few seconds through its own cleanup: `absorber run` commits the run folder
with the run marked aborted, `absorber sweep` keeps its journal, staged outputs are dropped.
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


def summary_keys_table() -> str:
    """The run summary's keys (group, key, unit, meaning), from `absorber_ros.summary`."""
    from ..summary import key_table

    rows = ["| group | key | unit | meaning |", "| --- | --- | --- | --- |"]
    rows += [f"| {g} | `{k}` | {u} | {doc} |" for g, k, u, doc in key_table()]
    return "\n".join(rows)


def summary_md() -> str:
    return "\n".join([
        "# The run summary", "",
        "`absorber sim --json`, `absorber run --json`, `summary.json` and `absorber analyze --json` print one "
        "flat JSON object with these keys (generated from `absorber_ros.summary`; `Timing` only over ROS 2; "
        "NaN is written as null). The `{median, p99, max}` objects are in µs. `absorber run` adds "
        "`recording`, `recorded_counts` and `published_counts`.", "", summary_keys_table(), ""])


README_BEGIN, README_END = "<!-- summary-keys: begin -->", "<!-- summary-keys: end -->"


def readme_with_keys(text: str) -> str:
    """`text` (the README) with its summary-key list regenerated between the markers."""
    from ..summary import field_names

    i, j = text.index(README_BEGIN) + len(README_BEGIN), text.index(README_END)
    keys = ", ".join(f"`{k}`" for k in field_names())
    return text[:i] + f"\n{keys} (units and meanings: [`msgs_doc/summary.md`](msgs_doc/summary.md))\n" + text[j:]


def expected() -> dict[str, str]:
    return {"topics.md": topics_md(), "parameters.md": parameters_md(), "services.md": services_md(),
            "protocol.md": PROTOCOL, "summary.md": summary_md()}


def write(out: Path, readme: Path | None = None) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in expected().items():
        p = out / name
        p.write_text(text)
        paths.append(p)
    if readme is not None and readme.is_file():
        readme.write_text(readme_with_keys(readme.read_text()))
        paths.append(readme)
    return paths


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m absorber_ros.ros.docgen",
                                 description="Write the interface contract (topics, parameters, services, protocol).")
    ap.add_argument("out", nargs="?", default="msgs_doc", help="output directory (default: msgs_doc)")
    out = Path(ap.parse_args().out)
    for p in write(out, out.parent / "README.md"):
        print(p)
