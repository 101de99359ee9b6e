"""ZenohLink in this process: a real zenoh session for the robot on 127.0.0.1, a real zenoh peer as the ROS
side, the real gate and runtime. Commands in ROS 2 CDR, e-stop and re-arm, namespaces, the live publishers
(asked whether anyone listens, latched ones answering a late reader), the session's config and what in a
--zenoh-config authenticates a peer. (`tests/test_remote_serve.py` and `test_remote_hostile.py` run the same
link behind `dyret serve`; these exist so that mutation testing reaches it.)"""

from __future__ import annotations

import json

import pytest

zenoh = pytest.importorskip("zenoh")

from remote_inproc import Robot, free_port, robot, settle, until, usrpwd_config  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

from dyretkit.errors import UserError  # noqa: E402
from dyretkit.remote.zenoh_link import ZenohLink, check_secured, secured_by, session_config  # noqa: E402

TS = get_typestore(Stores.ROS2_HUMBLE)


def twist(speed: float, turn: float) -> bytes:
    m = TS.types["geometry_msgs/msg/Twist"]
    v = TS.types["geometry_msgs/msg/Vector3"]
    return bytes(TS.serialize_cdr(m(linear=v(x=speed, y=0.0, z=0.0), angular=v(x=0.0, y=0.0, z=turn)),
                                  "geometry_msgs/msg/Twist"))


class Pair:
    """The robot's link listening on a free port and a ROS-side peer connected to it."""

    def __init__(self, r: Robot, namespace: str | None = None):
        self.r = r
        ep = f"tcp/127.0.0.1:{free_port()}"
        self.link = (ZenohLink(r.gate, [ep], []) if namespace is None  # the default: no namespace
                     else ZenohLink(r.gate, [ep], [], namespace=namespace))
        self.peer = zenoh.open(session_config([], [ep]))
        probe = self.link.session.declare_subscriber("probe/**", lambda s: None)  # noqa: F841
        # the peer is connected once a put of its reaches the robot's session
        got: list = []
        sub = self.link.session.declare_subscriber("probe/hello", lambda s: got.append(1))
        assert until(lambda: (self.peer.put("probe/hello", b""), bool(got))[1], 10)
        sub.undeclare()
        probe.undeclare()

    def close(self) -> None:
        self.peer.close()
        self.link.close()
        self.r.rt.close()


@pytest.fixture
def pair():
    p = Pair(robot())
    yield p
    p.close()


def test_commands_estop_and_rearm_over_zenoh(pair):
    r, peer = pair.r, pair.peer
    assert pair.link.source == "zenoh"
    peer.put("cmd_vel", twist(0.0, 0.0))
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    assert r.gate.counters()["owner"] == "zenoh"
    peer.put("cmd_vel", twist(0.1, -0.2))
    assert until(lambda: r.gate.accepted == 2)
    assert r.rt.deadman.value == (0.1, -0.2)
    peer.put("cmd_vel", b"\x00\x01")  # not CDR
    assert until(lambda: r.rejected("malformed") == 1), r.rejected()
    peer.put("cmd_vel", twist(5.0, 0.0))
    assert until(lambda: r.rejected("out_of_range") == 1), r.rejected()
    peer.put("dyret/estop", b"")
    assert until(lambda: r.rt.state.value == "estop")
    assert r.events("remote_estop") == [{"source": "zenoh"}]
    r.clock.advance(1.0)
    peer.put("dyret/rearm", b"anything")
    assert until(lambda: r.gate.rearms == 1)
    assert r.rt.state.value != "estop"
    assert r.notices == ["e-stop from zenoh", "re-arm from zenoh"]


def test_the_gates_limits_are_the_decoders(pair):
    pair.r.gate.limits = (0.2, 0.5)
    pair.peer.put("cmd_vel", twist(0.3, 0.0))
    pair.peer.put("cmd_vel", twist(0.0, -0.6))
    assert until(lambda: pair.r.rejected("out_of_range") == 2), pair.r.rejected()
    assert pair.r.gate.accepted == 0


def test_a_namespace_prefixes_every_key():
    p = Pair(robot(), namespace="/r1/")
    try:
        assert p.link.key("/cmd_vel") == "r1/cmd_vel"
        p.peer.put("dyret/estop", b"")  # another robot's key
        p.peer.put("cmd_vel", twist(0.0, 0.0))
        settle(0.3)
        assert p.r.rt.state.value != "estop" and p.r.gate.accepted == 0
        p.peer.put("r1/cmd_vel", twist(0.0, 0.0))
        assert until(lambda: p.r.gate.accepted == 1)
        p.peer.put("r1/dyret/estop", b"")
        assert until(lambda: p.r.rt.state.value == "estop")
    finally:
        p.close()


