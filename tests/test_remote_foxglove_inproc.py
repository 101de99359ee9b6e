"""FoxgloveLink in this process: the real foxglove-sdk server on 127.0.0.1, a real WebSocket client
(dyretkit.remote.wsclient), the real gate and runtime. What the link does with each client frame: commands,
e-stops first and outside every quota, re-arms, per-client channel quotas, session hellos and roles, the
front's reports, latched channels. (The subprocess tests of `dyret serve` cover the same paths end to end;
these exist so that mutation testing reaches the link.)"""

from __future__ import annotations

import json
import struct

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from remote_inproc import Robot, robot, settle, until  # noqa: E402
from websockets.exceptions import WebSocketException  # noqa: E402

from dyretkit.errors import UserError  # noqa: E402
from dyretkit.remote import foxglove_link as fl  # noqa: E402
from dyretkit.remote.foxglove_link import FRONT_TOPIC, SESSION_PREFIX, FoxgloveLink  # noqa: E402
from dyretkit.remote.gate import CommandGate  # noqa: E402
from dyretkit.remote.messages import MAX_MESSAGE_BYTES  # noqa: E402
from dyretkit.remote.wsclient import FoxgloveClient  # noqa: E402

SECRET = "s" * 64
EMPTY = "std_msgs/msg/Empty"


@pytest.fixture
def served():
    """(robot, link, connect): a link with a session secret; connect() opens a client to it."""
    r = robot()
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=SECRET)
    clients: list[FoxgloveClient] = []

    def connect() -> FoxgloveClient:
        c = FoxgloveClient(f"ws://127.0.0.1:{link.port}")
        clients.append(c)
        assert c.wait_for(lambda: c.server_info is not None, 5)
        return c

    yield r, link, connect
    for c in clients:
        c.close()
    link.close()
    r.rt.close()


def sources(r: Robot) -> list[str]:
    return [e["source"] for e in r.events("remote_owner") if e["source"]]


def test_a_command_is_decoded_by_its_advertisement_and_reaches_the_runtime(served):
    r, link, connect = served
    c = connect()
    assert link.port > 0 and link.server.port == link.port
    info = c.server_info
    assert info["name"] == "dyret serve" and "clientPublish" in info["capabilities"]
    assert info["supportedEncodings"] == ["json", "cdr"]
    cmd = c.advertise("/cmd_vel")
    c.publish_twist(cmd, 0.1, 0.2)
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    assert r.rt.deadman.value == (0.1, 0.2)
    assert r.gate.counters()["owner"].startswith("foxglove:")
    bad = c.advertise("/cmd_vel", "cdr", "geometry_msgs/msg/Twist")
    c.publish(bad, b"{}")  # JSON bytes on a CDR channel: the advertisement decides, so it is malformed
    assert until(lambda: r.rejected("malformed") == 1), r.rejected()
    other = c.advertise("/my/layout/topic")  # a topic that is not ours: ignored, not counted
    c.publish(other, b"{}")
    settle()
    assert r.gate.accepted == 1 and sum(r.rejected().values()) == 1


def test_a_channel_decodes_only_the_type_it_advertised(served):
    """A CDR channel advertised as TwistStamped takes no Twist: 52 bytes that are a valid Twist are not a
    TwistStamped (its header alone is 16 more), so they are malformed, not a command read from the wrong
    bytes. And a channel advertised with no encoding is refused naming what it advertised."""
    r, link, connect = served
    c = connect()
    stamped = c.advertise("/cmd_vel", "cdr", "geometry_msgs/msg/TwistStamped")
    twist = struct.pack("<4s6d", b"\x00\x01\x00\x00", 0.1, 0.0, 0.0, 0.0, 0.0, 0.2)  # a CDR Twist, 52 bytes
    c.publish(stamped, twist)
    assert until(lambda: r.rejected("malformed") == 1), r.rejected()
    assert r.events("remote_rejected")[-1]["detail"] == "TwistStamped header's frame_id is not a terminated string"
    plain = c.advertise("/cmd_vel", "cdr", "geometry_msgs/msg/Twist")
    c.publish(plain, twist)  # the same bytes on a Twist channel: a command
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    assert r.rt.deadman.value == (0.1, 0.2)
    c.send_raw(json.dumps({"op": "advertise", "channels": [{"id": 99, "topic": "/cmd_vel", "encoding": "",
                                                            "schemaName": ""}]}))
    settle()
    c.publish(99, b"{}")
    assert until(lambda: r.rejected("unsupported") == 1), r.rejected()
    assert r.events("remote_rejected")[-1]["detail"] == "encoding '' (use json or cdr)"


