"""Generate `msgs_doc/` (the ROS interface contract as tables) from `topics.py` and `schema.py`.

``python -m absorber_ros.ros.docgen [DIR]`` rewrites the files; `tests/test_ros_contract.py` fails
when they are out of date, and compares them with the topics the live nodes create. No rclpy here.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..scenario_file import load_scenario
from ..topics import NS, SIGNAL_FIELDS, TOPICS, TRUTH_FIELDS
from .dds import heartbeat_ms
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
| 0 | (active) refuses to start (exit 2) if another `plant_node` or `controller_node` is on its domain and namespace, or another node publishes its sensor topics; else waits until every sensor topic has the controller as subscriber (`wait_for_controller`), every data topic and the clock have `wait_for_subscribers` further subscribers (recorders), and the command topic has a publisher; then starts (`auto_start`, or the `start_impact` service) | (active) subscribes to the six sensor topics |
| 1 | publishes sample *k*: `sensors/p1`, `p2`, `T1`, `T2`, `acceleration`, `displacement` (all stamped `k dt_ns`, framed `<run id>/<frame>`) | collects the six messages with one stamp and its run's id into a `SensorSample` (T in K, NaN = missing) |
| 2 | waits for the command stamped `k dt_ns` and framed `<run id>/valve` | runs the controller, publishes `valve/command` (header.stamp = the sample's stamp, header.frame_id = `<run id>/valve`) and `controller/signals` (`<run id>/controller`) |
| 3 | publishes `/clock`, `truth`, `valve/actual` of sample *k* (off the sensor-to-command path), integrates step *k* under the command through the actuator model (`Plant.step`), *k* += 1, back to 1 | — |
| end | after the stop rule of `absorber sim` (stop + `control.post_stop`, or `control.duration_max`): writes `trace.csv`, `latency_us.csv`, then `summary.json` to `out_dir`, publishes a final diagnostic, exits if `exit_when_done` | keeps running; sample 0 of its plant's next run resets it |

* **Managed nodes** (ROS 2 lifecycle, `rclpy.lifecycle`; `ros2 lifecycle get/set /absorber/plant_node`).
  Both nodes start `unconfigured` and, with `autostart` (default true), configure and activate
  themselves at start-up (a refused configuration: exit 2, as before); `autostart:=false` leaves the
  transitions to `ros2 lifecycle set` or a launch file (`launch/absorber.launch.py` drives them).
  `configure` loads the scenario and the generated parameters, compiles the kernels, tunes the safe
  area and creates the topics (plant: publishers, command and signals subscriptions, the session;
  controller: the controller and its kernel, the publishers). `activate`: the plant is ready for
  impacts (with `auto_start` it starts as soon as step 0's conditions hold); the controller
  subscribes to the six sensor topics, so a plant waiting for its controller never starts against
  one that is inactive or still compiling. An `inactive` plant publishes nothing and refuses
  `start_impact` (and `reset` while unconfigured) with the reason; an inactive controller is not
  subscribed. `deactivate` is refused while a run is on (the plant: `reset` aborts one; the
  controller: until its plant's run has been silent for 1 s); `cleanup` destroys what `configure`
  created; `shutdown` ends the process (a run that is on is written as aborted). A transition the
  current state does not allow (activate while active, cleanup mid-run) is refused with the reason
  in the node's log, and the node stays as it was. Each node also has the standard lifecycle
  services (`<node>/change_state`, `get_state`, ...) and topic `<node>/transition_event`.
* **Identity**: at each start the plant picks a run id `<plant id>-<n>` (8 hex digits, then the run
  number) and frames every per-step message with it as a tf prefix: `header.frame_id` =
  `<run id>/<frame>` (`3fa2c9d1-1/chamber1`). The controller binds to the run of the first sample 0
  it sees, answers in it (`<run id>/valve`), and resets only on sample 0 of the same plant's next
  run (or of another plant once its own has been silent for 1 s). Sensor messages of any other run,
  or without a run id, are dropped and counted (`foreign` in `controller/signals`, `foreign_messages`
  on `/diagnostics`); so are commands with another run id at the plant. A command framed with the id
  of *another plant's* run means two rigs share the topics: the plant aborts its run.
* **Writers** (a partner is a writer, not a tag): the run id is public, so it cannot prove who sent a
  message. Each message arrives with the GID of the DDS writer that sent it; the plant takes valve
  commands and signals only from a writer that the graph (`get_publishers_info_by_topic`) shows as
  `controller_node`'s in its own namespace, the controller takes sensor samples only from
  `plant_node`'s. The first such message pins the writer (a restarted partner's new writer is pinned in
  its place); a message of any other writer is foreign whatever run id it copies: dropped, counted
  (`foreign_messages`), a WARN diagnostic and log line naming the writer's node, and `absorber run`
  prints them. A second writer on the command topic is reported when the run starts and at once when it
  appears mid-run (checked every `diagnostics_period` steps). See "Trust" below for what this cannot do.
* **Handshake**: until the first command arrives, sample 0 is re-published every 0.25 s (not a miss);
  the controller answers a repeated sample 0 of its run again (when all six of its messages came); repeats
  queued while the controller was busy (a first run compiling) and taken with the original are the same
  sample: neither foreign nor answered twice. `start_timeout` bounds the wait.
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
  `latency_us.csv` holds every step's latency. While a realtime run is on, the plant serves its own
  services (`reset`, `start_impact`) at once (the loop's wait set wakes on their requests; one
  executor round, ~0.2 ms, may cost a deadline), and parameter changes only when the next sample is
  due at least 1 ms ahead, so at short periods a parameter change waits for the end of the run.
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
  Changes apply in the order received: the next run is built from the parameters as they are at its
  start (a change deferred during a run never overrides a later one), so `ros2 param get` always tells
  what the next run uses.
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

## Trust

What the writer check protects against: a node on the same domain that publishes on this rig's topics,
by mistake or on purpose, with or without a copied run id (a stray test publisher, a second controller
under another name, a replayed recording): its messages are never applied and are reported. So a
recording replayed onto the graph (`python -m absorber_ros.ros.replay`, `ros2 bag play`) does not drive a
live controller_node (its samples are foreign there); `absorber replay --controller` runs a controller
on a recording in-process. A test or tool that stands in for a partner takes the partner's node name in
the rig's namespace (`Probe(domain, "plant_node", "/absorber")`). What it
cannot do: authenticate. Anyone on an open DDS domain reads every topic, and a node that names itself
`controller_node` (or `plant_node`) in the rig's namespace looks like the partner in the graph (the plant
then sees two controllers and refuses to start, but a node that appears mid-run under that name is not
told apart). The per-message check needs the writer GID, which Jazzy's rclpy does not hand over; the
nodes take it from rcl's own take (`fastwait.GidTake`) on the `fast` executor path. On the public path
(`ABSORBER_PUBLIC_WAIT=1`, `executor:=single`) messages are matched by run id only, and the node says so
once (WARN).

For an untrusted network use DDS Security through SROS2: authenticated participants, encrypted topics,
and access control on who may publish `valve/command`. The commands a user runs (sros2's `ros2 security`;
it is not part of this project's tool wheels, so this is documented, not tested here):

    ros2 security create_keystore ~/absorber_keystore
    export ROS_SECURITY_KEYSTORE=~/absorber_keystore ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce

    # one enclave per node, each started by hand (the two-terminal way), with access control:
    ros2 security create_enclave ~/absorber_keystore /absorber/plant_node
    ros2 security create_enclave ~/absorber_keystore /absorber/controller_node
    ros2 security create_permission ~/absorber_keystore /absorber/controller_node policy.xml  # e.g. only it
    #   may publish /absorber/valve/command (a policy XML in the sros2 policy format)
    ros2 run absorber_ros controller_node --ros-args --enclave /absorber/controller_node
    ros2 run absorber_ros plant_node --ros-args --enclave /absorber/plant_node

    # or one enclave for every process of `absorber run` (they share one environment):
    ros2 security create_enclave ~/absorber_keystore /absorber
    ROS_SECURITY_ENCLAVE_OVERRIDE=/absorber absorber run ...

With `ROS_SECURITY_STRATEGY=Enforce` a process without a valid enclave cannot join the domain at all;
one shared enclave authenticates the rig as a whole (strangers are kept out), per-node enclaves with
permissions also decide which node may write which topic.

## Faults

Every fault ends in a clear refusal or a safe, reported fallback; the run summary's keys (`summary.md`)
and `/diagnostics` (WARN or ERROR) say which.

| fault | plant_node | controller_node | reported as |
| --- | --- | --- | --- |
| another run on the same domain and namespace | refuses to start (exit 2; `absorber run` writes nothing); mid-run, commands of another plant's run abort the run | — | exit 2 with the domain, the namespace, `--domain-id` and `--namespace` |
| a stray message on a sensor topic (no or another run id, any stamp) | — | dropped, never reset by it | `foreign_messages` (signals `foreign`, diagnostics) |
| a foreign command (no or another run id) | dropped, never applied | — | `foreign_messages`, WARN |
| a stranger copies the run id and answers each sample with a well-formed command (or sensor value) | dropped, never applied: not the controller's writer | likewise for sensor samples not from the plant's writer | `foreign_messages`, WARN naming the writer's node, `absorber run` prints it |
| a second writer on the command topic (before or mid-run) | its messages dropped | — | WARN at the start or at once mid-run, naming its node |
| a well-formed command outside `[area_min, area_max]` | clamped to the range | — | `clamped_commands`, WARN in diagnostics |
| a malformed command (no points, empty or non-finite positions, bytes not CDR) | refused, treated as missing | — | `bad_commands`, WARN |
| a command for a past step, or after its realtime deadline | ignored | — | `late_commands` |
| no command in time (controller slow, stalled, dead) | holds `hold_steps`, then the safe area | — | `missed_deadlines`, `safe_fallback_steps`, WARN |
| no command for `abort_after` s | aborts: writes `trace.csv` and `summary.json` (`complete: false`, `aborted: "<reason>"`), ERROR; exit 1 with `exit_when_done` | — | `complete`, `aborted` |
| NaN / missing sensor value, a controller that raises or returns garbage | — | answers the safe area or the controller's own fault handling | WARN, `faults`, `last_fault` |
| `start_impact` on a plant whose controller (or recorder) is not there | keeps waiting; at `start_timeout` says what it waits for (WARN, log and diagnostics, again every `start_timeout`), starts the impact as soon as they appear; `reset` cancels (`auto_start` runs, `absorber run`: exit 1 at `start_timeout`) | — | WARN "start_impact waits: ..." |
| `reset` mid-run (any pace, even a realtime period with no slack) | served at once: aborts the run (`aborted: "run aborted by reset"`), written like any abort; `absorber run` ends at once, exit 1 | — | `aborted` |
| a recorder that subscribes late (`absorber run --live --live-wait`: once a viewer subscribed) | the plant starts only once every data topic and `/clock` have their extra subscribers (`wait_for_subscribers`; the controller's own `/clock` subscription does not count as one) | — | — (before: the first clock tick missing, the recording incomplete, exit 1) |
| `absorber replay` at `--rate 0` to a subscriber that falls behind | waits up to 30 s after the last message for every subscriber to acknowledge (reliable repair), interruptible; says so if one did not (`acknowledged: false` in its JSON line) | — | — |
| the recorder stalls (SIGSTOP, no CPU) mid-run | publishes on: the contract depth (100 000 messages per topic) keeps what the recorder has not acknowledged; at the end waits up to 10 s in all for its subscribers to acknowledge, and writes `published_seq` (first and last sequence number per topic) into `summary.json` | — | the recorder compares: `recording.json` `complete: false`, `missing` (sequence ranges per topic), `lost`; `absorber run` exit 1 naming the topics and ranges |
| a node left idle between runs | waits on events (services, parameters, messages, signals), no polling: ~0.001 s CPU per idle second | the same (~0.002 s/s) | — |
| a cold first run (numba's cache empty or stale: a fresh install) | `absorber run` prints one line, "compiling the plant and controller kernels, first run only, about 30 s", and lets the plant wait up to 900 s for its controller (the `--timeout` grows as much); the impact starts only when the controller subscribes, which it does once compiled | compiles before it subscribes (its log says so first) | the one line; the nodes' logs |
| SIGINT / SIGTERM / SIGHUP mid-run (SIGHUP: the terminal closed on the whole process group) | writes the run as aborted, exit 1 | exits | `aborted`; `absorber run` commits the run folder and exits 128 + the signal (exit codes below) |
| `ROS_DOMAIN_ID` (inherited or `--domain-id`) not an integer in [0, 232] | refuses before `rclpy.init`: one line, exit 2 | the same | `absorber run` / `absorber record` refuse it up front (exit 2, nothing written), naming `--domain-id` or `$ROS_DOMAIN_ID` |
| a namespace rclpy refuses (non-ASCII, too long for the rig's longest name) | refuses its `__ns:=` remap before `rclpy.init`: exit 2 | the same | exit 2 naming `--namespace` (`absorber_ros.ros.names.check_namespace`: rclpy's `validate_namespace`, and `validate_full_topic_name` of every topic and service the rig creates; the launch file's arguments take the same function) |
| a number the model cannot compute (`impact.mass` or `controller.mass` below K·h², the closed gas spring at the RK4 sub-step; an integer of any length out of range) | refused (exit 2; `ros2 param set` refused with the same message) | the same | the key and the smallest value that works (`params.min_mass`) |
| the disk of the run folder fills mid-run | writes what fits, one ERROR line (no `trace.csv.part` left), exit 1 | — | `absorber run` exits 1; `summary.json` (written over a placeholder reserved at the start) says `complete: false`, why and each process's `errors`; the recorder stops with one line, its completed chunks recoverable. A folder without `paths.FIRST_WRITE_BYTES` free is refused up front (exit 2) |
| the launcher dies (even SIGKILL) | parent-death watch (`ABSORBER_PARENT_PID`, `PR_SET_PDEATHSIG`): writes the run as aborted, exits within 1 s | exits | the staging folder `OUT.partial-<pid>` keeps the run; the recording is closed or recoverable |
| `ros2 param set ... disturbance.custom M:F` (a parameter that names code) at run time | refused (the set fails with the reason): a force law is set where the run is launched (`--set`, scenario file, `overrides`, parameter file), or is one registered as an entry point in `absorber_ros.force_laws`; nothing is imported | the same | the set call's reason |
| a parameter that cannot change mid-run | deferred to the next start (above) | `strategy` and scenario keys deferred to the next run, which is built from the parameters as they are then (a later change wins) | the node's log; `ros2 param get` |
| a lifecycle transition at the wrong time (activate while active, deactivate or cleanup mid-run) | refused, the run goes on | refused (deactivate mid-run) | `ros2 lifecycle set` says it failed; the node's log says why (WARN) |
| `start_impact` while unconfigured or inactive | refused | — | the service's `message` names the state and the `ros2 lifecycle set` to call |

### Commands: inputs, outputs, signals

| fault | every `absorber` command |
| --- | --- |
| an input that is not a regular file (a device such as `/dev/zero`, a FIFO, a socket, a folder; symbolic links followed) for `analyze`, `replay`, `sweep-report` or `--scenario` | refused at once naming its kind (exit 2); a recording is read through a read-only map, never copied whole into memory |
| a recording of a rig in another namespace (`absorber run --namespace rig_a`) | `analyze` and `replay` (both modes) read the namespace from the `absorber_run` record, else from the topics; a file holding several rigs needs `--namespace` (exit 2 naming them) |
| `absorber sweep --scheduler tcp://HOST:PORT` that is no Dask scheduler (a web server, a silent acceptor, garbage) | refused within the connect timeout (`campaign.runner.CONNECT_TIMEOUT_S`), naming `--scheduler`, nothing run (exit 2) |
| `sweep-report` on a folder whose `results.parquet` belongs to another campaign | refused (exit 2) naming what does not match: the campaign fingerprint the sweep stamps into the table, or, for an unstamped table, its columns, strategies and run numbers |
| `analyze --out`, `compare --out`, `sweep-report` killed, interrupted or out of disk space mid-write | the files are staged in `DIR/.absorber-partial-<pid>` (a new DIR: a sibling, renamed as a whole) and put in place only once all are written: DIR keeps its earlier report whole; a dead process's staging folder goes with the next call |
| a second (or third) signal during a command's cleanup | the second is reported and does not interrupt the cleanup; a third, or a cleanup longer than `signals.CLEANUP_S`, ends the process at once with the first signal's code (children end by their lifeline) |
| a library that swallows a signal (CasADi's IPOPT interface turns Ctrl-C into a warning; its operators, building the NMPC problem, drop it outright or make an error of it) | the signal is raised again once the call returns, also in place of the library's error (`signals.kept_through`, around the solve and the build): `sim` and `compare` with `nmpc` stop, reporting no numbers |
| Ctrl-C of a first `absorber sweep` (numba's cache empty: the forkserver compiling the kernels) | the sweep ends the forkserver too: everything is gone within seconds (before, it compiled on for ~40 s, holding the terminal's output) |
| Ctrl-C while the `absorber` command loads its modules (console script or `python -m`) | exit 130 at once, no traceback (the load-time handlers are set before anything else loads) |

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
             "`time_from_start` = j dt/(n-1) (one point = constant over the step), `positions[0]` = area m².", "",
             "Reliable writers send a heartbeat every "
             f"{heartbeat_ms():g} ms (Fast DDS's default: 3 s): every absorber_ros process starts with the profile "
             "`absorber_ros/ros/fastdds_profile.xml` (`absorber_ros.ros.dds`) unless `FASTRTPS_DEFAULT_PROFILES_FILE` "
             "or `FASTDDS_DEFAULT_PROFILES_FILE` names your own or `RMW_IMPLEMENTATION` another RMW. A lost sample is "
             "asked for again within a heartbeat, and the plant's wait for the tail to be acknowledged at the end of a "
             "run takes that long, not up to 3 s.", ""]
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
           "## plant_node", "",
           "Generated from the run protocol's settings (`absorber_ros.session.SessionConfig`) and the node's own "
           "(`absorber_ros.ros.schema.PlantConfig`), after the ones both nodes have.", "",
           *_table(PLANT_PARAMS), "",
           "## controller_node", "", *_table(CONTROLLER_PARAMS), "",
           "## Scenario parameters (both nodes)", "",
           "Generated from the scenario dataclasses (`absorber_ros.params`): declared with the values of the "
           "loaded `scenario` (+ `overrides`) as defaults (shown: `default`), a `ParameterDescriptor` "
           "(description, unit, `FloatingPointRange`/`IntegerRange`). Each node builds its next run from the "
           "parameters as they are at that run's start: a change during a run waits for the next one, in the order "
           "received (protocol.md). Optional values are NaN when not set. "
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
        "`recording` (with `complete` and the `missing` publisher-sequence ranges per topic: what the "
        "recorder could not record), `recorded_counts` and `published_counts`; plant_node's own `summary.json` "
        "(ROS 2 runs) adds `published_seq` (topic -> [first, last] sequence number it published this run, what "
        "the recorder checks against).", "", summary_keys_table(), ""])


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
