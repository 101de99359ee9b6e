"""Foxglove WebSocket: Foxglove's Teleop and Publish panels command the robot; every panel sees it live.

The server is the `foxglove-sdk` one (subprotocol `foxglove.sdk.v1`), with client publishing on. A client
advertises a channel (topic, encoding, schema name) and then sends binary frames on it; the SDK hands us
each frame with the client's channel id, so the advertisement decides how its frames are decoded.
Topics (docs/remote.md): `/cmd_vel` (Twist or TwistStamped, JSON or ROS 2 CDR), `/dyret/estop` and
`/dyret/rearm` (any type; `std_msgs/msg/Empty` from a Publish panel). Live channels carry the run log's
own CDR bytes with their `ros2msg` schemas, which Foxglove decodes as it decodes run.mcap.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from dyretkit.errors import UserError
from dyretkit.remote import topics
from dyretkit.remote.gate import NOTICE_LIMIT_PER_KIND, SDK_REFUSED, CommandGate
from dyretkit.remote.live import Publish, watched
from dyretkit.remote.messages import check_size, decode

if TYPE_CHECKING:
    from foxglove.websocket import ChannelView, Client, ClientChannel

ENCODINGS = ["json", "cdr"]
MAX_CHANNELS = 1000  # client channels remembered at once, all clients: advertising must not grow memory
# One client's share of that table: no client can fill what another needs (issue 24: one client's 1000
# channels made every other client's /dyret/estop "unadvertised"). A panel layout advertises a handful.
MAX_CHANNELS_PER_CLIENT = 32
# E-stop channels live in a table of their own, outside both limits above (bounded per client instead):
# an e-stop is always heard, whatever the other clients advertised.
MAX_ESTOP_CHANNELS_PER_CLIENT = 4
# Behind the authenticating front (front.py) each backend connection first advertises this topic followed
# by the process's secret and its role: how a client id learns its credential, since the SDK has no hook.
SESSION_PREFIX = "/dyret/_session/"
# The front process's refusal reports (front.py, _Reports), accepted only from the connection whose hello
# said `front`.
FRONT_TOPIC = "/dyret/_front"


SDK_LOGGER = "foxglove"  # the SDK's Rust log, forwarded to Python's logging under this name (and below it)


class _SdkRefusals(logging.Handler):
    """The SDK's own log (an ERROR per frame it cannot parse, "Invalid message from ADDR: ...") into the
    gate's counters and notices (`sdk_refused`), up to NOTICE_LIMIT_PER_KIND records; then the SDK's log is
    switched off for the session, so that a flood costs neither a line nor a Python call per frame. With
    nothing configured, Python's last-resort handler wrote every record: a client's garbage flood wrote
    2.5 MB/s to the server's stderr (a file grows by 9 GB an hour; a pipe read slowly blocks the SDK's
    threads, the e-stops' among them) and drowned the robot's own notices (decision 0036)."""

    def __init__(self, gate: CommandGate):
        super().__init__(logging.WARNING)
        self.gate = gate
        self.seen = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.seen += 1
            last = self.seen >= NOTICE_LIMIT_PER_KIND
            more = "; the SDK's further messages are dropped unread" if last else ""
            self.gate.reject_later("foxglove-sdk", SDK_REFUSED, record.getMessage()[:120] + more)
            if last:
                logging.getLogger(SDK_LOGGER).setLevel(logging.CRITICAL + 1)
        except Exception:  # noqa: BLE001 - a log record must never raise into the SDK's thread
            self.handleError(record)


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

    def __init__(self, gate: CommandGate, host: str, port: int, name: str = "dyret serve",
                 session_secret: str | None = None):
        import foxglove
        from foxglove import Capability, Context

        self.gate = gate
        self._ctx = Context()  # our own: channels of another server in the process are not ours
        self._channels: list = []
        self._lock = threading.Lock()
        self._adv: dict[tuple[int, int], _Advertised] = {}
        self._per_client: dict[int, int] = {}  # client id -> its channels in _adv
        self._estop: dict[tuple[int, int], int] = {}  # (client, channel) of e-stop channels -> 1
        self._estop_per_client: dict[int, int] = {}
        self._sessions: dict[tuple[int, int], str] = {}  # (client, channel) of a session hello -> source
        self._secret = session_secret
        self._front_client: int | None = None
        self._latched: dict[int, _Latched] = {}  # channel id -> its log and last (data, t_ns)
        self._sdk_log = _SdkRefusals(gate)
        sdk = logging.getLogger(SDK_LOGGER)
        sdk.addHandler(self._sdk_log)
        sdk.propagate = False  # not on to the last-resort handler: a line per garbage frame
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
            self._release_log()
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
        key, source = (client_id, ch.id), self._source(client_id)
        if ch.topic.startswith(SESSION_PREFIX):
            self._hello(key, source, ch.topic[len(SESSION_PREFIX):])
            return
        refused = None
        with self._lock:
            self._forget(key)  # a re-advertised id replaces its old channel
            if ch.topic == topics.ESTOP:
                if self._estop_per_client.get(client_id, 0) >= MAX_ESTOP_CHANNELS_PER_CLIENT:
                    refused = f"{MAX_ESTOP_CHANNELS_PER_CLIENT} e-stop channels already"
                else:
                    self._estop[key] = 1
                    self._estop_per_client[client_id] = self._estop_per_client.get(client_id, 0) + 1
            elif self._per_client.get(client_id, 0) >= MAX_CHANNELS_PER_CLIENT:
                refused = f"{MAX_CHANNELS_PER_CLIENT} advertised by this client"
            elif len(self._adv) >= MAX_CHANNELS:
                refused = f"{MAX_CHANNELS} advertised by all clients"
            else:
                self._adv[key] = _Advertised(ch.topic, ch.encoding or "", ch.schema_name or "")
                self._per_client[client_id] = self._per_client.get(client_id, 0) + 1
        if refused is not None:  # its messages will count as "unadvertised"
            self.gate.reject(source, "too_many_channels", refused)

    def _hello(self, key: tuple[int, int], source: str, rest: str) -> None:
        """A backend connection of the front names its credential's role (SESSION_PREFIX says how)."""
        import hmac

        secret, _, role = rest.rpartition("/")
        if self._secret is None or not hmac.compare_digest(secret.encode(), self._secret.encode()):
            self.gate.reject(source, "unauthenticated", "a session hello with the wrong secret")
            return
        with self._lock:
            if any(k[0] == key[0] for k in self._sessions):
                known = True
            else:
                known = False
                self._sessions[key] = source
        if known:
            self.gate.reject(source, "unauthenticated", "a second session hello")
            return
        if role == "front":  # the front's control connection: its reports, no role of its own
            with self._lock:
                taken = self._front_client is not None
                if not taken:
                    self._front_client = key[0]
            if taken:  # `dyret serve` starts one front: a second would silence the first's reports
                self.gate.reject(source, "unauthenticated", "a second front")
            return
        try:
            self.gate.grant(source, role)
        except ValueError as exc:
            self.gate.reject(source, "unauthenticated", str(exc))

    def _forget(self, key: tuple[int, int]) -> _Advertised | None:
        """Drop one client channel from the tables (called with the lock held); the channel, if it was one."""
        if self._estop.pop(key, None) is not None:
            self._estop_per_client[key[0]] -= 1
            if not self._estop_per_client[key[0]]:
                del self._estop_per_client[key[0]]
        adv = self._adv.pop(key, None)
        if adv is not None:
            self._per_client[key[0]] -= 1
            if not self._per_client[key[0]]:
                del self._per_client[key[0]]
        return adv

    def _unadvertise(self, client_id: int, channel_id: int) -> None:
        key = (client_id, channel_id)
        with self._lock:
            session = self._sessions.pop(key, None)
            if session is not None and client_id == self._front_client:
                self._front_client = None  # that front is gone: a new one may say hello
            adv = self._forget(key)
            still = any(k[0] == client_id and a.topic == topics.CMD_VEL for k, a in self._adv.items())
        if session is not None:  # the front's connection closed: the client is gone
            self.gate.release(session, forget=True)
        elif adv is not None and adv.topic == topics.CMD_VEL and not still:
            self.gate.release(self._source(client_id))

    def _data(self, client_id: int, channel_id: int, data: bytes) -> None:
        source = self._source(client_id)
        key = (client_id, channel_id)
        if key in self._estop:  # first, before any lock: nothing else a client sends is as urgent
            self.gate.estop(source)
            return
        with self._lock:
            adv = self._adv.get(key)
        if adv is None:
            self.gate.reject(source, "unadvertised", f"channel {channel_id}")
            return
        if adv.topic == FRONT_TOPIC:
            if client_id == self._front_client:
                self._front_reports(data)
            return
        if adv.topic == topics.REARM:
            try:
                check_size(data)
            except ValueError as exc:
                self.gate.reject(source, "oversized", str(exc))
                return
            self.gate.rearm(source)
        elif adv.topic == topics.CMD_VEL:
            self.gate.velocity(source, lambda: decode(data, adv.encoding, adv.schema_name, self.gate.limits))
        # other topics a client may publish (a layout's own) are not ours: ignored, not counted

    def _front_reports(self, data: bytes) -> None:
        """[[source, kind, detail, count], ...] from the front process, into the gate's counters."""
        import json

        try:
            rows = json.loads(data)
            for source, kind, detail, n in rows:
                self.gate.reject(str(source)[:80], str(kind)[:40], str(detail), max(1, int(n)))
        except (ValueError, TypeError) as exc:
            self.gate.reject("front", "malformed", f"a front report: {exc}")

    def close(self) -> None:
        """Close the live channels and stop the server."""
        for ch in self._channels:
            ch.close()
        self.server.stop()
        self._release_log()

    def _release_log(self) -> None:
        sdk = logging.getLogger(SDK_LOGGER)
        sdk.removeHandler(self._sdk_log)
        if not sdk.handlers:
            sdk.propagate = True
            sdk.setLevel(logging.NOTSET)