def test_live_publishers_say_whether_anyone_listens_and_latched_ones_answer_late_readers(pair):
    link, peer = pair.link, pair.peer
    state = link.declare("/dyret/state", "std_msgs/msg/String", "string data")
    urdf = link.declare("/robot_description", "std_msgs/msg/String", "string data", latched=True)
    assert not state.wanted()
    assert not [x for x in peer.get("robot_description", timeout=1.0) if x.ok]  # nothing published yet
    got: list[bytes] = []
    sub = peer.declare_subscriber("dyret/state", lambda s: got.append(s.payload.to_bytes()))
    assert until(state.wanted)
    state(b"walking", 1)
    assert until(lambda: got == [b"walking"])
    urdf(b"<robot/>", 1)
    urdf(b"<robot2/>", 2)
    answers = [x.ok.payload.to_bytes() for x in peer.get("robot_description", timeout=2.0) if x.ok]
    assert answers == [b"<robot2/>"]
    sub.undeclare()
    assert until(lambda: not state.wanted())


def test_close_undeclares_and_closes_the_session():
    r = robot()
    link = ZenohLink(r.gate, [f"tcp/127.0.0.1:{free_port()}"], [])
    link.declare("/a", "std_msgs/msg/String", "")
    link.declare("/b", "std_msgs/msg/String", "", latched=True)
    link.close()
    assert link.session.is_closed()
    r.rt.close()


def test_session_config_keeps_credentials_and_replaces_exposure(tmp_path):
    cfg = tmp_path / "z.json5"
    cfg.write_text('{ mode: "client", scouting: { multicast: { enabled: true } }, '
                   'listen: { endpoints: ["tcp/0.0.0.0:7447"] }, '
                   'transport: { auth: { usrpwd: { user: "robot", password: "robot-secret" } } } }')
    c = session_config(["tcp/127.0.0.1:7448"], ["tcp/127.0.0.1:7447"], str(cfg))
    got = {k: json.loads(c.get_json(k)) for k in ("mode", "scouting/multicast/enabled", "listen/endpoints",
                                                  "connect/endpoints", "transport/auth/usrpwd/user")}
    assert got == {"mode": "peer", "scouting/multicast/enabled": False, "listen/endpoints": ["tcp/127.0.0.1:7448"],
                   "connect/endpoints": ["tcp/127.0.0.1:7447"], "transport/auth/usrpwd/user": "robot"}
    plain = session_config([], [])
    assert json.loads(plain.get_json("listen/endpoints")) == [] and json.loads(plain.get_json("mode")) == "peer"


@pytest.mark.parametrize("body, found", [
    ('{ transport: { auth: { usrpwd: { user: "u", password: "p" } } } }', ["user-password"]),
    ('{ transport: { auth: { usrpwd: { dictionary_file: "/x" } } } }', ["user-password"]),
    ('{ transport: { auth: { usrpwd: { user: "", password: "p" } } } }', []),  # (zenoh refuses one without
    ('{ transport: { auth: { usrpwd: { user: "u", password: "" } } } }', []),  # the other, not an empty one)
    ('{ transport: { auth: { usrpwd: { dictionary_file: "" } } } }', []),
    ('{ transport: { link: { tls: { enable_mtls: true, root_ca_certificate: "/ca" } } } }', ["mutual TLS"]),
    ('{ transport: { link: { tls: { enable_mtls: true } } } }', []),
    ('{ transport: { link: { tls: { root_ca_certificate: "/ca" } } } }', []),
    ('{ access_control: { enabled: true, default_permission: "deny" } }', ["access control"]),
    ('{ access_control: { enabled: true, default_permission: "allow" } }', []),
    ('{ access_control: { enabled: false, default_permission: "deny" } }', []),
    ('{ transport: { auth: { usrpwd: { user: "u", password: "p" } }, link: { tls: { enable_mtls: true, '
     'root_ca_certificate: "/ca" } } }, access_control: { enabled: true, default_permission: "deny" } }',
     ["user-password", "mutual TLS", "access control"]),
])
def test_what_authenticates_a_peer(tmp_path, body, found):
    cfg = tmp_path / "z.json5"
    cfg.write_text(body)
    assert secured_by(zenoh.Config.from_file(str(cfg))) == found
    if found:
        assert check_secured(str(cfg)) == found
    else:
        with pytest.raises(UserError, match="sets none of transport/auth/usrpwd"):
            check_secured(str(cfg))


