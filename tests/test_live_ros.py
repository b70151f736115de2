"""The live view with real ROS 2 processes: `absorber run --live` (realtime and lockstep), `ros2 run absorber_ros
live_view` and `ros2 launch ... live:=true`, each watched by a real Foxglove-protocol client (`websockets`)."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import assert_equals_in_process, scenario
from test_live_client import FoxgloveClient
from test_recording_support import write_sim_recording

from absorber_ros.recording import open_recording
from absorber_ros.ros.graph import next_domain_id

ROOT = Path(__file__).resolve().parent.parent
P1 = "/absorber/sensors/p1"
URL = re.compile(r"(?:live view at|serving \d+ topics of \S+ at) (ws://[^\s:]+:\d+)")
TIMING_KEYS = {"controller_step_us", "version"}
MACHINE_COUNTERS = {"late_commands", "foreign_messages"}
"""What the machine did rather than the physics: a command answering an old sample twice, messages of another
run on the domain. On this loaded 2-core machine one late command appeared in lockstep runs with and without
--live alike (benchmarks/results/live.md), so the live test compares the physics and fault counts, not these."""
pytestmark = pytest.mark.ros


def _env(domain: int) -> dict[str, str]:
    # this Python's bin first: `ros2 run` starts lib/absorber_ros/* through `#!/usr/bin/env python3`
    path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PATH=path,
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]), MPLBACKEND="Agg")


class Lines:
    """A process's output read on a thread: every line kept, the live URL found in it."""

    def __init__(self, stream) -> None:  # type: ignore[no-untyped-def]
        self.lines: list[str] = []
        self.url: str | None = None
        self._t = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._t.start()

    def _read(self, stream) -> None:  # type: ignore[no-untyped-def]
        for line in stream:
            self.lines.append(line)
            m = URL.search(line)
            if m and self.url is None:
                self.url = m.group(1)

    def wait_url(self, proc: subprocess.Popen, timeout: float = 120.0) -> str:
        t_end = time.monotonic() + timeout
        while self.url is None:
            if proc.poll() is not None or time.monotonic() > t_end:
                proc.kill()
                raise AssertionError("no live URL:\n" + self.text)
            time.sleep(0.02)
        return self.url

    @property
    def text(self) -> str:
        self._t.join(0.5)
        return "".join(self.lines)


def _run(domain: int, out: Path, *argv: str) -> tuple[subprocess.Popen, Lines]:
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--json", *argv],
                         cwd=ROOT, env=_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, Lines(p.stderr)


def _finish(p: subprocess.Popen, err: Lines, out: Path, timeout: float = 300.0) -> dict:
    """Wait for `absorber run`; its --json summary (exit 0 asserted, the logs shown otherwise)."""
    assert p.stdout is not None
    stdout = p.stdout.read()  # not communicate(): stderr is `err`'s to read
    p.wait(timeout)
    logs = "\n".join(f.read_text() for f in sorted(out.glob("*.log"))) if out.exists() else ""
    assert p.returncode == 0, err.text + logs
    return json.loads(stdout)


def _served(out: Path) -> dict:
    """What the recorder's live half served (`recording.json` ``live``)."""
    return json.loads((out / "recording.json").read_text())["live"]


RTF = "0.005"
"""Slow motion for the realtime test: 20 ms of wall time per 0.1 ms step (the impact in ~8 s). Whether serving
live costs deadlines is measured by benchmarks/bench_live.py (runs with and without, interleaved): on this
shared 2-core machine (load average ~9) two identical realtime runs here missed 6 and 28 steps, so a single
pair in a test cannot tell."""


@pytest.mark.timing
def test_realtime_run_live_client_gets_every_sample_byte_identical(tmp_path):
    """A slowed realtime run watched from its start: the client subscribed to every channel receives exactly
    the messages the recorder wrote, the p1 samples byte for byte, and the time."""
    out = tmp_path / "run"
    p, err = _run(next_domain_id(), out, "--timing", "realtime", "--real-time-factor", RTF,
                  "--live", "127.0.0.1:0", "--live-wait", "45")
    try:
        url = err.wait_url(p)
        assert url.startswith("ws://127.0.0.1:")
        c = FoxgloveClient(url)
        c.subscribe()
        summary = _finish(p, err, out)
    finally:
        p.kill()
    rec = open_recording(out / "run.mcap")
    c.wait_for(lambda: all(c.count(t) >= len(m) for t, m in rec.messages.items()), 30.0, "every message")
    assert c.payloads(P1) == [m.data for m in rec.messages[P1]] and len(rec.messages[P1]) > 100
    for t, msgs in rec.messages.items():
        if t != "/diagnostics":  # two publishers: the order across them may differ between two subscribers
            assert c.messages[t] == [(m.log_time, m.data) for m in msgs], t
        else:
            assert sorted(c.messages[t]) == sorted((m.log_time, m.data) for m in msgs)
    assert c.times == sorted(set(m.log_time for m in rec.messages["/clock"]))
    assert summary["timing"] == "realtime"
    live = _served(out)  # the recorder served it: one set of subscriptions for the file and the view
    assert live["drained"] and not live["dropped_clients"] and live["sent"][P1] == len(rec.messages[P1])
    assert live["error"] is None and not (out / "live_view.log").exists()
    assert "live view served" in err.text
    c.close()


