"""The recorder process's faults (issue 9): launcher SIGKILLed, an output file that belongs to another run,
bad options, and a second rig on the same domain (`--namespace`)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_recording_ros import ROOT, publish, ros_env, start_recorder, stop

from absorber_ros.recording import open_recording
from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros
PY = sys.executable

LAUNCHER = """
import os, subprocess, sys, time
env = dict(os.environ, ABSORBER_PARENT_PID=str(os.getpid()))
out, ready = sys.argv[1], sys.argv[2]
c = subprocess.Popen([sys.executable, "-m", "absorber_ros.ros.recorder", "--out", out, "--ready-file", ready],
                     env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(c.pid, flush=True)
time.sleep(120)
"""


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")  # exited; only its new parent has not reaped it yet


def test_recorder_finishes_its_file_when_the_launcher_is_sigkilled(tmp_path):
    domain = next_domain_id()
    out, ready = tmp_path / "run.mcap", tmp_path / "ready"
    launcher = subprocess.Popen([PY, "-c", LAUNCHER, str(out), str(ready)], cwd=ROOT, env=ros_env(domain),
                                stdout=subprocess.PIPE, text=True)
    rec_pid = int(launcher.stdout.readline())
    try:
        t_end = time.monotonic() + 30
        while not ready.exists():
            assert time.monotonic() < t_end and not _gone(rec_pid), "recorder did not become ready"
            time.sleep(0.05)
        pub = publish(domain)
        launcher.send_signal(signal.SIGKILL)
        launcher.wait(5)
        t_kill = time.monotonic()
        while not _gone(rec_pid) and time.monotonic() - t_kill < 5.0:
            time.sleep(0.05)
        assert _gone(rec_pid), "the orphaned recorder kept running 5 s after the launcher's SIGKILL"
    finally:
        if not _gone(rec_pid):
            os.kill(rec_pid, signal.SIGKILL)
    rec = open_recording(out)
    assert rec.complete  # finished: summary, statistics, absorber_result
    assert rec.counts() == pub["published_counts"]
    assert rec.result_metadata()["recorder"]["stopped_by"] == "the launcher died"


def test_existing_output_is_refused_untouched_and_replaced_with_overwrite(tmp_path):
    domain = next_domain_id()
    old = tmp_path / "run.mcap"
    old.write_bytes(b"an earlier run's recording")
    r = subprocess.run([PY, "-m", "absorber_ros.ros.recorder", "--out", str(old)], cwd=ROOT, env=ros_env(domain),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "`--out`" in r.stderr and "exists" in r.stderr and "--overwrite" in r.stderr
    assert old.read_bytes() == b"an earlier run's recording"
    # the CLI's own recorder refuses the same way
    r = subprocess.run([PY, "-m", "absorber_ros", "record", "--out", str(old)], cwd=ROOT, env=ros_env(domain),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--overwrite" in r.stderr and "Traceback" not in r.stderr
    assert old.read_bytes() == b"an earlier run's recording"
    # --overwrite replaces it as a whole: a valid recording of the new run only
    p, out = start_recorder(tmp_path, domain, "--overwrite")
    assert out == old
    pub = publish(domain)
    _, err = stop(p, signal.SIGINT)
    assert p.returncode == 0, err
    rec = open_recording(old)
    assert rec.complete and rec.counts() == pub["published_counts"]


@pytest.mark.parametrize(("args", "names"), [
    (["--namespace", "2rig"], ["`--namespace`", "2rig"]),
    (["--namespace", "a b"], ["`--namespace`"]),
    (["--topics", "nope"], ["`--topics`", "nope", "/absorber/truth"]),
    (["--topics", "/rig2/truth"], ["`--topics`"]),
    (["--idle-exit", "nan"], ["`--idle-exit`", "nan"]),
    (["--max-duration", "-1"], ["`--max-duration`"]),
    (["--chunk-size", "10"], ["`--chunk-size`", "1024"]),
    (["--out-is-a-folder"], ["`--out`", "folder"]),
])
def test_bad_options_exit_2_naming_the_option_and_write_nothing(tmp_path, args, names):
    out = tmp_path / "new" / "run.mcap"
    if args == ["--out-is-a-folder"]:
        out, args = tmp_path, []
    r = subprocess.run([PY, "-m", "absorber_ros.ros.recorder", "--out", str(out), *args], cwd=ROOT,
                       env=ros_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    for n in names:
        assert n in r.stderr
    assert not (tmp_path / "new").exists()


def test_unwritable_folder_exits_2(tmp_path):
    if os.geteuid() == 0:
        out = Path("/proc/absorber_recorder_test/run.mcap")  # root writes anywhere but /proc
    else:
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        out = ro / "run.mcap"
    r = subprocess.run([PY, "-m", "absorber_ros.ros.recorder", "--out", str(out)], cwd=ROOT,
                       env=ros_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "`--out`" in r.stderr and "cannot be written" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_namespace_records_that_rig_only(tmp_path):
    """Two rigs on one domain: `--namespace rig2` records /rig2/... (its clock included), nothing of /absorber."""
    import rclpy
    from rclpy.context import Context
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from absorber_ros.ros.convert import qos
    from absorber_ros.topics import DATA_QOS

    domain = next_domain_id()
    p, out = start_recorder(tmp_path, domain, "--namespace", "rig2")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("two_rigs", context=ctx)
        pubs = {name: node.create_publisher(typ, name, qos(DATA_QOS)) for name, typ in (
            ("/rig2/truth", JointState), ("/rig2/clock", Clock), ("/absorber/truth", JointState),
            ("/clock", Clock))}
        t_end = time.monotonic() + 20
        while (pubs["/rig2/truth"].get_subscription_count() < 1 or pubs["/rig2/clock"].get_subscription_count() < 1
               ) and time.monotonic() < t_end:
            time.sleep(0.05)
        for k in range(50):
            for name, pub in pubs.items():
                msg = pub.msg_type()
                (msg.clock if name.endswith("clock") else msg.header.stamp).nanosec = k * 100_000
                pub.publish(msg)
        for pub in pubs.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5))
        assert pubs["/absorber/truth"].get_subscription_count() == 0  # the recorder never subscribed to rig 1
    finally:
        rclpy.try_shutdown(context=ctx)
    stdout, err = stop(p, signal.SIGINT)
    assert p.returncode == 0, err
    counts = {t: n for t, n in open_recording(out).counts().items() if n}
    assert counts == {"/rig2/truth": 50, "/rig2/clock": 50}
    assert all(t.startswith("/rig2/") for t in json.loads(stdout.strip().splitlines()[-1])["recorded_counts"])
