"""Zenoh: a ROS 2 system (through zenoh-bridge-ros2dds) commands the robot and sees it, in ROS 2 CDR.

The session is a peer with multicast scouting off: it talks only to the endpoints it is told (a bridge
on this machine listens on tcp/127.0.0.1:7447 by default), so nothing on the LAN finds or drives the
robot by accident. Keys are ROS 2 topic names as zenoh-bridge-ros2dds maps them (dyretkit.remote.topics):
`cmd_vel` in (Twist, or TwistStamped as Nav2 on Jazzy sends with `enable_stamped_cmd_vel`),
`dyret/estop` and `dyret/rearm` in (any payload), the run log's topics out (`joint_states`, `achieved`, ...).
"""

from __future__ import annotations

import ipaddress
import json
from typing import TYPE_CHECKING

from dyretkit.errors import UserError
from dyretkit.remote import topics
from dyretkit.remote.gate import CommandGate
from dyretkit.remote.live import Publish, watched
from dyretkit.remote.messages import decode_cdr
from dyretkit.userdata import MAX_DEPTH, printable, read_bytes, refuse_deep_flow

if TYPE_CHECKING:
    import zenoh

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"  # where zenoh-bridge-ros2dds (and zenohd) listen by default


def endpoint_host(endpoint: str) -> str:
    """'tcp/127.0.0.1:7447' -> '127.0.0.1'; '' when the endpoint has no host part we can read."""
    try:
        rest = endpoint.split("/", 1)[1].split("#", 1)[0]
        host = rest.rsplit(":", 1)[0]
        return host.strip("[]")
    except IndexError:
        return ""


def is_loopback(host: str) -> bool:
    """Whether a host names this machine only: `dyret serve` refuses a zenoh listen endpoint beyond it
    unless --listen widens exposure, since nothing on the link authenticates a sender."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _user_config(path: str, flag: str = "--zenoh-config") -> zenoh.Config:
    """zenoh's reading of a config file, after ours: a regular file of at most MAX_YAML_BYTES (a FIFO would
    block zenoh's read) nested at most MAX_DEPTH deep (zenoh's recursive parser overflows the stack and
    kills the process, SIGSEGV, on a few hundred kB of brackets)."""
    import zenoh

    try:
        text = read_bytes(path, "zenoh config").decode("utf-8", "replace")
    except UserError as exc:
        raise UserError(f"{flag} {exc}") from None
    refuse_deep_flow(text, f"{flag} {printable(str(path))}", MAX_DEPTH)
    try:
        return zenoh.Config.from_file(path)
    except (zenoh.ZError, OSError, ValueError) as exc:
        first = str(exc).split(" at /", 1)[0].splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise UserError(f"{flag} {printable(str(path))}: not a zenoh config ({first})") from None


def _set(c: zenoh.Config, key: str) -> object:
    try:
        return json.loads(c.get_json(key))
    except Exception:  # noqa: BLE001 - a key this zenoh does not know is not set
        return None


def secured_by(c: zenoh.Config) -> list[str]:
    """What in a zenoh config authenticates a peer: user-password, TLS with client certificates, or access
    control (zenoh's own: docs/remote.md, 'Credentials'). Empty when nothing does."""
    found = []
    usrpwd = _set(c, "transport/auth/usrpwd")
    if isinstance(usrpwd, dict) and (usrpwd.get("dictionary_file") or (usrpwd.get("user") and usrpwd.get("password"))):
        found.append("user-password")
    tls = _set(c, "transport/link/tls")
    if isinstance(tls, dict) and tls.get("enable_mtls") and (tls.get("root_ca_certificate") or tls.get("root_ca_certificate_base64")):
        found.append("mutual TLS")
    if _set(c, "access_control/enabled") is True and _set(c, "access_control/default_permission") == "deny":
        found.append("access control")
    return found


def is_local_endpoint(endpoint: str) -> bool:
    """Whether a zenoh endpoint stays on this machine (a loopback host, or a unix socket): beyond it a
    session hears whoever else is on that router or peer, so it needs credentials."""
    return endpoint.startswith("unixsock") or is_loopback(endpoint_host(endpoint))


def check_secured(path: str, flag: str = "--zenoh-config") -> list[str]:
    """Refuse a zenoh config file that authenticates nobody (UserError); what it uses otherwise."""
    found = secured_by(_user_config(path, flag))
    if not found:
        raise UserError(f"{flag} {printable(str(path))}: sets none of transport/auth/usrpwd (user and password, "
                        "or a dictionary_file), transport/link/tls with enable_mtls and a root CA, or "
                        "access_control with default_permission 'deny'")
    return found


def session_config(listen: list[str], connect: list[str], config_file: str | None = None) -> zenoh.Config:
    """A peer-mode zenoh config with exactly the given endpoints and no multicast scouting: the robot is
    reachable where the user said, and nowhere else. A --zenoh-config file's credentials and access control
    are kept; its mode, scouting and endpoints are replaced by these."""
    import zenoh

    c = _user_config(config_file) if config_file is not None else zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps(listen))  # [] overrides a peer's default tcp/[::]:0
    c.insert_json5("connect/endpoints", json.dumps(connect))
    return c