def test_the_gates_limits_are_the_decoders(served):
    r, link, connect = served
    r.gate.limits = (0.2, 0.5)  # as --max-speed 0.2 --max-turn-rate 0.5 set them
    c = connect()
    cmd = c.advertise("/cmd_vel")
    c.publish_twist(cmd, 0.3, 0.0)
    c.publish_twist(cmd, 0.0, 0.6)
    assert until(lambda: r.rejected("out_of_range") == 2), r.rejected()
    assert r.gate.accepted == 0


def test_estop_is_heard_whatever_the_channel_table_holds(served, monkeypatch):
    """Issue 24: one client's channels filled the shared table and another client's e-stop was ignored."""
    monkeypatch.setattr(fl, "MAX_CHANNELS", 3)  # the table for everyone, small enough to fill here
    r, link, connect = served
    hog, other = connect(), connect()
    for _ in range(2):
        hog.advertise("/cmd_vel")
    settle()  # the hog's first (clients are handled apart: their order is the arrival's)
    other.advertise("/cmd_vel")  # the third: the table is full now
    refused = other.advertise("/cmd_vel")
    assert until(lambda: r.rejected("too_many_channels") == 1), r.rejected()
    assert r.events("remote_rejected")[-1]["detail"] == "3 advertised by all clients"
    other.publish_twist(refused, 0.1, 0.0)
    assert until(lambda: r.rejected("unadvertised") == 1)
    assert r.events("remote_rejected")[-1]["detail"] == f"channel {refused}"
    assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")
    estop = other.advertise("/dyret/estop", "json", EMPTY)
    other.publish(estop, b"{}")
    assert until(lambda: r.rt.state.value == "estop")
    assert r.gate.estops == 1 and r.rejected("too_many_channels") == 1


def test_each_client_has_its_own_share_of_channels_and_estop_channels(served):
    r, link, connect = served
    c, d = connect(), connect()
    for _ in range(fl.MAX_CHANNELS_PER_CLIENT):
        c.advertise("/cmd_vel")
    c.advertise("/cmd_vel")
    assert until(lambda: r.rejected("too_many_channels") == 1)
    assert r.events("remote_rejected")[-1]["detail"] == f"{fl.MAX_CHANNELS_PER_CLIENT} advertised by this client"
    assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")  # who asked, in the log
    d.publish_twist(d.advertise("/cmd_vel"), 0.1, 0.0)  # another client is not crowded out
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    c.unadvertise(1)  # one place free again, and only one
    c.advertise("/cmd_vel")
    settle()
    assert r.rejected("too_many_channels") == 1
    c.advertise("/cmd_vel")
    assert until(lambda: r.rejected("too_many_channels") == 2)
    stops = [c.advertise("/dyret/estop", "json", EMPTY) for _ in range(fl.MAX_ESTOP_CHANNELS_PER_CLIENT + 1)]
    assert until(lambda: r.rejected("too_many_channels") == 3)
    assert r.events("remote_rejected")[-1]["detail"] == f"{fl.MAX_ESTOP_CHANNELS_PER_CLIENT} e-stop channels already"
    c.publish(stops[-1], b"")  # the refused fifth one: not an e-stop
    assert until(lambda: r.rejected("unadvertised") == 1)
    assert r.rt.state.value != "estop"
    c.unadvertise(stops[0])  # withdrawn: it frees one place, and only one
    fresh = c.advertise("/dyret/estop", "json", EMPTY)
    settle()
    assert r.rejected("too_many_channels") == 3
    c.advertise("/dyret/estop", "json", EMPTY)
    assert until(lambda: r.rejected("too_many_channels") == 4)
    c.publish(fresh, b"")
    assert until(lambda: r.rt.state.value == "estop")
    assert r.rejected("too_many_channels") == 4 and r.gate.estops == 1


