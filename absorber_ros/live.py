"""The live view (no rclpy): a Foxglove WebSocket server serving the rig's topics as ROS 2 ``cdr``/``ros2msg``.

`LiveServer` is foxglove-sdk's server (the optional ``[live]`` extra) with one channel per topic, named as on
ROS, ``encoding: cdr`` and the ``ros2msg`` schema the recording stores (`recording.definitions`), so that
Foxglove's ROS 2 panels decode it as they decode a ROS bridge. It forwards the CDR bytes it is given (no
re-encoding) and broadcasts the simulated time from ``/clock``. Only the ``time`` capability is advertised:
the server accepts no client publishing, parameter or service calls (the SDK refuses them with a status).

What is ours on top of the SDK is policy:
- the address rule (`parse_address`): loopback by default; a port below 1024 is refused unless the caller
  allows it (as root such a port binds, so "privileged" is our rule, not the kernel's); a port in use or an
  address that is not this machine's is refused before anything starts (`check_bindable`);
- `ClientGuard`: a client that sends garbage or floods subscribe/unsubscribe is dropped (its TCP connection
  shut down: the SDK has no call for it) and logged, and the run goes on;
- `LiveServer.drain`: the SDK's ``stop()`` discards what is still queued, so the server stays up until the
  clients' sockets have taken everything (bounded);
- `replay`: a recording's messages in order at `rate` times the recorded sim speed (``absorber replay --live``).
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import os
import queue
import re
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from .errors import AbsorberError
from .recording.definitions import definition
from .recording.writer import stamp_ns
from .topics import NS

DEFAULT_ADDRESS = "127.0.0.1:8765"
"""Foxglove's default connection string, on loopback only: another address is the user's explicit choice."""
PRIVILEGED_BELOW = 1024
"""Ports below this are refused unless allowed (`parse_address`): a root run would otherwise take them."""
BACKLOG = 1 << 20
"""Messages the SDK may queue per client before it drops the oldest: > 10 s of every topic at 10 kHz, so a
client that keeps up on average receives every message (the SDK's default of 1024 drops bursts)."""
FLOOD_WINDOW_S = 1.0
FLOOD_LIMIT = 500
"""More subscribe/unsubscribe operations than this from one client within `FLOOD_WINDOW_S` is a flood (a
Foxglove layout subscribes once per panel topic: tens)."""
QUIET_S = 0.3
"""`drain`: the clients' send queues must stay empty this long before the server stops."""
RUN_INFO_EVERY = 100
"""`LiveServer.time`: the run-info message goes out on the first and every this many-th clock tick, so that a
Plot panel draws the feasible optimum as a line and a panel opened late still gets the run's parameters."""
RUN_INFO_SCHEMA = {
    "type": "object", "title": "absorber_ros live run info",
    "properties": {
        "scenario_name": {"type": "string"}, "controller": {"type": "string"}, "timing": {"type": "string"},
        "real_time_factor": {"type": "number"},
        "feasible_optimum_deceleration": {"type": "number", "description": "plateau deceleration, m/s^2 (>0)"},
        "feasible_optimum_acceleration": {"type": "number", "description": "the same as an acceleration, m/s^2 "
                                          "(<0, the sign of accel.linear.x and a_opt)"},
        "parameters": {"type": "object", "description": "the run's metadata (scenario, controller settings, ...)"},
    },
}
"""The JSON schema of the live server's own channel `run_info_topic` (msgs_doc/live.md)."""
SUBSCRIBE_SETTLE_S = 0.25
"""`wait_for_subscriber`: after the first subscription, time for the rest of a client's batch."""


class LiveError(AbsorberError, ValueError):
    """A live-view option is unusable or the server cannot start (names the flag); exit 2, nothing written."""


@dataclass(frozen=True)
class LiveAddress:
    """Where the server listens."""

    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def __str__(self) -> str:
        return self.url.removeprefix("ws://")


def parse_address(text: str, flag: str = "--live", allow_privileged: bool = False,
                  privileged_flag: str = "--live-allow-privileged") -> LiveAddress:
    """``HOST:PORT``, ``[IPv6]:PORT`` or a bare ``PORT`` (on 127.0.0.1) as a `LiveAddress`, else a `LiveError`
    naming `flag` and what is allowed. Port 0 picks a free port when the server starts."""
    s = str(text).strip()
    if s.isdigit():
        host, port_s = "127.0.0.1", s
    elif s.startswith("["):
        host, sep, port_s = s[1:].partition("]:")
        if not sep:
            raise LiveError(f"`{flag}` {text!r} is not [IPv6]:PORT (e.g. [::1]:8765)")
    else:
        host, sep, port_s = s.rpartition(":")
        if not sep or not host or ":" in host:
            raise LiveError(f"`{flag}` {text!r} is not HOST:PORT (e.g. {DEFAULT_ADDRESS}; an IPv6 host in brackets)")
    if not port_s.isdigit() or not 0 <= int(port_s) <= 65535:
        raise LiveError(f"`{flag}` {text!r}: the port must be a number in [0, 65535] (0 = pick a free one)")
    port = int(port_s)
    if 0 < port < PRIVILEGED_BELOW and not allow_privileged:
        raise LiveError(f"`{flag}` {text!r}: port {port} is privileged (< {PRIVILEGED_BELOW}); choose a port in "
                        f"[{PRIVILEGED_BELOW}, 65535] or 0, or pass {privileged_flag} to bind it anyway")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (socket.gaierror, UnicodeError) as exc:
        raise LiveError(f"`{flag}` {text!r}: host {host!r} does not resolve ({exc})") from None
    try:  # a name (localhost) becomes its address, so the server and the check bind the same thing
        ipaddress.ip_address(host)
    except ValueError:
        host = str(infos[0][4][0])
    return LiveAddress(host, port)


def check_bindable(addr: LiveAddress, flag: str = "--live") -> LiveAddress:
    """Refuse (`LiveError` naming `flag`) an address this machine cannot listen on: a port in use, an address
    that is not local, a port the user may not bind. Returns `addr` with port 0 replaced by a free port.

    The probe binds with ``SO_REUSEADDR`` as the SDK's (tokio's) listener does, so a port left in TIME_WAIT by
    a previous server is not refused while one with a listener is."""
    family = socket.AF_INET6 if ":" in addr.host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((addr.host, addr.port))
            s.listen(1)
        except OSError as exc:
            why = {errno.EADDRINUSE: "the port is in use (another server? choose another port, or 0 for a free one)",
                   errno.EADDRNOTAVAIL: "the address is not one of this machine's",
                   errno.EACCES: "permission denied for this port"}.get(exc.errno or 0, exc.strerror or str(exc))
            raise LiveError(f"`{flag}` {addr}: cannot listen there: {why}") from None
        return LiveAddress(addr.host, int(s.getsockname()[1]))


def _foxglove() -> Any:
    try:
        import foxglove
    except ImportError as exc:
        raise LiveError(f"`--live` needs foxglove-sdk: pip install 'absorber_ros[live]' ({exc})") from None
    return foxglove


# ---------------------------------------------------------------------------------------------- the client guard
_PATTERNS = (
    ("subscribe", re.compile(r"^Client (\S+) (?:un)?subscribed")),
    ("invalid", re.compile(r"^Invalid message from (\S+?): ")),
    ("connect", re.compile(r"^Registered client (\S+)")),
    ("disconnect", re.compile(r"^Unregistered client (\S+)")),
)


_PRINT = threading.Lock()


def say(text: str, out: Any = None) -> None:
    """One line of the live view's log on `out` (stderr), whole even when the SDK's threads print too."""
    with _PRINT:
        print(text, file=out if out is not None else sys.stderr, flush=True)


class ClientGuard(logging.Handler):
    """Watches the SDK's log (logger ``foxglove``) for what each client does, and drops misbehaving clients.

    The SDK names the client's address in its records (``Invalid message from 127.0.0.1:5000: ...``,
    ``Client 127.0.0.1:5000 subscribed to channel 3 ...``) but has no call to disconnect one, so a dropped
    client's TCP connection is shut down (`shutdown_peer`); the SDK then unregisters it as if it had left.
    Drops happen on a thread of their own, never on the SDK's.
    """

    def __init__(self, port: Callable[[], int], out: Any = None, flood_limit: int = FLOOD_LIMIT) -> None:
        super().__init__(level=logging.DEBUG)
        self.port = port
        self.out = out  # None: sys.stderr at the time of the line
        self.flood_limit = flood_limit
        self.ops: dict[str, deque[float]] = {}
        self.clients: set[str] = set()
        self.dropped: dict[str, str] = {}
        self._todo: queue.Queue[tuple[str, str] | None] = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="live-guard", daemon=True)
        self._worker.start()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            msg = record.getMessage()
        except Exception:  # noqa: BLE001 - a log record we cannot format is not ours to judge
            return
        for kind, rx in _PATTERNS:
            m = rx.match(msg)
            if m:
                self._seen(kind, m.group(1).rstrip(":"), msg)
                break
        if record.levelno >= logging.INFO:
            say(f"live: {msg}", self.out)

    def _seen(self, kind: str, peer: str, msg: str) -> None:
        if kind == "connect":
            self.clients.add(peer)
        elif kind == "disconnect":
            self.clients.discard(peer)
            self.ops.pop(peer, None)
        elif kind == "invalid":
            self.drop(peer, f"it sent an invalid message ({msg.split(': ', 1)[-1]})")
        elif kind == "subscribe":
            now = time.monotonic()
            ops = self.ops.setdefault(peer, deque())
            ops.append(now)
            while ops and now - ops[0] > FLOOD_WINDOW_S:
                ops.popleft()
            if len(ops) > self.flood_limit:
                ops.clear()
                self.drop(peer, f"it flooded subscribe/unsubscribe (> {self.flood_limit} in {FLOOD_WINDOW_S:g} s)")

    def drop(self, peer: str, why: str) -> None:
        if peer not in self.dropped:
            self.dropped[peer] = why
            self._todo.put((peer, why))

    def _work(self) -> None:
        while (item := self._todo.get()) is not None:
            peer, why = item
            n = shutdown_peer(self.port(), peer)
            say(f"live: dropped client {peer}: {why}" + ("" if n else " (its connection was already gone)"), self.out)

    def close(self) -> None:
        self._todo.put(None)
        self._worker.join(timeout=2.0)
        super().close()


