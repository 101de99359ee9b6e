"""A minimal Foxglove WebSocket client (subprotocol `foxglove.sdk.v1`), written from the ws-protocol spec.

It exists so that the tests and the benchmark drive `dyret serve` the way the Foxglove app does, over a
real socket, without the app: advertise a client channel, send Client Message Data frames (opcode 0x01,
uint32 channel id, payload), subscribe to server channels and collect their Message Data frames (opcode
0x01, uint32 subscription id, uint64 log time, payload). It needs the `websockets` package (a dev
dependency); nothing in `dyret serve` imports it.
"""

from __future__ import annotations

import collections
import contextlib
import json
import struct
import threading
import time
from collections.abc import Callable

SUBPROTOCOL = "foxglove.sdk.v1"
_CLIENT_DATA = struct.Struct("<BI")
_SERVER_DATA = struct.Struct("<BIQ")


class FoxgloveClient:
    """A test and benchmark client that talks to `dyret serve` as the Foxglove app does (the module says why
    it exists)."""

    def __init__(self, url: str, timeout_s: float = 10.0, headers: dict[str, str] | None = None):
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], open_timeout=timeout_s,
                                                    max_size=None, additional_headers=headers))
        self.channels: dict[str, dict] = {}  # server topic -> its advertisement
        self.received: dict[str, collections.deque] = collections.defaultdict(lambda: collections.deque(maxlen=5000))
        self.statuses: list[dict] = []
        self.server_info: dict | None = None
        self._subs: dict[int, str] = {}
        self._next_sub = 1
        self._next_chan = 1
        self._cond = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read, name="foxglove-client", daemon=True)
        self._reader.start()

    # -- receiving -------------------------------------------------------------------------------------
    def _read(self) -> None:
        try:
            for msg in self.ws:
                if isinstance(msg, bytes):
                    if len(msg) >= _SERVER_DATA.size and msg[0] == 1:
                        _, sub, t = _SERVER_DATA.unpack_from(msg)
                        topic = self._subs.get(sub)
                        if topic is not None:
                            with self._cond:
                                self.received[topic].append((t, msg[_SERVER_DATA.size:], time.monotonic_ns()))
                                self._cond.notify_all()
                    continue
                doc = json.loads(msg)
                with self._cond:
                    op = doc.get("op")
                    if op == "serverInfo":
                        self.server_info = doc
                    elif op == "advertise":
                        for ch in doc["channels"]:
                            self.channels[ch["topic"]] = ch
                    elif op == "status":
                        self.statuses.append(doc)
                    self._cond.notify_all()
        except Exception:  # noqa: BLE001 - the connection closed (or the server went away)
            pass
        finally:
            with self._cond:
                self._closed = True
                self._cond.notify_all()

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        """Wait until `predicate()` (evaluated under the client's lock) is true."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return bool(predicate())
                self._cond.wait(min(left, 0.1))
            return True

    def subscribe(self, *topics: str, timeout_s: float = 10.0) -> None:
        """Subscribe to server topics once the server has advertised them (TimeoutError naming the missing
        ones otherwise); their messages collect in `received`."""
        if not self.wait_for(lambda: all(t in self.channels for t in topics), timeout_s):
            missing = [t for t in topics if t not in self.channels]
            raise TimeoutError(f"server never advertised {missing}")
        subs = []
        with self._cond:
            for topic in topics:
                sid = self._next_sub
                self._next_sub += 1
                self._subs[sid] = topic
                subs.append({"id": sid, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, topic: str) -> list[tuple[int, bytes, int]]:
        """(log time, payload, arrival time) of everything received on `topic` so far."""
        with self._cond:
            return list(self.received[topic])

    # -- publishing ------------------------------------------------------------------------------------
    def advertise(self, topic: str, encoding: str = "json", schema_name: str = "geometry_msgs/msg/Twist",
                  schema: str = "", schema_encoding: str | None = None) -> int:
        """Advertise a client channel (JSON Twist unless told otherwise) and return its id, as the app's
        Teleop panel does before publishing."""
        cid = self._next_chan
        self._next_chan += 1
        ch = {"id": cid, "topic": topic, "encoding": encoding, "schemaName": schema_name}
        if schema:
            ch["schema"] = schema
            ch["schemaEncoding"] = schema_encoding or "ros2msg"
        self.ws.send(json.dumps({"op": "advertise", "channels": [ch]}))
        return cid

    def unadvertise(self, channel_id: int) -> None:
        """Withdraw a client channel (the protocol's `unadvertise`): the server must forget it."""
        self.ws.send(json.dumps({"op": "unadvertise", "channelIds": [channel_id]}))

    def publish(self, channel_id: int, payload: bytes) -> None:
        """Send one Client Message Data frame on an advertised channel."""
        self.ws.send(_CLIENT_DATA.pack(1, channel_id) + payload)

    def publish_twist(self, channel_id: int, speed: float, turn_rate: float) -> None:
        """A Twist as the Teleop panel sends it (JSON, every axis present)."""
        msg = {"linear": {"x": speed, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": turn_rate}}
        self.publish(channel_id, json.dumps(msg).encode())

    def send_raw(self, frame: bytes | str) -> None:
        """Send a frame as given, unchecked: how the tests send what a broken or hostile client would."""
        self.ws.send(frame)

    def close(self) -> None:
        """Close the socket and wait (bounded) for the reader thread."""
        try:
            self._stack.close()
        finally:
            self._reader.join(timeout=5)
