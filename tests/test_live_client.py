"""A Foxglove WebSocket protocol client for the live-view tests (the `websockets` package, subprotocol
``foxglove.sdk.v1``, the one foxglove-sdk serves), and the check that it reads the server's frames right.

Frames (ws-protocol spec): JSON text ops (``serverInfo``, ``advertise``, ``status``, ...); binary ``0x01``
message data = u32 subscription id, u64 log time, payload; binary ``0x02`` time = u64 ns (little endian).
"""

from __future__ import annotations

import inspect
import json
import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

import pytest

websockets = pytest.importorskip("websockets", reason="the live tests speak the Foxglove protocol via websockets")
pytest.importorskip("foxglove", reason="foxglove-sdk (the [live] extra) is not installed")

from websockets.sync.client import connect  # noqa: E402

SUBPROTOCOL = "foxglove.sdk.v1"
LEGACY = {"legacy": True} if "legacy" in inspect.signature(connect).parameters else {}
"""websockets >= 17.1 wants `with connect(...)` or `legacy=True` for a connection kept across calls."""


class FoxgloveClient:
    """Connects, records every frame on a thread of its own; `subscribe` to channels by topic."""

    def __init__(self, url: str, timeout: float = 60.0) -> None:
        t_end = time.monotonic() + timeout
        while True:  # as Foxglove does: retry until the server listens (`absorber run` prints it before)
            try:
                self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout, max_size=None, **LEGACY)
                break
            except ConnectionRefusedError:
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.05)
        self.info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.times: list[int] = []
        self.closed = threading.Event()
        self.close_reason: str | None = None
        self._sub_topic: dict[int, str] = {}
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.wait_for(lambda: bool(self.info) and bool(self.channels), timeout, "serverInfo and advertise")

    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    op = json.loads(frame)
                    if op["op"] == "serverInfo":
                        self.info = op
                    elif op["op"] == "advertise":
                        with self._lock:
                            self.channels.update({c["topic"]: c for c in op["channels"]})
                    elif op["op"] == "status":
                        self.statuses.append(op)
                elif frame[0] == 1:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    with self._lock:
                        self.messages.setdefault(self._sub_topic[sub], []).append((log_time, bytes(frame[13:])))
                elif frame[0] == 2:
                    self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        except Exception as exc:  # noqa: BLE001 - the connection ended: say how
            self.close_reason = f"{type(exc).__name__}: {exc}"
        finally:
            self.closed.set()

    def subscribe(self, topics: Iterable[str] | None = None) -> list[str]:
        """Subscribe to `topics` (all advertised if None) in one message; the topics subscribed."""
        names = list(self.channels) if topics is None else list(topics)
        subs = []
        with self._lock:
            for name in names:
                sid = len(self._sub_topic) + 1
                self._sub_topic[sid] = name
                subs.append({"id": sid, "channelId": self.channels[name]["id"]})
        self.send({"op": "subscribe", "subscriptions": subs})
        return names

    def send(self, op: dict[str, Any] | str | bytes) -> None:
        self.ws.send(json.dumps(op) if isinstance(op, dict) else op)

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, []))

    def payloads(self, topic: str) -> list[bytes]:
        return [d for _, d in self.messages.get(topic, [])]

    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        t_end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > t_end:
                raise AssertionError(f"no {what} within {timeout} s (closed: {self.close_reason})")
            time.sleep(0.02)

    def close(self) -> None:
        self.ws.close()
        self._thread.join(5.0)


def test_client_reads_channels_messages_and_time():
    from absorber_ros.live import LiveServer, check_bindable, parse_address

    srv = LiveServer(check_bindable(parse_address("127.0.0.1:0")), [("/absorber/sensors/p1",
                                                                      "sensor_msgs/msg/FluidPressure")])
    try:
        c = FoxgloveClient(srv.addr.url)
        c.subscribe()
        srv.wait_for_subscriber(5.0)
        srv.log("/absorber/sensors/p1", b"\x00\x01\x00\x00abc", 1234)
        srv.time(99)
        c.wait_for(lambda: c.count("/absorber/sensors/p1") == 1 and c.times == [99], 5.0, "message and time")
        assert c.messages["/absorber/sensors/p1"] == [(1234, b"\x00\x01\x00\x00abc")]
        c.close()
    finally:
        srv.close()