def test_a_clients_estop_quota_is_its_own_whatever_ids_the_others_choose(served, monkeypatch):
    """Channel ids are the client's to choose, so one may equal another client's id (the SDK numbers clients
    1, 2, ...): withdrawing it never frees or resets anybody's e-stop places but its own client's."""
    r, link, connect = served
    a, b = connect(), connect()
    ids = []
    for c in (a, b):  # each client's id, from the source of a refusal it causes
        c.send_raw(json.dumps({"op": "advertise", "channels": [{"id": 999, "topic": "/cmd_vel", "encoding": "json",
                                                                "schemaName": "geometry_msgs/msg/Twist"}]}))
        settle()
        c.publish(999, b"not json")
        assert until(lambda: r.rejected("malformed") == len(ids) + 1)
        ids.append(int(r.events("remote_rejected")[-1]["source"].split(":")[1]))
    id_a, id_b = ids

    def estop(c: FoxgloveClient, cid: int) -> None:
        c.send_raw(json.dumps({"op": "advertise", "channels": [{"id": cid, "topic": "/dyret/estop",
                                                                "encoding": "json", "schemaName": EMPTY}]}))

    def refused(n: int) -> None:
        settle()
        assert until(lambda: r.rejected("too_many_channels") == n), r.rejected()
        settle()
        assert r.rejected("too_many_channels") == n

    estop(b, id_a)  # b's channel numbered as a's id, withdrawn
    settle()
    b.unadvertise(id_a)
    for cid in (id_b, 201, 202, 203):  # a at its four, one of them numbered as b's id
        estop(a, cid)
    settle()
    a.unadvertise(id_b)
    estop(a, 204)  # the place freed, and no more
    estop(a, 205)
    refused(1)
    for cid in (301, 302, 303, 304):  # b at its four
        estop(b, cid)
    settle()
    a.unadvertise(201)
    estop(a, id_b)
    for cid in (202, 203, 204, id_b):  # a withdraws all its own, b's id last
        a.unadvertise(cid)
    settle()  # (clients are handled apart: a's withdrawals first)
    estop(b, 305)  # b is still at its four
    refused(2)
    monkeypatch.setattr(fl, "MAX_CHANNELS_PER_CLIENT", 2)  # and so for command channels (999 is each one's first)
    command = {"topic": "/cmd_vel", "encoding": "json", "schemaName": "geometry_msgs/msg/Twist"}
    b.send_raw(json.dumps({"op": "advertise", "channels": [{"id": 400, **command}]}))  # b at its two
    a.send_raw(json.dumps({"op": "advertise", "channels": [{"id": id_b, **command}]}))
    settle()
    a.unadvertise(999)
    a.unadvertise(id_b)  # a's last, numbered as b's id
    settle()
    b.send_raw(json.dumps({"op": "advertise", "channels": [{"id": 401, **command}]}))
    refused(3)


def test_a_quota_of_one_is_one_channel(served, monkeypatch):
    """The per-client quotas count from nothing: a client's first channel of each kind is always taken."""
    monkeypatch.setattr(fl, "MAX_CHANNELS_PER_CLIENT", 1)
    monkeypatch.setattr(fl, "MAX_ESTOP_CHANNELS_PER_CLIENT", 1)
    r, link, connect = served
    c = connect()
    cmd, estop = c.advertise("/cmd_vel"), c.advertise("/dyret/estop", "json", EMPTY)
    c.advertise("/cmd_vel")
    c.advertise("/dyret/estop", "json", EMPTY)
    assert until(lambda: r.rejected("too_many_channels") == 2), r.rejected()
    c.publish_twist(cmd, 0.0, 0.0)
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    c.publish(estop, b"")
    assert until(lambda: r.rt.state.value == "estop")


def test_two_links_in_one_process_keep_their_channels_apart(served):
    """Each link has its own foxglove context: a second server in the process (another robot's, a test's)
    never streams this one's topics, nor this one another's."""
    r, link, connect = served
    other = FoxgloveLink(CommandGate(None, 0.5), "127.0.0.1", 0)
    try:
        link.declare("/mine", "std_msgs/msg/String", "string data")
        other.declare("/theirs", "std_msgs/msg/String", "string data")
        c = connect()
        d = FoxgloveClient(f"ws://127.0.0.1:{other.port}")
        try:
            assert c.wait_for(lambda: "/mine" in c.channels, 5) and d.wait_for(lambda: "/theirs" in d.channels, 5)
            settle()
            assert "/theirs" not in c.channels and "/mine" not in d.channels
        finally:
            d.close()
    finally:
        other.close()