class ZenohLink:
    """One zenoh session: subscribers feeding the gate, publishers for the live stream."""

    def __init__(self, gate: CommandGate, listen: list[str], connect: list[str], namespace: str = "",
                 config_file: str | None = None):
        import zenoh

        self.gate = gate
        self.namespace = namespace
        self.source = "zenoh"  # one source: several ROS publishers on cmd_vel are ROS's to mux (twist_mux)
        try:
            self.session = zenoh.open(session_config(listen, connect, config_file))
        except zenoh.ZError as exc:
            first = str(exc).split(" at /", 1)[0]
            raise UserError(f"zenoh: cannot open a session (listen {listen}, connect {connect}): {first}") from None
        key = self.key
        self._subs = [
            self.session.declare_subscriber(key(topics.CMD_VEL), self._cmd_vel),
            self.session.declare_subscriber(key(topics.ESTOP), lambda _s: gate.estop(self.source)),
            self.session.declare_subscriber(key(topics.REARM), lambda _s: gate.rearm(self.source)),
        ]
        self._pubs: list = []

    def key(self, topic: str) -> str:
        """The zenoh key of a ROS topic under this link's namespace (the same mapping the ROS bridges use)."""
        return topics.zenoh_key(topic, self.namespace)

    def _cmd_vel(self, sample: zenoh.Sample) -> None:
        try:
            data = sample.payload.to_bytes()
        except Exception as exc:  # noqa: BLE001 - whatever a payload can do wrong, the gate counts it
            self.gate.reject(self.source, "malformed", f"payload: {exc}")
            return
        self.gate.velocity(self.source, lambda: decode_cdr(data, None, self.gate.limits))

    def declare(self, topic: str, datatype: str, msgdef: str, latched: bool = False) -> Publish:
        """A publisher for a run topic on its zenoh key; a latched one also answers a late reader's query with
        the last message (zenoh has no latching of its own)."""
        import zenoh

        key = self.key(topic)
        pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
        self._pubs.append(pub)
        put = pub.put
        if not latched:
            def publish(data: bytes, t_ns: int) -> None:
                put(data)

            def wanted() -> bool:  # a subscriber on the key (1 us to ask)
                # zenoh 1.10's stub types matching_status as bool; it returns a MatchingStatus
                return pub.matching_status.matching  # type: ignore[attr-defined]

            return watched(publish, wanted)
        # Zenoh has no latching on a plain publisher: a queryable on the same key answers a late reader's
        # get (a zenoh `get`, or a querying subscriber as zenoh-ext and the ROS bridges use) with the last one.
        last: list[bytes] = []

        def answer(query: zenoh.Query) -> None:
            if last:
                query.reply(key, last[0])

        self._pubs.append(self.session.declare_queryable(key, answer))

        def publish_latched(data: bytes, t_ns: int) -> None:
            last[:] = [data]
            put(data)

        return publish_latched

    def close(self) -> None:
        """Undeclare publishers and subscribers, then close the session."""
        for p in self._pubs:
            p.undeclare()
        for s in self._subs:
            s.undeclare()
        self.session.close()