def _peer(text: str) -> tuple[str, int] | None:
    host, _, port = text.rpartition(":")
    host = host.strip("[]")
    return (host, int(port)) if port.isdigit() else None


def _own_sockets() -> dict[int, int]:
    """{socket inode: fd} of this process (Linux /proc)."""
    out = {}
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            out[int(link[8:-1])] = int(fd)
    return out


def _tcp_table() -> list[tuple[tuple[str, int], tuple[str, int], int, int, int]]:
    """(local, remote, state, tx_queue bytes, inode) of every TCP socket of the machine (/proc/net/tcp{,6})."""
    rows = []
    for name, v6 in (("/proc/net/tcp", False), ("/proc/net/tcp6", True)):
        try:
            lines = open(name).read().splitlines()[1:]  # noqa: SIM115 - a /proc file, read at once
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) < 10:
                continue
            rows.append((_hexaddr(f[1], v6), _hexaddr(f[2], v6), int(f[3], 16), int(f[4].split(":")[0], 16),
                         int(f[9])))
    return rows


def _hexaddr(text: str, v6: bool) -> tuple[str, int]:
    host, port = text.split(":")
    raw = bytes.fromhex(host)
    if v6:
        raw = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
        ip = ipaddress.IPv6Address(raw)
        return (str(ip.ipv4_mapped) if ip.ipv4_mapped else str(ip)), int(port, 16)
    return str(ipaddress.IPv4Address(raw[::-1])), int(port, 16)