def test_the_link_listens_on_the_address_it_is_given():
    """`--listen` names the address: the link binds there, not at the SDK's default (127.0.0.1)."""
    gate = CommandGate(None, 0.5)
    link = FoxgloveLink(gate, "127.0.0.2", 0)
    try:
        c = FoxgloveClient(f"ws://127.0.0.2:{link.port}", timeout_s=5)
        try:
            assert c.wait_for(lambda: c.server_info is not None, 5)
        finally:
            c.close()
    finally:
        link.close()


def test_an_unadvertised_channel_gives_its_place_back(served):
    """A channel withdrawn and advertised again (a panel reconfigured) costs no place, and a channel id
    reused for another topic is that topic now."""
    r, link, connect = served
    c = connect()

    def advertise(topic: str) -> None:
        c.send_raw(json.dumps({"op": "advertise", "channels": [
            {"id": 7, "topic": topic, "encoding": "json", "schemaName": "geometry_msgs/msg/Twist"}]}))

    for _ in range(fl.MAX_CHANNELS_PER_CLIENT + 3):
        advertise("/cmd_vel")
        c.unadvertise(7)
    for _ in range(fl.MAX_ESTOP_CHANNELS_PER_CLIENT + 3):
        advertise("/dyret/estop")
        c.unadvertise(7)
    advertise("/dyret/estop")
    c.publish(7, b"")
    assert until(lambda: r.rt.state.value == "estop")
    assert r.rejected("too_many_channels") == 0
    c.unadvertise(7)
    advertise("/cmd_vel")
    r.clock.advance(1.0)
    assert r.gate.rearm("local")
    c.publish_twist(7, 0.0, 0.0)  # a command channel now, not an e-stop
    assert until(lambda: r.gate.accepted == 1), r.rejected()
    assert r.gate.estops == 1 and r.rejected() == {}


def test_unadvertising_the_last_command_channel_frees_the_robot(served):
    r, link, connect = served
    c, d = connect(), connect()
    a, b = c.advertise("/cmd_vel"), c.advertise("/cmd_vel")
    c.publish_twist(a, 0.1, 0.0)
    assert until(lambda: r.gate.accepted == 1)
    owner = r.gate.counters()["owner"]
    c.unadvertise(a)
    settle()
    assert r.gate.counters()["owner"] == owner  # it still has a command channel
    theirs = d.advertise("/cmd_vel")  # another client's command channel, and c's own channel of another topic,
    c.advertise("/my/layout/topic")    # do not keep c the owner
    settle()
    c.unadvertise(b)
    assert until(lambda: r.gate.counters()["owner"] is None)
    d.publish_twist(theirs, 0.2, 0.0)  # another client takes over at once
    assert until(lambda: r.gate.accepted == 2)
    assert r.gate.counters()["owner"] != owner
    d.unadvertise(d.advertise("/dyret/estop", "json", EMPTY))
    settle()
    assert r.gate.counters()["owner"] is not None  # an e-stop channel going away releases nothing


def test_rearm_channel_rearms_a_latched_robot_and_refuses_an_oversized_message(served):
    r, link, connect = served
    c = connect()
    estop, rearm = c.advertise("/dyret/estop", "json", EMPTY), c.advertise("/dyret/rearm", "json", EMPTY)
    c.publish(estop, b"")
    assert until(lambda: r.rt.state.value == "estop")
    r.clock.advance(1.0)
    c.publish(rearm, b"x" * (MAX_MESSAGE_BYTES + 1))
    assert until(lambda: r.rejected("oversized") == 1), r.rejected()
    assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")
    assert f"{MAX_MESSAGE_BYTES + 1} bytes (limit {MAX_MESSAGE_BYTES})" in r.events("remote_rejected")[-1]["detail"]
    assert r.rt.state.value == "estop"
    c.publish(rearm, b"x" * MAX_MESSAGE_BYTES)  # at the limit: a re-arm
    assert until(lambda: r.gate.rearms == 1), r.rejected()
    assert r.rt.state.value != "estop"
    assert r.notices == ["e-stop from " + r.events("remote_estop")[0]["source"],
                         "re-arm from " + r.events("remote_rearm")[0]["source"]]