def test_lockstep_run_with_late_leaving_idle_and_garbage_clients_equals_in_process(tmp_path):
    """Clients that subscribe to nothing, leave mid-run, connect late or send garbage change nothing."""
    out = tmp_path / "run"
    # --command-timeout: a realistic wait on a loaded machine (2 s was exceeded once here, with and without --live)
    p, err = _run(next_domain_id(), out, "--live", "127.0.0.1:0", "--live-wait", "45", "--command-timeout", "30")
    clients = []
    try:
        url = err.wait_url(p)
        idle = FoxgloveClient(url)  # subscribes to nothing
        leaver = FoxgloveClient(url)
        clients += [idle, leaver]
        leaver.subscribe()  # starts the run (--live-wait)
        leaver.wait_for(lambda: leaver.count(P1) >= 5, 120.0, "5 samples")
        late = FoxgloveClient(url)  # connects once the run is under way
        clients.append(late)
        late.subscribe([P1])
        leaver.wait_for(lambda: leaver.count(P1) >= 20, 120.0, "20 samples")
        leaver.close()  # gone mid-run
        bad = FoxgloveClient(url)
        bad.send(b"\xff garbage")
        summary = _finish(p, err, out)
    finally:
        p.kill()
    assert_equals_in_process(summary, "default", "assumed_kinematics", TIMING_KEYS | MACHINE_COUNTERS, err.text)
    assert summary["missed_deadlines"] == 0
    rec = open_recording(out / "run.mcap")
    n = len(rec.messages[P1])
    assert 20 <= leaver.count(P1) < n and idle.count(P1) == 0  # the leaver left before the end
    got = late.payloads(P1)
    assert got and got == [m.data for m in rec.messages[P1]][n - len(got):]  # a late client: the rest, in order
    live = _served(out)
    assert len(live["dropped_clients"]) == 1 and "invalid message" in next(iter(live["dropped_clients"].values()))
    for c in clients:
        c.close()


@pytest.mark.parametrize("address, says", [
    ("127.0.0.1:80", "--live-allow-privileged"), ("198.51.100.9:18703", "not one of this machine's"),
    ("localhost:x", "[0, 65535]"),
])
def test_run_refuses_a_bad_live_address_before_it_starts(tmp_path, address, says):
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--live", address],
                       cwd=ROOT, env=_env(next_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "`--live`" in r.stderr and says in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not out.exists() and not list(tmp_path.glob("run.partial*"))


def test_run_refuses_a_live_port_in_use_and_a_bad_wait(tmp_path):
    import socket

    out = tmp_path / "run"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--live",
                            f"127.0.0.1:{s.getsockname()[1]}"], cwd=ROOT, env=_env(next_domain_id()),
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "`--live`" in r.stderr and "in use" in r.stderr and not out.exists(), r.stderr
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "run", "--out", str(out), "--live", "127.0.0.1:0",
                        "--live-wait", "51"], cwd=ROOT, env=_env(next_domain_id()), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "`--live-wait`" in r.stderr and "[0, 50]" in r.stderr and not out.exists()


def _ros2() -> str:
    exe = Path(sys.executable).parent / "ros2"
    if not exe.exists():
        pytest.skip("no ros2 CLI next to this Python (sh ../shared/ros2-tools/install.sh .venv/bin/python)")
    return str(exe)


