"""Recording benchmark: recorder throughput and CPU, file size per simulated second, `absorber analyze` time.

    PYTHONPATH=. python benchmarks/bench_recording.py     # -> benchmarks/results/recording.{json,md}

1. Throughput: the recorder process vs a publisher process (tests/test_recording_publisher.py) sending
   the full contract topic set of the default run, repeated, as fast as it can. Sustained rate =
   recorded messages / recorder's active wall time (first to last message); losses from the
   publishers' sequence numbers.
1b. Starved recorder: the same, with the recorder pinned to CPU 0 next to busy loops (it gets 1/(n+1)
   of one CPU) and the publisher alone on CPU 1, so the recorder falls far behind a flat-out
   publisher; the contract QoS (keep-last `DATA_QOS.depth`) must still lose nothing.
2. CPU share in a lockstep run: `absorber run` (plant + controller + recorder processes) if the
   launcher is there, else the publisher at its full speed: recorder CPU s / run wall s, and
   recorder CPU / CPU of all processes of the run.
3. File size per second of simulated time (default scenario, all topics).
4. `absorber analyze RUN.mcap --json` end to end (new process, best of 5), in-process reconstruct,
   and with `--out` (5 PNG + HTML).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import write_results  # noqa: E402

from absorber_ros.ros.graph import next_domain_id  # noqa: E402
from absorber_ros.topics import DATA_QOS  # noqa: E402

PY = sys.executable


def env(domain: int) -> dict[str, str]:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1", MPLBACKEND="Agg")


def children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def record_fixture(tmp: Path, domain: int, *pub_args: str, hogs: int = 0) -> tuple[dict, dict, float]:
    """Recorder + fixture publisher; with `hogs`, the recorder shares CPU 0 with that many busy loops."""
    out = tmp / "run.mcap"
    ready = tmp / "ready"
    pin_rec = ["taskset", "-c", "0"] if hogs else []
    pin_pub = ["taskset", "-c", "1"] if hogs else []
    rec = subprocess.Popen([*pin_rec, PY, "-m", "absorber_ros.ros.recorder", "--out", str(out), "--ready-file",
                            str(ready)], cwd=ROOT, env=env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    while not ready.exists():
        time.sleep(0.05)
    busy = [subprocess.Popen([*pin_rec, PY, "-c", "while True: pass"]) for _ in range(hogs)]
    cpu0 = children_cpu()
    t0 = time.monotonic()
    try:
        pub = subprocess.run([*pin_pub, PY, str(ROOT / "tests" / "test_recording_publisher.py"), *pub_args],
                             cwd=ROOT, env=env(domain), capture_output=True, text=True, timeout=600)
    finally:
        for b in busy:
            b.kill()
            b.wait()
    time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    stdout, err = rec.communicate(timeout=60)
    wall = time.monotonic() - t0
    doc = json.loads(stdout.strip().splitlines()[-1])
    pdoc = json.loads(pub.stdout.strip().splitlines()[-1])
    pdoc["all_cpu_s"] = children_cpu() - cpu0
    pdoc["run_wall_s"] = wall
    return doc, pdoc, wall


def launcher_available() -> bool:
    return (ROOT / "absorber_ros" / "launcher.py").exists() and (ROOT / "plant_node").exists()


def lockstep_run(tmp: Path, domain: int) -> dict | None:
    if not launcher_available():
        return None
    cpu0 = children_cpu()
    t0 = time.monotonic()
    r = subprocess.run([PY, "-m", "absorber_ros", "run", "--out", str(tmp), "--json"], cwd=ROOT, env=env(domain),
                       capture_output=True, text=True, timeout=600)
    wall = time.monotonic() - t0
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return None
    summary = json.loads(r.stdout)
    counts_file = tmp / "recording.json"
    if not counts_file.exists():
        return {"summary": summary, "recorded": False}
    counts = json.loads(counts_file.read_text())
    return {"summary": summary, "counts": counts, "wall_s": wall, "all_cpu_s": children_cpu() - cpu0,
            "mcap": str(tmp / "run.mcap")}


def best(cmd: list[str], n: int, domain: int) -> float:
    b = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        r = subprocess.run(cmd, cwd=ROOT, env=env(domain), capture_output=True, text=True, timeout=300)
        b = min(b, time.perf_counter() - t0)
        assert r.returncode in (0, 3), r.stderr
    return b


def main() -> int:
    res: dict = {"load_avg_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        # 1. throughput, default run repeated 10 times, publisher as fast as it can
        (tmp / "tp").mkdir()
        doc, pub, _ = record_fixture(tmp / "tp", next_domain_id(), "--repeat", "10")
        recorded = doc["messages"]
        published = sum(pub["published_counts"].values())
        res["throughput"] = {
            "published": published, "recorded": recorded, "lost": doc["lost"],
            "publisher_wall_s": pub["wall_s"], "publisher_msgs_per_s": published / pub["wall_s"],
            "recorder_active_wall_s": doc["recorder_active_wall_s"],
            "recorder_msgs_per_s": recorded / doc["recorder_active_wall_s"],
            "recorder_cpu_s": doc["recorder_cpu_s"],
            "recorder_cpu_us_per_msg": doc["recorder_cpu_s"] / recorded * 1e6,
            "recorder_capacity_msgs_per_cpu_s": recorded / doc["recorder_cpu_s"],
            "wait_path": doc.get("wait_path"),
        }
        # 1b. starved recorder: 1/4 of CPU 0 against a publisher alone on CPU 1
        if (os.cpu_count() or 1) >= 2 and shutil.which("taskset"):
            (tmp / "starved").mkdir()
            hogs = 3
            sd, sp, _ = record_fixture(tmp / "starved", next_domain_id(), "--repeat", "20", hogs=hogs)
            sent = sum(sp["published_counts"].values())
            res["starved"] = {"hogs_on_recorder_cpu": hogs, "published": sent, "recorded": sd["messages"],
                              "lost": sd["lost"], "publisher_wall_s": sp["wall_s"],
                              "publisher_msgs_per_s": sent / sp["wall_s"],
                              "recorder_active_wall_s": sd["recorder_active_wall_s"],
                              "recorder_msgs_per_s": sd["messages"] / sd["recorder_active_wall_s"],
                              "max_backlog_msgs_estimate": sent * (1 - sp["wall_s"] / sd["recorder_active_wall_s"]),
                              "depth": DATA_QOS.depth}
        # 3. file size per simulated second: one default run
        (tmp / "one").mkdir()
        doc1, pub1, wall1 = record_fixture(tmp / "one", next_domain_id())
        res["file"] = {"size_bytes": doc1["size_bytes"], "sim_s": doc1["sim_duration_s"],
                       "bytes_per_sim_s": doc1["size_bytes"] / doc1["sim_duration_s"],
                       "messages": doc1["messages"], "bytes_per_msg": doc1["size_bytes"] / doc1["messages"]}
        # 2. CPU share in a lockstep run
        run = lockstep_run(tmp / "run", next_domain_id())
        if run and run.get("counts"):
            c = run["counts"]
            wall = run["summary"].get("wall_time_s") or run["wall_s"]
            res["lockstep"] = {
                "source": "absorber run (plant_node + controller_node + recorder processes)",
                "steps": run["summary"]["steps"], "run_wall_s": wall, "launcher_wall_s": run["wall_s"],
                "recorder_cpu_s": c["recorder_cpu_s"], "all_processes_cpu_s": run["all_cpu_s"],
                "recorder_cpu_share_of_one_core": c["recorder_cpu_s"] / wall,
                "recorder_share_of_run_cpu": c["recorder_cpu_s"] / run["all_cpu_s"],
                "recorded": c["messages"], "lost": c.get("lost"), "size_bytes": c["size_bytes"],
                "bytes_per_sim_s": c["size_bytes"] / c["sim_duration_s"]}
            mcap = run["mcap"]
        else:
            res["lockstep"] = {
                "source": "publisher fixture at full speed (absorber run not available in this tree)",
                "recorder_cpu_s": doc1["recorder_cpu_s"], "all_processes_cpu_s": pub1["all_cpu_s"],
                "run_wall_s": wall1, "recorder_cpu_share_of_one_core": doc1["recorder_cpu_s"] / wall1,
                "recorder_share_of_run_cpu": doc1["recorder_cpu_s"] / pub1["all_cpu_s"]}
            mcap = doc1["file"]
            # the fixture's recording has no scenario record: write one the way the launcher does
            mcap_fixed = tmp / "sim.mcap"
            sys.path.insert(0, str(ROOT / "tests"))
            from conftest import scenario
            from test_recording_support import write_sim_recording

            write_sim_recording(mcap_fixed, scenario())
            mcap = str(mcap_fixed)
        # 4. analyze
        from absorber_ros.analysis import analyze_file

        t_in = float("inf")
        for _ in range(7):
            t0 = time.perf_counter()
            analyze_file(mcap)
            t_in = min(t_in, time.perf_counter() - t0)
        res["analyze"] = {
            "file": Path(mcap).name,
            "cli_json_s": best([PY, "-m", "absorber_ros", "analyze", mcap, "--json"], 5, next_domain_id()),
            "cli_with_figures_s": best([PY, "-m", "absorber_ros", "analyze", mcap, "--out", str(tmp / "fig")], 3, next_domain_id()),
            "in_process_reconstruct_s": t_in,
            "python_startup_s": best([PY, "-c", "pass"], 5, next_domain_id()),
            "target_s": 1.0,
        }
    tp, fl, ls, an = res["throughput"], res["file"], res["lockstep"], res["analyze"]
    st = res.get("starved")
    starved_row = (f"| messages lost, recorder starved (pinned to CPU 0 with {st['hogs_on_recorder_cpu']} busy loops; "
                   f"publisher alone on CPU 1) | {sum(st['lost'].values())} of {st['published']} (publisher "
                   f"{st['publisher_msgs_per_s']:.0f} msgs/s, recorder {st['recorder_msgs_per_s']:.0f} msgs/s, up to "
                   f"≈ {st['max_backlog_msgs_estimate']:.0f} msgs behind; keep-last depth {st['depth']} per topic) |\n"
                   ) if st else ""
    md = f"""# Recording benchmark