def _hello(c: FoxgloveClient, rest: str) -> int:
    return c.advertise(SESSION_PREFIX + rest, "json", "")


def test_a_session_hello_grants_its_role_once_and_only_with_the_secret():
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=SECRET)
    url = f"ws://127.0.0.1:{link.port}"
    op, eye, liar, nobody = (FoxgloveClient(url) for _ in range(4))
    try:
        _hello(op, f"{SECRET}/operator")
        _hello(eye, f"{SECRET}/viewer")
        _hello(liar, f"{'t' * 64}/operator")
        assert until(lambda: len(r.events("remote_auth")) == 2 and r.rejected("unauthenticated") == 1)
        assert r.events("remote_rejected")[-1]["detail"] == "a session hello with the wrong secret"
        assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")
        roles = {e["role"]: e["source"] for e in r.events("remote_auth")}
        assert r.gate.role(roles["operator"]) == "operator" and r.gate.role(roles["viewer"]) == "viewer"
        _hello(eye, f"{SECRET}/operator")  # a second hello cannot upgrade a viewer
        assert until(lambda: r.rejected("unauthenticated") == 2)
        assert r.events("remote_rejected")[-1]["detail"] == "a second session hello"
        assert r.events("remote_rejected")[-1]["source"] == roles["viewer"]  # the client that asked
        assert r.gate.role(roles["viewer"]) == "viewer"
        _hello(nobody, f"{SECRET}/admin")
        assert until(lambda: r.rejected("unauthenticated") == 3)
        assert r.events("remote_rejected")[-1]["detail"] == "unknown role 'admin'"
        assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")
        for c in (eye, liar, nobody):
            c.publish(c.advertise("/dyret/estop", "json", EMPTY), b"")
            c.publish_twist(c.advertise("/cmd_vel"), 0.0, 0.0)
        assert until(lambda: r.rejected("forbidden") == 2 and r.rejected("unauthenticated") == 7), r.rejected()
        assert r.rt.state.value != "estop" and r.gate.accepted == 0
        op.publish_twist(op.advertise("/cmd_vel"), 0.0, 0.0)
        assert until(lambda: r.gate.accepted == 1)
        op.publish(op.advertise("/dyret/estop", "json", EMPTY), b"")
        assert until(lambda: r.rt.state.value == "estop")
        assert [n.split(" ", 2)[:2] for n in r.notices[:3]] == [["refused", "(unauthenticated)"]] * 3
        op.unadvertise(1)  # the hello withdrawn (the front's connection closing): the client is gone
        assert until(lambda: r.gate.role(roles["operator"]) is None)
        assert r.gate.counters()["owner"] is None
    finally:
        for c in (op, eye, liar, nobody):
            c.close()
        link.close()
        r.rt.close()


def test_a_link_without_a_secret_refuses_every_hello():
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0)
    c = FoxgloveClient(f"ws://127.0.0.1:{link.port}")
    try:
        _hello(c, "/operator")  # an empty secret against no secret
        assert until(lambda: r.rejected("unauthenticated") == 1)
        assert not r.events("remote_auth")
    finally:
        c.close()
        link.close()
        r.rt.close()