@pytest.mark.parametrize("endpoint, host", [
    ("tcp/10.0.0.1:7447#bind=10.0.0.2:0", "10.0.0.1"),  # the #config part is not the host's
    ("tcp/10.0.0.1:7447#a=b:1#c=d:2", "10.0.0.1"),
    ("tcp/10.0.0.1:7447#iface=en/0", "10.0.0.1"),  # the protocol ends at the first slash
    ("tcp/XBOX:7447", "XBOX"), ("tcp/[fe80::1]:7447", "fe80::1"),
])
def test_the_host_of_an_endpoint(endpoint, host):
    from dyretkit.remote.zenoh_link import endpoint_host

    assert endpoint_host(endpoint) == host


def test_a_config_zenoh_refuses_is_named_by_its_first_200_characters(tmp_path):
    """zenoh's own refusal (the whole config as JSON, then ' at /path/of/its/source.rs'): its start only."""
    cfg = tmp_path / "half.json5"
    cfg.write_text('{ transport: { auth: { usrpwd: { user: "robot" } } } }')  # no password: zenoh refuses
    with pytest.raises(UserError) as exc:
        check_secured(str(cfg))
    msg = str(exc.value)
    reason = msg.split(": not a zenoh config (", 1)[1][:-1]
    assert len(reason) == 200 and reason.startswith("Invalid configuration: {") and " at /" not in msg
    cfg.write_text("{ mode: 5 }")  # a short refusal: all of it, without where in zenoh's source it was made
    with pytest.raises(UserError) as exc:
        check_secured(str(cfg))
    assert str(exc.value).endswith("(JSON error: Message { msg: \"invalid type: integer `5`, expected either "
                                   "'router', 'peer' or 'client'\", location: Some(Location { line: 1, column: 9 }) })")


def test_a_config_file_zenoh_cannot_read_is_one_line(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text('{ mode: "peer",\n  nonsense: [ }\n')
    with pytest.raises(UserError, match=r"^--zenoh-config .*: not a zenoh config \( --> 2:") as exc:
        check_secured(str(bad))
    assert "\n" not in str(exc.value) and " at /" not in str(exc.value)
    with pytest.raises(UserError, match=r"^--zenoh-config .*missing.json5: zenoh config not found$"):
        check_secured(str(tmp_path / "missing.json5"))
    with pytest.raises(UserError) as exc:
        ZenohLink(robot().gate, ["tcp/127.0.0.1:x"], [])
    assert str(exc.value) == "zenoh: cannot open a session (listen ['tcp/127.0.0.1:x'], connect []): invalid port value"


def _peer(ep: str, config_file: str | None = None):
    return zenoh.open(session_config([], [ep], config_file))


def test_a_zenoh_config_with_user_password_lets_in_only_a_peer_that_has_them(tmp_path):
    """The --zenoh-config that `dyret serve --listen` beyond loopback needs: zenoh's user-password
    authentication keeps a peer without the password (or with a wrong one) out, so its commands and
    e-stops never arrive; a peer with it commands."""
    cfg = usrpwd_config(tmp_path / "zenoh.json5", "robot", "robot-secret-1", {"operator": "operator-secret-1"})
    r = robot()
    ep = f"tcp/127.0.0.1:{free_port()}"
    link = ZenohLink(r.gate, [ep], [], config_file=cfg)
    strangers = [_peer(ep), _peer(ep, usrpwd_config(tmp_path / "wrong.json5", "operator", "not-the-secret"))]
    friend = _peer(ep, usrpwd_config(tmp_path / "friend.json5", "operator", "operator-secret-1"))
    try:
        assert until(lambda: (friend.put("cmd_vel", twist(0.0, 0.0)), r.gate.accepted >= 1)[1], 10), r.rejected()
        for s in strangers:
            s.put("cmd_vel", twist(0.0, 0.0))
            s.put("dyret/estop", b"")
        settle(0.5)
        assert r.rt.state.value != "estop" and r.gate.estops == 0
        n = r.gate.accepted
        friend.put("dyret/estop", b"")
        assert until(lambda: r.rt.state.value == "estop")
        assert r.gate.accepted == n
    finally:
        for s in (*strangers, friend):
            s.close()
        link.close()
        r.rt.close()