ESTABLISHED = 1


def _client_sockets(port: int) -> list[tuple[tuple[str, int], int, int]]:
    """(remote, tx_queue, fd) of this process's established connections on local `port`."""
    own = _own_sockets()
    return [(remote, txq, own[inode]) for local, remote, state, txq, inode in _tcp_table()
            if local[1] == port and state == ESTABLISHED and inode in own]


def shutdown_peer(port: int, peer: str) -> int:
    """Shut down this process's connections on local `port` to `peer` (``host:port``); how many there were."""
    want = _peer(peer)
    n = 0
    for remote, _, fd in _client_sockets(port):
        if want is None or remote != want:
            continue
        try:
            s = socket.socket(fileno=os.dup(fd))
        except OSError:
            continue
        try:
            s.shutdown(socket.SHUT_RDWR)  # acts on the connection, so the SDK's own descriptor sees EOF
            n += 1
        except OSError:
            pass
        finally:
            s.close()
    return n


# ---------------------------------------------------------------------------------------------- the server
SDK_LOGGERS = ("foxglove", "foxglove.websocket.server", "foxglove.websocket.connected_client",
               "foxglove.websocket.connected_client.poller")
"""The SDK's loggers (its Rust targets) that `ClientGuard` reads. Each gets the handler itself rather than
through propagation: ROS's `launch` package, once imported, creates every new logger with
``propagate = False`` (launch.logging.LaunchLogger)."""