def test_ros2_run_live_view_serves_a_ros_replay(tmp_path):
    """`ros2 run absorber_ros live_view` (the installed executable) forwards what `absorber replay` publishes
    onto ROS, byte for byte, and stops cleanly at SIGINT with its report."""
    mcap = tmp_path / "run.mcap"
    write_sim_recording(mcap, scenario(), "assumed_kinematics")
    rec = open_recording(mcap)
    dom = next_domain_id()
    lv = subprocess.Popen([_ros2(), "run", "absorber_ros", "live_view", "--address", "127.0.0.1:0",
                           "--wait-client", "60", "--ready-file", str(tmp_path / "ready")], env=_env(dom),
                          cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          start_new_session=True)
    err = Lines(lv.stderr)
    try:
        c = FoxgloveClient(err.wait_url(lv))
        c.subscribe()
        t_end = time.monotonic() + 60
        while not (tmp_path / "ready").exists():  # the ROS subscriptions exist once a client subscribed
            assert time.monotonic() < t_end and lv.poll() is None, err.text
            time.sleep(0.05)
        assert (tmp_path / "ready").read_text() == c.ws.request.headers["Host"].join(("ws://", ""))
        # --delay: both sides discover each other before the first message (volatile QoS keeps no history)
        r = subprocess.run([sys.executable, "-m", "absorber_ros", "replay", str(mcap), "--rate", "0",
                            "--wait-subscribers", "60", "--delay", "2"], cwd=ROOT, env=_env(dom),
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        c.wait_for(lambda: c.count(P1) >= len(rec.messages[P1]), 60.0,
                   f"every p1 sample ({len(rec.messages[P1])}; got {c.count(P1)}; replay: {r.stdout[-600:]})")
        os.killpg(lv.pid, signal.SIGINT)  # Ctrl-C in a terminal: `ros2 run` and the node both get it
        assert lv.stdout is not None
        stdout = lv.stdout.read()
        lv.wait(60)
    finally:
        try:  # the node under `ros2 run` too, whatever happened
            os.killpg(lv.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    assert lv.returncode == 0, err.text
    assert c.payloads(P1) == [m.data for m in rec.messages[P1]]
    doc = json.loads(stdout.strip().splitlines()[-1])
    assert doc["sent"][P1] == len(rec.messages[P1]) and doc["stopped_by"] == "SIGINT"
    c.close()


def test_ros2_run_live_view_refuses_a_bad_address():
    r = subprocess.run([_ros2(), "run", "absorber_ros", "live_view", "--address", "127.0.0.1:22"],
                       env=_env(next_domain_id()), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "`--address`" in r.stderr and "--allow-privileged" in r.stderr, r.stderr


def test_launch_live_true_serves_the_run(tmp_path):
    """`ros2 launch absorber_ros absorber.launch.py live:=true live_address:=...`: the live view node is up
    beside the rig; a client that connects during the run receives the recorded samples, byte for byte."""
    out = tmp_path / "launch_run"
    p = subprocess.Popen([_ros2(), "launch", "absorber_ros", "absorber.launch.py", "live:=true",
                          "live_address:=127.0.0.1:0", "wait_for_subscribers:=1", f"out_dir:={out}"],
                         env=_env(next_domain_id()), cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    lines = Lines(p.stdout)
    try:
        c = FoxgloveClient(lines.wait_url(p))
        c.subscribe()
        p.wait(timeout=300)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            p.wait(30)
    rec = open_recording(out / "run.mcap")
    want = [m.data for m in rec.messages[P1]]
    got = c.payloads(P1)
    assert got and got == want[len(want) - len(got):], lines.text[-3000:]
    c.close()


def _pid_of_live_view(port: str) -> int:
    """The pid of the live view process serving `port` (its command line names the address)."""
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                argv = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"absorber_ros.ros.live" in argv and any(a.endswith(f":{port}".encode()) for a in argv):
                return int(d.name)
    raise AssertionError(f"no live view process on port {port}")


def test_killed_live_view_is_reported_and_the_run_goes_on(tmp_path):
    """Fault: the live view process (`--no-record --live`: the live_view node alone) dies mid-run (SIGKILL). A
    viewer is not part of the experiment: the run completes (exit 0) and says the view stopped."""
    out = tmp_path / "run"
    p, err = _run(next_domain_id(), out, "--timing", "realtime", "--real-time-factor", RTF, "--live", "127.0.0.1:0",
                  "--live-wait", "45", "--no-record")
    try:
        url = err.wait_url(p)
        c = FoxgloveClient(url)
        c.subscribe()
        c.wait_for(lambda: c.count(P1) >= 20, 120.0, "20 samples")
        os.kill(_pid_of_live_view(url.rsplit(":", 1)[1]), signal.SIGKILL)
        summary = _finish(p, err, out)
    finally:
        p.kill()
    assert c.closed.wait(10.0)  # the server went with its process
    assert "warning: the live view stopped during the run" in err.text and "Traceback (most recent" not in err.text
    assert summary["complete"] and summary["timing"] == "realtime" and not summary.get("aborted")
    assert summary["steps"] > c.count(P1)
    c.close()


@pytest.mark.parametrize("argv, says", [
    (["--live", "127.0.0.1:80"], "--live-allow-privileged"), (["--live", "nohost.invalid:9"], "--live"),
    (["--live", "127.0.0.1:0", "--live-linger", "-1"], "`--live-linger`"),
    (["--live", "127.0.0.1:0", "--live-wait", "nan"], "`--live-wait`"),
])
def test_recorder_refuses_a_bad_live_option_before_claiming_its_file(tmp_path, argv, says):
    """The recorder's own `--live` (what `absorber run --live` passes it): refused, exit 2, the flag named, no file."""
    out = tmp_path / "r.mcap"
    r = subprocess.run([sys.executable, "-m", "absorber_ros.ros.recorder", "--out", str(out), *argv], cwd=ROOT,
                       env=_env(next_domain_id()), capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and says in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()