Command: `PYTHONPATH=. python benchmarks/bench_recording.py` (2 cores; localhost DDS, Fast DDS;
load average at start {res['load_avg_start']:.2f}, other work was running on the machine).

| figure | value |
| --- | --- |
| recorder sustained rate (recorded / its active wall time, publisher flat out) | {tp['recorder_msgs_per_s']:.0f} msgs/s ({tp['recorded']} msgs; the publisher process sent {tp['publisher_msgs_per_s']:.0f} msgs/s, both share the 2 cores) |
| recorder CPU per message | {tp['recorder_cpu_us_per_msg']:.1f} µs (capacity ≈ {tp['recorder_capacity_msgs_per_cpu_s']:.0f} msgs per CPU-s) |
| messages lost, publisher flat out (publisher sequence numbers) | {sum(tp['lost'].values()) if tp['lost'] else 0} of {tp['published']} (wait set: {tp['wait_path']}) |
{starved_row}| lockstep run recorded vs published | {ls.get('recorded', '—')} msgs recorded, {sum((ls.get('lost') or {}).values())} lost ({ls.get('steps', '—')} steps in {ls['run_wall_s']:.2f} s) |
| recorder CPU share, lockstep run ({ls['source']}) | {ls['recorder_cpu_share_of_one_core'] * 100:.1f} % of one core over the run's {ls['run_wall_s']:.2f} s; {ls['recorder_share_of_run_cpu'] * 100:.1f} % of all CPU of the run's processes (incl. start-up) |
| file size per simulated second (default run, all topics) | {fl['bytes_per_sim_s'] / 1e6:.2f} MB/s ({fl['size_bytes']} B for {fl['sim_s'] * 1e3:.1f} ms, {fl['bytes_per_msg']:.1f} B/msg) |
| `absorber analyze RUN.mcap --json` (new process, best of 5) | {an['cli_json_s']:.3f} s (target ≤ {an['target_s']:.0f} s; bare python start {an['python_startup_s']:.3f} s) |
| reconstruct + summary in-process | {an['in_process_reconstruct_s'] * 1e3:.1f} ms |
| `absorber analyze RUN.mcap --out DIR` (5 PNG + HTML, best of 3) | {an['cli_with_figures_s']:.3f} s |
"""
    write_results("recording", res, md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
