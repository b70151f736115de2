"""The live view without ROS: the address rule, what the server advertises and forwards, what it refuses,
misbehaving clients, and `absorber replay RUN.mcap --live` end to end with a real Foxglove-protocol client."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import scenario
from test_live_client import FoxgloveClient
from test_recording_support import write_sim_recording

from absorber_ros.live import (
    DEFAULT_ADDRESS,
    LiveAddress,
    LiveError,
    LiveServer,
    LiveSink,
    Tee,
    check_bindable,
    parse_address,
)
from absorber_ros.recording import definition, open_recording
from absorber_ros.topics import TOPICS

ROOT = Path(__file__).resolve().parent.parent
P1 = "/absorber/sensors/p1"
URL = re.compile(r"live view at (ws://\S+?):? ")


def test_default_address_is_loopback_only():
    a = parse_address(DEFAULT_ADDRESS)
    assert a == LiveAddress("127.0.0.1", 8765) and ipaddr_is_loopback(a.host)
    assert parse_address("0") == LiveAddress("127.0.0.1", 0)
    assert parse_address("localhost:9000").host in ("127.0.0.1", "::1")
    assert parse_address("[::1]:18700").url == "ws://[::1]:18700"


def ipaddr_is_loopback(host: str) -> bool:
    import ipaddress

    return ipaddress.ip_address(host).is_loopback


@pytest.mark.parametrize("text, says", [
    ("nonsense", "HOST:PORT"), ("127.0.0.1:", "port must be a number in [0, 65535]"),
    ("127.0.0.1:70000", "[0, 65535]"), ("127.0.0.1:-1", "[0, 65535]"), ("::1:8765", "HOST:PORT"),
    ("[::1]8765", "[IPv6]:PORT"), ("no-such-host.invalid:18700", "does not resolve"),
])
def test_bad_address_is_refused_naming_the_flag(text, says):
    with pytest.raises(LiveError) as e:
        parse_address(text)
    assert "`--live`" in str(e.value) and says in str(e.value)


def test_privileged_port_is_refused_unless_allowed():
    with pytest.raises(LiveError) as e:
        parse_address("127.0.0.1:80")
    assert "privileged" in str(e.value) and "--live-allow-privileged" in str(e.value)
    assert parse_address("127.0.0.1:80", allow_privileged=True).port == 80


def test_port_in_use_and_foreign_address_are_refused():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(LiveError, match=r"`--live` 127\.0\.0\.1:\d+: cannot listen there: the port is in use"):
            check_bindable(LiveAddress("127.0.0.1", port))
    with pytest.raises(LiveError, match="not one of this machine's"):
        check_bindable(LiveAddress("192.0.2.1", 18701))  # TEST-NET-1: never local
    free = check_bindable(LiveAddress("127.0.0.1", 0))
    assert free.port > 0


@pytest.fixture
def server():
    srv = LiveServer(check_bindable(parse_address("127.0.0.1:0")), [(t.name, t.type) for t in TOPICS])
    yield srv
    srv.close()


def test_server_advertises_every_contract_topic_as_ros2_cdr(server):
    c = FoxgloveClient(server.addr.url)
    try:
        assert c.info["capabilities"] == ["time"]  # no clientPublish, parameters, services
        assert set(c.channels) == {t.name for t in TOPICS}
        for t in TOPICS:
            ch = c.channels[t.name]
            assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("cdr", "ros2msg", t.type)
            assert ch["schema"] == definition(t.type).text  # what the MCAP recording stores
    finally:
        c.close()


def test_server_refuses_client_writes(server):
    c = FoxgloveClient(server.addr.url)
    try:
        c.send({"op": "advertise", "channels": [{"id": 1, "topic": "/absorber/valve/command", "encoding": "cdr",
                                                 "schemaName": "trajectory_msgs/msg/JointTrajectory"}]})
        c.send(b"\x01\x01\x00\x00\x00" + b"\x00\x01\x00\x00")  # client message data on that channel
        c.send({"op": "getParameters", "parameterNames": []})
        c.send({"op": "setParameters", "parameters": [{"name": "x", "value": 1}]})
        c.wait_for(lambda: len(c.statuses) >= 3, 5.0, "refusals")
        text = " ".join(s["message"] for s in c.statuses)
        assert "does not support clientPublish" in text and "does not support parameters" in text
        assert all(s["level"] == 2 for s in c.statuses)  # errors
    finally:
        c.close()


def test_garbage_and_flooding_clients_are_dropped_and_the_others_served(server, capfd):
    good = FoxgloveClient(server.addr.url)
    good.subscribe([P1])
    server.wait_for_subscriber(5.0)
    bad = FoxgloveClient(server.addr.url)
    bad.send("{not json")
    flood = FoxgloveClient(server.addr.url)
    cid = flood.channels[P1]["id"]
    try:
        for i in range(2000):
            flood.send({"op": "subscribe", "subscriptions": [{"id": i, "channelId": cid}]})
            flood.send({"op": "unsubscribe", "subscriptionIds": [i]})
    except Exception:  # noqa: BLE001 - the server may cut it off mid-flood: that is the point
        pass
    assert bad.closed.wait(10.0) and flood.closed.wait(10.0)
    for i in range(100):
        server.log(P1, bytes([0, 1, 0, 0, i]), i)
    good.wait_for(lambda: good.count(P1) == 100, 10.0, "the good client's messages")
    assert good.payloads(P1) == [bytes([0, 1, 0, 0, i]) for i in range(100)] and not good.closed.is_set()
    dropped = server.report()["dropped_clients"]
    assert len(dropped) == 2 and {"invalid message" in w or "flooded" in w for w in dropped.values()} == {True}
    err = capfd.readouterr().err
    assert err.count("live: dropped client") == 2
    good.close()


def test_tee_records_everything_and_serves_it_and_a_failing_live_half_costs_only_the_view(server, capsys):
    """The recorder's tee (`absorber run --live`): every message into the file and to the client; the live half
    failing mid-run (here: its server closed under it) stops the view, said once, and the file still gets all."""

    class File:
        def __init__(self) -> None:
            self.got: list[tuple[str, bytes, int, int | None]] = []

        def add_topic(self, name, msgtype, qos) -> None:  # type: ignore[no-untyped-def]
            pass

        def write(self, name, data, log_time, sequence=None) -> None:  # type: ignore[no-untyped-def]
            self.got.append((name, data, log_time, sequence))

        def flush_if_due(self) -> None:
            pass

    file = File()
    tee = Tee(file, LiveSink(server, "/clock"), flush_s=3600.0)
    for t in TOPICS:
        tee.add_topic(t.name, t.type, t.qos)
    c = FoxgloveClient(server.addr.url)
    try:
        c.subscribe([P1])
        server.wait_for_subscriber(5.0)
        for i in range(5):
            tee.write(P1, b"\x00\x01\x00\x00" + bytes([i]), 1000 + i, sequence=i + 1)
        assert len(file.got) == 5 and c.count(P1) == 0  # the file at once, the view in batches
        tee.flush_if_due()
        time.sleep(0.2)
        assert c.count(P1) == 0  # not due yet
        tee.flush_live()
        c.wait_for(lambda: c.count(P1) == 5, 10.0, "5 messages")
        assert c.payloads(P1) == [b"\x00\x01\x00\x00" + bytes([i]) for i in range(5)]
        server.channels[P1] = None  # the live half breaks (a log() that raises)
        for i in range(5, 8):
            tee.write(P1, b"\x00\x01\x00\x00" + bytes([i]), 1000 + i, sequence=i + 1)
            tee.flush_live()
    finally:
        c.close()
    assert [g[3] for g in file.got] == list(range(1, 9))  # nothing lost from the file
    assert tee.live is None and tee.live_error and "AttributeError" in tee.live_error
    out = capsys.readouterr()
    assert (out.out + out.err).count("the live view stopped") == 1


def test_drain_waits_for_a_slow_client_then_stop(server):
    """`drain` returns once the client's socket took everything: 18 MB, more than the socket buffers hold, are all
    in the client's hands right after it (what the SDK's `stop()` would otherwise have dropped)."""
    c = FoxgloveClient(server.addr.url)
    c.subscribe([P1])
    server.wait_for_subscriber(5.0)
    blob = b"\x00\x01\x00\x00" + b"x" * 60000
    for i in range(300):  # 18 MB: more than the socket buffers hold
        server.log(P1, blob, i)
    assert server.drain(60.0)
    server.close()  # what was not sent by now is lost
    c.wait_for(lambda: c.count(P1) == 300, 10.0, "every message")
    assert c.payloads(P1) == [blob] * 300
    c.close()


# ---------------------------------------------------------------------------------------------- replay --live
@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("live") / "run.mcap"
    write_sim_recording(path, scenario(), "assumed_kinematics")
    return path


def _cli(*argv: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.Popen([sys.executable, "-m", "absorber_ros", *argv], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def read_url(proc: subprocess.Popen, timeout: float = 120.0) -> tuple[str, list[str]]:
    """The live view's URL from the command's stderr (printed before anything is sent) and the lines so far."""
    lines: list[str] = []
    t_end = time.monotonic() + timeout
    assert proc.stderr is not None
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = URL.search(line)
        if m:
            return m.group(1), lines
    proc.kill()
    raise AssertionError("no live view URL on stderr:\n" + "".join(lines))


def test_replay_live_sends_every_message_byte_identical_in_order(recording):
    rec = open_recording(recording)
    p = _cli("replay", str(recording), "--live", "127.0.0.1:0", "--rate", "0", "--live-wait", "60")
    try:
        url, _ = read_url(p)
        c = FoxgloveClient(url)
        assert c.channels[P1]["schema"] == rec.topics[P1].schema_text
        c.subscribe()
        out, err = p.communicate(timeout=120)
    finally:
        p.kill()
    assert p.returncode == 0, err
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["waited_for_client"] and doc["drained"] and not doc["dropped_clients"]
    c.wait_for(lambda: all(c.count(t) == len(m) for t, m in rec.messages.items()), 20.0, "every message")
    assert c.payloads(P1) == [m.data for m in rec.messages[P1]]  # the p1 samples, byte-identical, in order
    for t, msgs in rec.messages.items():
        assert [(m.log_time, m.data) for m in msgs] == c.messages[t], t
    clock = [m.log_time for m in rec.messages["/clock"]]
    assert c.times == clock  # the time broadcast follows /clock
    c.close()


@pytest.mark.timing
def test_replay_live_paces_at_the_rate(recording):
    rec = open_recording(recording)
    span = (max(m.log_time for m in rec.messages[P1]) - min(m.log_time for m in rec.messages[P1])) * 1e-9
    rate = span / 1.5  # the recording in 1.5 s of wall time
    p = _cli("replay", str(recording), "--live", "127.0.0.1:0", "--rate", repr(rate), "--topics", "sensors/p1",
             "--live-wait", "60")
    try:
        url, _ = read_url(p)
        c = FoxgloveClient(url)
        c.subscribe()
        c.wait_for(lambda: c.count(P1) >= 1, 30.0, "the first message")
        t0 = time.monotonic()
        c.wait_for(lambda: c.count(P1) == len(rec.messages[P1]), 30.0, "every message")
        took = time.monotonic() - t0
        out, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 0, err
    assert 1.2 < took < 6.0, took  # 1.5 s of pacing (a loaded machine may stretch it, never shorten it)
    c.close()


@pytest.mark.parametrize("address, says", [
    ("127.0.0.1:99999", "[0, 65535]"), ("127.0.0.1:443", "--live-allow-privileged"),
    ("203.0.113.7:18702", "not one of this machine's"), ("bad", "HOST:PORT"),
])
def test_replay_live_refuses_a_bad_address_before_serving(recording, address, says):
    p = _cli("replay", str(recording), "--live", address, "--live-wait", "1")
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "`--live`" in err and says in err, err
    assert "Traceback" not in err and "live view at" not in err and out == ""


def test_replay_live_refuses_a_port_in_use(recording):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        p = _cli("replay", str(recording), "--live", f"127.0.0.1:{s.getsockname()[1]}", "--live-wait", "1")
        out, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "`--live`" in err and "in use" in err and "Traceback" not in err, err


def test_replay_live_refuses_a_bad_wait_and_a_bad_file(tmp_path, recording):
    p = _cli("replay", str(recording), "--live", "127.0.0.1:0", "--live-wait", "nan")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "`--live-wait`" in err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap at all")
    p = _cli("replay", str(junk), "--live", "127.0.0.1:0", "--live-wait", "1")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "live view at" not in err and "Traceback" not in err, err


def test_replay_live_without_a_client_waits_then_plays(recording):
    p = _cli("replay", str(recording), "--live", "127.0.0.1:0", "--live-wait", "0.5", "--rate", "0")
    out, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    doc = json.loads(out.strip().splitlines()[-1])
    assert not doc["waited_for_client"] and "no client subscribed within --live-wait 0.5 s" in err
    assert doc["sent"][P1] == len(open_recording(recording).messages[P1])


def test_live_without_the_sdk_is_refused_naming_the_extra(recording, tmp_path):
    """Without foxglove-sdk (the [live] extra) `--live` is refused before anything starts, saying how to get it."""
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(
        "import sys\nclass B:\n    def find_spec(self, n, p=None, t=None):\n"
        "        if n.split('.')[0] == 'foxglove': raise ImportError('blocked: ' + n)\n"
        "sys.meta_path.insert(0, B())\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(block), str(ROOT)]), MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "replay", str(recording), "--live", "127.0.0.1:0"],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "absorber_ros[live]" in r.stderr and "Traceback" not in r.stderr, r.stderr