def test_the_fronts_reports_count_only_from_the_front_connection(served):
    r, link, connect = served
    front, other = connect(), connect()
    _hello(front, f"{SECRET}/front")
    rows = [["front:1.2.3.4:5", "unauthorized", "no token", 3], ["x" * 100, "k" * 50, "d", 0]]
    ch = front.advertise(FRONT_TOPIC, "json", "")
    settle()
    front.publish(ch, json.dumps(rows).encode())
    assert until(lambda: r.rejected("unauthorized") == 3), r.rejected()
    assert r.rejected("k" * 40) == 1  # a count below one is one; kinds and sources are cut short
    assert r.events("remote_rejected")[-1]["source"] == "x" * 80
    assert not r.events("remote_auth")  # the front has no role of its own
    front.publish(ch, b"not json")
    assert until(lambda: r.rejected("malformed") == 1)
    front.publish(ch, b'[["a", "b", "c"]]')  # a row of three
    assert until(lambda: r.rejected("malformed") == 2)
    front.publish(ch, b'[["a", "b", "c", "many"]]')
    assert until(lambda: r.rejected("malformed") == 3)
    assert r.events("remote_rejected")[-1]["source"] == "front"
    och = other.advertise(FRONT_TOPIC, "json", "")  # not the front: its reports are ignored
    settle()
    other.publish(och, json.dumps(rows).encode())
    settle()
    assert r.rejected("unauthorized") == 3 and r.rejected("malformed") == 3
    hello = _hello(other, f"{SECRET}/front")  # a second front (the secret leaked) is refused; the first reports on
    assert until(lambda: r.rejected("unauthenticated") == 1)
    assert r.events("remote_rejected")[-1]["detail"] == "a second front"
    assert r.events("remote_rejected")[-1]["source"].startswith("foxglove:")
    other.publish(och, json.dumps(rows).encode())
    front.publish(ch, json.dumps(rows[:1]).encode())
    assert until(lambda: r.rejected("unauthorized") == 6), r.rejected()
    settle()
    assert r.rejected("unauthorized") == 6
    other.unadvertise(hello)  # another session ending frees nothing: the front is still the front
    _hello(connect(), f"{SECRET}/front")
    assert until(lambda: r.rejected("unauthenticated") == 2)
    front.unadvertise(1)  # the front's connection closed: a new front may take its place
    late = connect()
    _hello(late, f"{SECRET}/front")
    lch = late.advertise(FRONT_TOPIC, "json", "")
    settle()
    late.publish(lch, json.dumps(rows[:1]).encode())
    assert until(lambda: r.rejected("unauthorized") == 9), r.rejected()
    assert r.rejected("unauthenticated") == 2


def test_a_latched_channel_resends_its_last_message_to_each_new_subscriber(served):
    r, link, connect = served
    urdf = link.declare("/robot_description", "std_msgs/msg/String", "string data", latched=True)
    live = link.declare("/dyret/state", "std_msgs/msg/String", "string data")
    assert not live.wanted()  # nobody subscribed yet
    early = connect()
    early.subscribe("/robot_description")  # before anything was published: nothing to resend
    settle()
    assert early.messages("/robot_description") == []
    urdf(b"first", 1)
    urdf(b"second", 2)
    late = connect()
    late.subscribe("/robot_description", "/dyret/state")
    assert late.wait_for(lambda: len(late.received["/robot_description"]) >= 1, 5)
    assert [(t, p) for t, p, _ in late.messages("/robot_description")] == [(2, b"second")]
    assert until(lambda: live.wanted())
    live(b"walking", 3)
    assert late.wait_for(lambda: len(late.received["/dyret/state"]) == 1, 5)
    assert late.messages("/dyret/state")[0][:2] == (3, b"walking")
    # live with their own times, then the resend to the late subscriber (it reaches the early one too); the
    # early client's reader thread may still be behind the late one's, so wait for all three
    assert early.wait_for(lambda: len(early.received["/robot_description"]) >= 3, 5)
    assert [(t, p) for t, p, _ in early.messages("/robot_description")] == [(1, b"first"), (2, b"second"),
                                                                             (2, b"second")]
    ch = late.channels["/robot_description"]
    assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == ("cdr", "std_msgs/msg/String", "ros2msg")
    assert ch["schema"] == "string data"


def test_close_stops_the_server_and_a_port_in_use_is_a_user_error():
    gate = CommandGate(None, 0.5)
    link = FoxgloveLink(gate, "127.0.0.1", 0, name="the test")
    c = FoxgloveClient(f"ws://127.0.0.1:{link.port}")
    try:
        assert c.wait_for(lambda: c.server_info is not None, 5) and c.server_info["name"] == "the test"
        with pytest.raises(UserError, match=f"^--foxglove-port {link.port}: cannot listen on 127.0.0.1:{link.port} "):
            FoxgloveLink(gate, "127.0.0.1", link.port)
    finally:
        c.close()
    port = link.port
    link.close()
    with pytest.raises((OSError, WebSocketException)):  # refused, or closed while the server stops
        FoxgloveClient(f"ws://127.0.0.1:{port}", timeout_s=1)