def _sdk_loggers() -> list[logging.Logger]:
    return [logging.getLogger(n) for n in SDK_LOGGERS]


@dataclass
class _Listener:
    """The SDK's ServerListener: counts subscriptions (for `wait_for_subscriber` and the report)."""

    subscribed: threading.Event = field(default_factory=threading.Event)
    subscriptions: int = 0
    topics: set[str] = field(default_factory=set)

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.subscriptions += 1
        self.topics.add(str(channel.topic))
        self.subscribed.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        pass


class LiveServer:
    """A Foxglove WebSocket server with one ``cdr``/``ros2msg`` channel per topic of `topics` ((name, type)).

    `schemas` may give a topic's definition text (a recording's own); else `recording.definitions` has it.
    Starting it refuses a bad or busy address with a `LiveError` naming `flag`.
    """

    def __init__(self, addr: LiveAddress, topics: Iterable[tuple[str, str]], *, name: str = "absorber_ros",
                 schemas: dict[str, str] | None = None, flag: str = "--live", out: Any = None) -> None:
        fg = _foxglove()
        from foxglove.websocket import Capability

        self.out = out
        self.listener = _Listener()
        self.guard = ClientGuard(lambda: self.port, out=self.out)
        for log in _sdk_loggers():
            log.addHandler(self.guard)
            log.setLevel(logging.DEBUG)
            log.propagate = False
        if not logging.getLogger().handlers:  # else the SDK calls basicConfig at DEBUG, for every library
            logging.basicConfig(level=logging.WARNING, format="%(name)s: %(levelname)s: %(message)s")
        fg.set_log_level("DEBUG")  # the client guard reads the SDK's debug records (no per-message ones)
        self.context = fg.Context()
        self.channels: dict[str, Any] = {}
        self._wrappers: list[Any] = []
        for topic, msgtype in topics:
            text = (schemas or {}).get(topic) or definition(msgtype).text
            ch = fg.Channel(topic, message_encoding="cdr", context=self.context,
                            schema=fg.Schema(name=msgtype, encoding="ros2msg", data=text.encode()))
            self._wrappers.append(ch)
            self.channels[topic] = ch.base  # the SDK's native channel: log(bytes, log_time), no Python layer
        try:
            self.server = fg.start_server(name=name, host=addr.host, port=addr.port, context=self.context,
                                          capabilities=[Capability.Time], server_listener=self.listener,
                                          message_backlog_size=BACKLOG)
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types for a failed bind
            self._unhook()
            raise LiveError(f"`{flag}` {addr}: the live server cannot start: {exc}") from None
        self.addr = LiveAddress(addr.host, int(self.server.port))
        self.sent: dict[str, int] = dict.fromkeys(self.channels, 0)
        self.last_time: int | None = None
        self._stopped = False
        self._fg = fg
        self._run_info: tuple[Any, bytes] | None = None
        self._ticks = 0

    @property
    def port(self) -> int:
        return int(self.server.port)

    def log(self, topic: str, data: bytes, log_time: int) -> None:
        """Forward one message's CDR bytes as they are (stamped `log_time`, ns of sim time)."""
        self.channels[topic].log(data, log_time=log_time)
        self.sent[topic] += 1

    def time(self, t_ns: int) -> None:
        """Broadcast the simulated time (the ``time`` capability), once per value; the run info goes with every
        `RUN_INFO_EVERY`-th tick."""
        if t_ns != self.last_time:
            self.server.broadcast_time(t_ns)
            self.last_time = t_ns
            if self._run_info is not None and self._ticks % RUN_INFO_EVERY == 0:
                self._run_info[0].log(self._run_info[1], log_time=t_ns)
            self._ticks += 1

    def set_run_info(self, metadata: dict[str, Any]) -> None:
        """Serve `metadata` (the ``absorber_run`` record: scenario, controller, oracle) as JSON on the rig's
        `run_info_topic`, with the feasible optimum as a number a Plot panel can draw (`RUN_INFO_SCHEMA`)."""
        import json

        topic = run_info_topic(next(iter(self.channels)))

        plateau = (metadata.get("oracle") or {}).get("plateau_deceleration")
        doc = {"scenario_name": metadata.get("scenario_name"), "controller": metadata.get("controller"),
               "timing": metadata.get("timing"), "real_time_factor": metadata.get("real_time_factor"),
               "feasible_optimum_deceleration": plateau,
               "feasible_optimum_acceleration": -plateau if isinstance(plateau, (int, float)) else None,
               "parameters": metadata}
        ch = self._fg.Channel(topic, message_encoding="json", context=self.context,
                              schema=self._fg.Schema(name="absorber_ros/LiveRunInfo", encoding="jsonschema",
                                                     data=json.dumps(RUN_INFO_SCHEMA).encode()))
        self._wrappers.append(ch)
        self._run_info = (ch.base, json.dumps(doc, default=str).encode())

    def wait_for_subscriber(self, timeout_s: float, stop: Callable[[], bool] | None = None) -> bool:
        """Wait up to `timeout_s` for a client's first subscription (then `SUBSCRIBE_SETTLE_S` for its batch)."""
        t_end = time.monotonic() + timeout_s
        while not self.listener.subscribed.wait(min(0.05, max(0.0, t_end - time.monotonic()))):
            if time.monotonic() >= t_end or (stop is not None and stop()):
                return False
        time.sleep(SUBSCRIBE_SETTLE_S)
        return True

    def drain(self, timeout_s: float) -> bool:
        """Keep serving until every client's socket has taken what was sent (send queues empty for `QUIET_S`) or
        `timeout_s` passes; True if drained. The SDK drops what is queued at ``stop()``, so this comes first."""
        t_end = time.monotonic() + timeout_s
        quiet_since: float | None = None
        while True:
            now = time.monotonic()
            try:
                busy = any(txq > 0 for _, txq, _ in _client_sockets(self.port))
            except OSError:
                busy = False
            if busy:
                quiet_since = None
            elif quiet_since is None:
                quiet_since = now
            elif now - quiet_since >= QUIET_S:
                return True
            if now >= t_end:
                return False
            time.sleep(0.02)

    def report(self) -> dict[str, Any]:
        return {"address": self.addr.url, "sent": dict(self.sent), "subscriptions": self.listener.subscriptions,
                "subscribed_topics": sorted(self.listener.topics), "dropped_clients": dict(self.guard.dropped)}

    def close(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        self.server.stop()
        self._unhook()

    def _unhook(self) -> None:
        self.guard.close()
        for log in _sdk_loggers():
            log.removeHandler(self.guard)


class LiveSink:
    """A recorder's writer interface (`add_topic`, `write`, `flush_if_due`) onto a `LiveServer`; ``clock_topic``'s
    messages also drive the server's time."""

    def __init__(self, server: LiveServer, clock_topic: str | None) -> None:
        self.server = server
        self.clock_topic = clock_topic

    def add_topic(self, name: str, msgtype: str, qos: Any) -> None:
        if name not in self.server.channels:
            raise LiveError(f"topic {name} ({msgtype}) has no live channel")

    def write(self, name: str, data: bytes, log_time: int, sequence: int | None = None) -> None:
        self.server.log(name, data, log_time)
        if name == self.clock_topic:
            self.server.time(log_time)

    def flush_if_due(self) -> None:
        pass


LIVE_FLUSH_S = 0.02
"""How long the recorder's live half holds messages before it hands them to the server at once (`Tee`): a view
20 ms behind the run, and one wake-up of the server's sender per batch instead of one per message (~11 per control
step), which took CPU from a realtime run's nodes."""


class Tee:
    """The recorder serving live (`absorber run --live`): each message into the MCAP `writer` at once and onto
    `live` in batches (`LIVE_FLUSH_S`), one set of subscriptions for both. A failure of the live half stops the live
    half only (said once, kept in `live_error`): a viewer never costs the recording."""

    def __init__(self, writer: Any, live: LiveSink, out: Any = None, flush_s: float = LIVE_FLUSH_S) -> None:
        self.writer = writer
        self.live: LiveSink | None = live
        self.live_error: str | None = None
        self.out = out
        self.flush_s = flush_s
        self._held: list[tuple[str, bytes, int]] = []
        self._since = time.monotonic()

    def add_topic(self, name: str, msgtype: str, qos: Any) -> None:
        self.writer.add_topic(name, msgtype, qos)
        if self.live is not None:
            self.live.add_topic(name, msgtype, qos)

    def write(self, name: str, data: bytes, log_time: int, sequence: int | None = None) -> None:
        self.writer.write(name, data, log_time, sequence=sequence)
        if self.live is not None:
            self._held.append((name, data, log_time))
            if time.monotonic() - self._since >= self.flush_s:
                self.flush_live()

    def flush_live(self) -> None:
        """Hand every held message to the server, in order."""
        held, self._held = self._held, []
        self._since = time.monotonic()
        if self.live is None:
            return
        try:
            for name, data, log_time in held:
                self.live.write(name, data, log_time)
        except Exception as exc:  # noqa: BLE001 - any failure of the viewer's half: reported, the record goes on
            self.live = None
            self.live_error = f"{type(exc).__name__}: {exc}"
            say(f"live: warning: the live view stopped ({self.live_error}); the recording goes on", self.out)

    def flush_if_due(self) -> None:
        self.writer.flush_if_due()
        if self._held and time.monotonic() - self._since >= self.flush_s:
            self.flush_live()


def run_info_topic(any_topic: str) -> str:
    """The live server's run-info channel for the rig of `any_topic`: ``/absorber/live/run`` in the default
    namespace (``/rig2/live/run`` for ``/rig2/...``; the ROS-wide ``/clock`` counts as the default's)."""
    parts = any_topic.strip("/").split("/")
    ns = "/" + parts[0] if len(parts) > 1 else NS
    return f"{ns}/live/run"


# ---------------------------------------------------------------------------------------------- the commands' flags
def add_live_flags(p: Any, wait_default: float, wait_help: str) -> None:
    """`--live [HOST:PORT]`, `--live-allow-privileged`, `--live-wait S` (`absorber run` and `absorber replay`)."""
    p.add_argument("--live", nargs="?", const=DEFAULT_ADDRESS, default=None, metavar="HOST:PORT",
                   help=f"serve the topics to Foxglove over WebSocket (default {DEFAULT_ADDRESS}, loopback only; "
                   "port 0 = a free port, printed); layouts in foxglove/")
    p.add_argument("--live-allow-privileged", action="store_true", help="allow a --live port below 1024")
    p.add_argument("--live-wait", type=float, default=wait_default, metavar="S", help=wait_help)


def live_from_args(args: Any, wait_max: float) -> LiveAddress | None:
    """The checked `--live` address (port 0 resolved to a free port), None without `--live`; `LiveError`
    (exit 2, before anything starts) for a bad address, a busy or privileged port or a bad `--live-wait`."""
    if args.live is None:
        return None
    w = args.live_wait
    if not 0.0 <= w <= wait_max:
        raise LiveError(f"`--live-wait` must be a number of seconds in [0, {wait_max:g}], got {w}")
    _foxglove()  # the extra is there, or the refusal says how to get it (before any process starts)
    return check_bindable(parse_address(args.live, "--live", args.live_allow_privileged), "--live")


LIVE_LOG = "live_view.log"


def live_report(folder: Any) -> dict[str, Any] | None:
    """The live view's last JSON line in its log in run folder `folder` (None if it wrote none)."""
    import json
    from pathlib import Path

    try:
        lines = (Path(folder) / LIVE_LOG).read_text().splitlines()
    except OSError:
        return None
    for line in reversed(lines):
        if line.startswith("{"):
            try:
                doc = json.loads(line)
            except ValueError:
                return None
            return doc if isinstance(doc, dict) else None
    return None


# ---------------------------------------------------------------------------------------------- replay --live
def replay(server: LiveServer, stream: Sequence[tuple[int, str, bytes]], rate: float, clock_topic: str | None,
           stop: Callable[[], bool] | None = None) -> bool:
    """Send `stream` ((log_time ns, topic, CDR)) in order: message i at t0 + (t_i - t_0) / `rate` of wall time
    (``rate`` 0: as fast as possible). The time broadcast follows `clock_topic`'s stamps, or the log times if
    the recording has no clock. False if `stop()` said so before the end."""
    if not stream:
        return True
    t_first = stream[0][0]
    w0 = time.monotonic()
    for log_time, topic, data in stream:
        if rate > 0:
            delay = w0 + (log_time - t_first) * 1e-9 / rate - time.monotonic()
            while delay > 0:
                if stop is not None and stop():
                    return False
                time.sleep(min(delay, 0.05))
                delay = w0 + (log_time - t_first) * 1e-9 / rate - time.monotonic()
        elif stop is not None and stop():
            return False
        server.log(topic, data, log_time)
        if clock_topic is None:
            server.time(log_time)
        elif topic == clock_topic:
            server.time(stamp_ns(data) or log_time)
    return True


__all__ = ["DEFAULT_ADDRESS", "LiveAddress", "LiveError", "LiveServer", "add_live_flags", "check_bindable",
           "live_from_args", "live_report", "parse_address", "replay", "shutdown_peer"]
