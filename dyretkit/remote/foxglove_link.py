"""Foxglove WebSocket: Foxglove's Teleop and Publish panels command the robot; every panel sees it live.

The server is the `foxglove-sdk` one (subprotocol `foxglove.sdk.v1`), with client publishing on. A client
advertises a channel (topic, encoding, schema name) and then sends binary frames on it; the SDK hands us
each frame with the client's channel id, so the advertisement decides how its frames are decoded.
Topics (docs/remote.md): `/cmd_vel` (Twist or TwistStamped, JSON or ROS 2 CDR), `/dyret/estop` and
`/dyret/rearm` (any type; `std_msgs/msg/Empty` from a Publish panel). Live channels carry the run log's
own CDR bytes with their `ros2msg` schemas, which Foxglove decodes as it decodes run.mcap.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dyretkit.errors import UserError
from dyretkit.remote import topics
from dyretkit.remote.gate import CommandGate
from dyretkit.remote.live import Publish, watched
from dyretkit.remote.messages import check_size, decode

if TYPE_CHECKING:
    from foxglove.websocket import ChannelView, Client, ClientChannel

ENCODINGS = ["json", "cdr"]
MAX_CHANNELS = 1000  # client channels remembered at once: advertising without end must not grow memory


@dataclass(frozen=True)
class _Advertised:
    topic: str
    encoding: str
    schema_name: str


@dataclass
class _Latched:
    """A latched channel's log function and its last message, re-sent when a client subscribes."""

    log: Callable[[bytes, int | None, int | None], None]
    last: tuple[bytes, int] | None = None


class FoxgloveLink:
    """The WebSocket server: a command source for the gate and a sink for the live stream."""

    def __init__(self, gate: CommandGate, host: str, port: int, name: str = "dyret serve"):
        import foxglove
        from foxglove import Capability, Context

        self.gate = gate
        self._ctx = Context()  # our own: channels of another server in the process are not ours
        self._channels: list = []
        self._lock = threading.Lock()
        self._adv: dict[tuple[int, int], _Advertised] = {}
        self._latched: dict[int, _Latched] = {}  # channel id -> its log and last (data, t_ns)
        link = self

        class Listener(foxglove.websocket.ServerListener):
            def on_subscribe(self, client: Client, channel: ChannelView) -> None:
                link._resend_latched(channel.id)

            def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
                link._advertise(client.id, channel)

            def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
                link._unadvertise(client.id, client_channel_id)

            def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
                link._data(client.id, client_channel_id, data)

        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=port, capabilities=[Capability.ClientPublish],
                supported_encodings=ENCODINGS, server_listener=Listener(), context=self._ctx)
        except Exception as exc:  # the SDK raises its own error type for a port in use
            raise UserError(f"--foxglove-port {port}: cannot listen on {host}:{port} ({exc})") from None
        self.port = self.server.port

    # -- the live sink ---------------------------------------------------------------------------------
    def declare(self, topic: str, datatype: str, msgdef: str, latched: bool = False) -> Publish:
        """A live channel for a run topic, in the log's own CDR with its ros2msg schema; a latched one keeps
        its last message for clients that subscribe later."""
        from foxglove import Channel, Schema

        ch = Channel(topic, schema=Schema(name=datatype, encoding="ros2msg", data=msgdef.encode()),
                     message_encoding="cdr", context=self._ctx)
        self._channels.append(ch)
        log = ch.base.log  # the binary path, without the JSON-or-bytes dispatch of Channel.log
        if not latched:
            def publish(data: bytes, t_ns: int) -> None:
                log(data, t_ns, None)

            return watched(publish, ch.has_sinks)  # a client subscribed (LiveStream skips work if not)
        entry = self._latched[ch.id()] = _Latched(log)

        def publish_latched(data: bytes, t_ns: int) -> None:
            entry.last = (data, t_ns)
            log(data, t_ns, None)

        return publish_latched

    def _resend_latched(self, channel_id: int) -> None:
        """A client subscribed: a latched channel's last message goes out again, with its own time. The
        SDK's Python API addresses a message to the server (a sink), not to one client, so the clients
        already subscribed get it once more: a URDF re-parsed when someone connects, a few kB."""
        entry = self._latched.get(channel_id)
        if entry is not None and entry.last is not None:
            data, t_ns = entry.last
            entry.log(data, t_ns, None)

    # -- commands from clients (SDK threads) -------------------------------------------------------------
    @staticmethod
    def _source(client_id: int) -> str:
        return f"foxglove:{client_id}"

    def _advertise(self, client_id: int, ch: ClientChannel) -> None:
        with self._lock:
            full = len(self._adv) >= MAX_CHANNELS
            if not full:
                self._adv[(client_id, ch.id)] = _Advertised(ch.topic, ch.encoding or "", ch.schema_name or "")
        if full:  # its messages will count as "unadvertised"
            self.gate.reject(self._source(client_id), "too_many_channels", f"{MAX_CHANNELS} advertised")

    def _unadvertise(self, client_id: int, channel_id: int) -> None:
        with self._lock:
            adv = self._adv.pop((client_id, channel_id), None)
            still = any(k[0] == client_id and a.topic == topics.CMD_VEL for k, a in self._adv.items())
        if adv is not None and adv.topic == topics.CMD_VEL and not still:
            self.gate.release(self._source(client_id))

    def _data(self, client_id: int, channel_id: int, data: bytes) -> None:
        source = self._source(client_id)
        with self._lock:
            adv = self._adv.get((client_id, channel_id))
        if adv is None:
            self.gate.reject(source, "unadvertised", f"channel {channel_id}")
            return
        if adv.topic == topics.ESTOP:
            self.gate.estop(source)
        elif adv.topic == topics.REARM:
            try:
                check_size(data)
            except ValueError as exc:
                self.gate.reject(source, "oversized", str(exc))
                return
            self.gate.rearm(source)
        elif adv.topic == topics.CMD_VEL:
            self.gate.velocity(source, lambda: decode(data, adv.encoding, adv.schema_name, self.gate.limits))
        # other topics a client may publish (a layout's own) are not ours: ignored, not counted

    def close(self) -> None:
        """Close the live channels and stop the server."""
        for ch in self._channels:
            ch.close()
        self.server.stop()
