"""The authenticating front (dyretkit/remote/front.py) in this process: the real front (websockets server on
127.0.0.1) before a real FoxgloveLink, its refusal reports on their own control connection, real WebSocket
clients. Tokens (Bearer header, ?token=, wrong or none), roles, the per-connection quotas, e-stops ahead of
the rate limit, refusals as one line and one event. `tests/test_remote_hostile.py` runs the same front in
its own process behind `dyret serve`; these exist so that mutation testing reaches it."""

from __future__ import annotations

import base64
import json
import os
import select
import socket
import stat
import struct
import threading
import time
import urllib.error
import urllib.request

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from remote_inproc import Robot, free_port, robot, settle, until  # noqa: E402
from websockets.exceptions import (
    InvalidStatus,  # noqa: E402
    WebSocketException,  # noqa: E402
)

from dyretkit.errors import UserError  # noqa: E402
from dyretkit.remote import front as fr  # noqa: E402
from dyretkit.remote.foxglove_link import FoxgloveLink  # noqa: E402
from dyretkit.remote.front import AuthFront, Credential, _Bucket, _Reports, load_tokens, role_of  # noqa: E402
from dyretkit.remote.wsclient import FoxgloveClient  # noqa: E402

OPERATOR = "o" * 20
VIEWER = "v" * 20
EMPTY = "std_msgs/msg/Empty"
CREDS = [Credential("operator", OPERATOR), Credential("viewer", VIEWER)]


class Served:
    def __init__(self, r: Robot, link: FoxgloveLink, reports: _Reports, front: AuthFront):
        self.r, self.link, self.reports, self.front = r, link, reports, front
        self.url = f"ws://127.0.0.1:{front.port}"
        self.clients: list[FoxgloveClient] = []

    def connect(self, token: str | None = None, how: str = "header") -> FoxgloveClient:
        url, headers = self.url, None
        if token is not None and how == "header":
            headers = {"Authorization": f"Bearer {token}"}
        elif token is not None:
            url += f"/?token={token}"
        c = FoxgloveClient(url, headers=headers)
        self.clients.append(c)
        assert c.wait_for(lambda: c.server_info is not None, 5)
        return c

    def refused(self, token: str | None = None, how: str = "header", headers: dict | None = None) -> tuple[int, str]:
        url = self.url + (f"/?token={token}" if how == "query" and token is not None else "")
        if headers is None and how == "header" and token is not None:
            headers = {"Authorization": f"Bearer {token}"}
        with pytest.raises(InvalidStatus) as exc:
            FoxgloveClient(url, headers=headers)
        return exc.value.response.status_code, exc.value.response.body.decode()


def _upgraded(port: int, token: str) -> socket.socket:
    """A raw socket that has done the WebSocket upgrade with `token`: it sends frames exactly as written, as a
    hostile client would, without a client library's flow control."""
    sock = socket.create_connection(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                  f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                  f"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\nAuthorization: Bearer {token}\r\n\r\n").encode())
    got = b""
    while b"\r\n\r\n" not in got:
        got += sock.recv(4096)
    assert got.startswith(b"HTTP/1.1 101 "), got
    return sock


def _frame(payload: bytes, first: int = 0x82) -> bytes:
    """One client frame (FIN and binary unless `first` says otherwise), masked with a zero key."""
    n = len(payload)
    size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
    return bytes([first]) + size + b"\0\0\0\0" + payload


def _close_code(sock: socket.socket) -> int:
    """Read server frames until the close frame; answer it and hang up as a client must; its status code."""
    sock.settimeout(5)
    buf = b""
    while True:
        while len(buf) < 2:
            buf += sock.recv(65536)
        n, head = buf[1] & 0x7F, 2
        if n == 126:
            n, head = struct.unpack(">H", buf[2:4])[0] if len(buf) >= 4 else -1, 4
        elif n == 127:
            n, head = struct.unpack(">Q", buf[2:10])[0] if len(buf) >= 10 else -1, 10
        if n < 0 or len(buf) < head + n:
            buf += sock.recv(65536)
            continue
        opcode, payload, buf = buf[0] & 0x0F, buf[head:head + n], buf[head + n:]
        if opcode == 0x8:
            sock.sendall(_frame(payload, first=0x88))
            sock.shutdown(socket.SHUT_WR)  # and end the TCP connection, as a browser does
            return int(struct.unpack(">H", payload[:2])[0])


def _tx_queue(local_port: int, remote_port: int) -> int:
    """The bytes the kernel holds to send on the TCP socket from `local_port` to `remote_port` (Linux)."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.read().splitlines()[1:]:
                cols = row.split()
                if int(cols[1].rsplit(":", 1)[1], 16) == local_port and int(cols[2].rsplit(":", 1)[1], 16) == remote_port:
                    return int(cols[4].split(":")[0], 16)
    return 0


@pytest.fixture
def served():
    secret = AuthFront.new_secret()
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=secret)
    reports = _Reports(f"ws://127.0.0.1:{link.port}", secret)
    front = AuthFront(reports.report, CREDS, "127.0.0.1", 0, link.port, secret)
    s = Served(r, link, reports, front)
    yield s
    for c in s.clients:
        c.close()
    front.close()
    reports.close()
    link.close()
    r.rt.close()


def test_no_token_or_a_wrong_one_is_refused_on_the_upgrade_as_one_line_and_an_event(served):
    s = served
    assert s.refused() == (401, "no token\n")
    assert s.refused("x" * 20) == (401, "unknown token\n")
    assert s.refused(OPERATOR[:-1] + "p", how="query") == (401, "unknown token\n")
    assert s.refused(headers={"Authorization": "Bearer "}) == (401, "no token\n")
    assert until(lambda: s.r.rejected("unauthorized") == 4), s.r.rejected()
    assert s.front.dropped == {"unauthorized": 4}
    lines = [n for n in s.r.notices if "unauthorized" in n]
    assert len(lines) == 4 and all("\n" not in n for n in lines)
    assert lines[0].startswith("refused (unauthorized) front:127.0.0.1:") and lines[0].endswith(": no token")
    events = s.r.events("remote_rejected")
    assert [e["detail"] for e in events] == ["no token", "unknown token", "unknown token", "no token"]
    assert all(e["source"].startswith("front:127.0.0.1:") for e in events)
    with pytest.raises(urllib.error.HTTPError) as exc:  # not a WebSocket upgrade: websockets' own answer
        urllib.request.urlopen(f"http://127.0.0.1:{s.front.port}/", timeout=5)
    assert exc.value.code == 426
    exc.value.close()  # its connection, which the server would otherwise wait for on closing
    settle()
    assert s.r.rejected("unauthorized") == 4


@pytest.mark.parametrize("how", ["header", "query"])
def test_an_operator_token_drives_and_estops(served, how):
    s = served
    c = s.connect(OPERATOR, how)
    cmd = c.advertise("/cmd_vel")
    c.publish_twist(cmd, 0.0, 0.0)
    assert until(lambda: s.r.gate.accepted == 1), s.r.rejected()
    auth = s.r.events("remote_auth")
    assert [a["role"] for a in auth] == ["operator"] and auth[0]["source"] == s.r.gate.counters()["owner"]
    c.publish(c.advertise("/dyret/estop", "json", EMPTY), b"")
    assert until(lambda: s.r.rt.state.value == "estop")
    assert s.r.rejected() == {}


def test_the_front_speaks_foxglove_and_compresses_nothing(served):
    """The Foxglove app asks for the `foxglove.sdk.v1` subprotocol and needs it granted. It (and this client)
    also offers permessage-deflate, which the front declines: compressing would cost the front, in the
    process that relays every e-stop, a zlib context per connection (hundreds of kB each) and the inflating
    of every frame a flood sends (a 64 KiB frame limit then counts inflated bytes, a few hundred kB of
    traffic); and the deflating of every live message for every viewer, on a link that is 127.0.0.1 or a
    lab's LAN, where bytes are cheap and the front's CPU is not."""
    c = served.connect(OPERATOR)
    assert c.ws.subprotocol == "foxglove.sdk.v1"
    assert "permessage-deflate" in c.ws.request.headers.get("Sec-WebSocket-Extensions", "")  # offered
    assert c.ws.response.headers.get("Sec-WebSocket-Extensions") is None  # and not granted


def test_scheme_and_query_when_the_header_is_not_a_bearer(served):
    s = served
    c = FoxgloveClient(s.url + f"/?token={OPERATOR}", headers={"Authorization": "Basic Zm9vOmJhcg=="})
    s.clients.append(c)
    c2 = FoxgloveClient(s.url, headers={"Authorization": f"bearer   {OPERATOR}  "})
    s.clients.append(c2)
    assert until(lambda: len(s.r.events("remote_auth")) == 2)
    assert s.refused(headers={"Authorization": f"Token {OPERATOR}"}) == (401, "no token\n")


def test_a_viewer_watches_but_its_advertisements_and_data_never_reach_the_robot(served):
    s = served
    op = s.connect(OPERATOR)
    eye = s.connect(VIEWER, "query")
    s.link.declare("/dyret/state", "std_msgs/msg/String", "string data")(b"standing", 1)
    eye.subscribe("/dyret/state")
    publish = s.link.declare("/events", "std_msgs/msg/String", "string data")
    eye.subscribe("/events")
    assert until(lambda: len(s.r.events("remote_auth")) == 2)
    settle(0.3)
    publish(b"seen", 5)
    assert eye.wait_for(lambda: len(eye.received["/events"]) == 1, 5)
    eye.advertise("/dyret/estop", "json", EMPTY)
    assert until(lambda: s.r.rejected("forbidden") == 1), s.r.rejected()
    eye.publish(1, b"")  # on the channel it tried to advertise
    assert until(lambda: s.r.rejected("forbidden") == 2), s.r.rejected()
    eye.send_raw(b"\x01\x01\x00")  # a data frame too short to be one: passed on to the SDK, which refuses it
    settle()
    assert s.front.dropped == {"forbidden": 2}
    ours = [e for e in s.r.events("remote_rejected") if e["reason"] != "sdk_refused"]  # the SDK's: its log
    assert [e["detail"] for e in ours] == ["a viewer advertised a channel", "a viewer sent data"]
    assert all(e["source"].startswith("front:127.0.0.1:") for e in ours)
    assert until(lambda: s.r.rejected("sdk_refused") == 1), s.r.rejected()
    assert s.r.rt.state.value != "estop"
    op.publish(op.advertise("/dyret/estop", "json", EMPTY), b"")
    assert until(lambda: s.r.rt.state.value == "estop")


def test_viewers_and_operators_have_places_apart(served, monkeypatch):
    monkeypatch.setattr(fr, "MAX_CONNECTIONS", {"viewer": 1, "operator": 1})
    s = served
    eye = s.connect(VIEWER)
    assert s.refused(VIEWER) == (503, "1 viewer connections already\n")
    op = s.connect(OPERATOR)  # a viewer never takes an operator's place
    assert s.refused(OPERATOR, "query") == (503, "1 operator connections already\n")
    assert s.front.connections == {"viewer": 1, "operator": 1}
    assert until(lambda: s.r.rejected("too_many_connections") == 2)
    eye.close()
    assert until(lambda: s.front.connections["viewer"] == 0)
    s.connect(VIEWER)
    op.publish_twist(op.advertise("/cmd_vel"), 0.0, 0.0)
    assert until(lambda: s.r.gate.accepted == 1)


def test_a_roles_places_count_every_connection(served, monkeypatch):
    monkeypatch.setattr(fr, "MAX_CONNECTIONS", {"viewer": 2, "operator": 1})
    s = served
    eyes = [s.connect(VIEWER), s.connect(VIEWER, "query")]
    assert s.front.connections["viewer"] == 2
    assert s.refused(VIEWER) == (503, "2 viewer connections already\n")  # the third is one too many
    eyes[0].close()
    assert until(lambda: s.front.connections["viewer"] == 1)
    s.connect(VIEWER)
    assert s.refused(VIEWER, "query") == (503, "2 viewer connections already\n")
    assert until(lambda: s.r.rejected("too_many_connections") == 2)


def test_subscriptions_per_connection(served, monkeypatch):
    monkeypatch.setattr(fr, "MAX_SUBSCRIPTIONS", 2)
    s = served
    pubs = {t: s.link.declare(t, "std_msgs/msg/String", "string data") for t in ("/a", "/b", "/c")}
    c = s.connect(VIEWER)
    junk = json.dumps({"op": "subscribe", "subscriptions": ["junk", 7, {"id": "x"}, {"channelId": 1}]})
    c.ws.send(junk)  # not subscriptions: they take no place (they once took two, keyed None and "x")
    c.subscribe("/a", "/b", "/c")  # ids 1, 2, 3: the third is over the quota
    assert until(lambda: s.r.rejected("too_many_subscriptions") == 1)
    settle(0.3)
    pubs["/c"](b"not for you", 1)  # the refused subscription never reached the server
    settle(0.3)
    assert c.messages("/c") == []
    c.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 4, "channelId": c.channels["/c"]["id"]}]}))
    assert until(lambda: s.r.rejected("too_many_subscriptions") == 2)
    assert s.r.events("remote_rejected")[-1]["detail"] == "2 by this connection"
    assert s.r.events("remote_rejected")[-1]["source"].startswith("front:127.0.0.1:")
    c.ws.send(junk)  # at the quota: still not counted, and the connection lives on
    c.ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [1]}))
    c._subs[5] = "/c"
    c.ws.send(json.dumps({"op": "subscribe", "subscriptions": ["junk", {"id": 5, "channelId": c.channels["/c"]["id"]}]}))
    settle(0.3)
    for t, p in pubs.items():
        p(t.encode(), 1)
    assert c.wait_for(lambda: len(c.received["/b"]) == 1 and len(c.received["/c"]) == 1, 5)
    settle()
    assert c.messages("/a") == [] and s.r.rejected("too_many_subscriptions") == 2


def test_channels_per_connection_and_estop_channels_apart(served, monkeypatch):
    monkeypatch.setattr(fr, "MAX_CHANNELS", 2)
    s = served
    c = s.connect(OPERATOR)

    def channel(cid: int, topic: str = "/cmd_vel") -> dict:
        return {"id": cid, "topic": topic, "encoding": "json", "schemaName": "geometry_msgs/msg/Twist"}

    c.send_raw(json.dumps({"op": "advertise", "channels": [channel(1), channel(2), channel(3)]}))  # one too many
    assert until(lambda: s.r.rejected("too_many_channels") == 1)
    last = s.r.events("remote_rejected")[-1]
    assert last["detail"] == "2 advertised by this connection" and last["source"].startswith("front:127.0.0.1:")
    c.unadvertise(1)
    c.send_raw(json.dumps({"op": "advertise", "channels": [channel(4)]}))  # the withdrawn one's place
    c.send_raw(json.dumps({"op": "advertise", "channels": [channel(10 + k, "/dyret/estop") for k in range(5)]}))
    settle(0.3)  # four e-stop channels kept, outside the quota; the fifth dropped
    assert s.r.rejected("too_many_channels") == 1
    for cid in (3, 1):  # never advertised to the server, and withdrawn from it: the SDK drops them
        c.publish_twist(cid, 0.0, 0.0)
    c.publish(14, b"")
    settle()
    assert s.r.gate.accepted == 0 and s.r.rt.state.value != "estop"
    c.publish_twist(4, 0.0, 0.0)
    c.publish_twist(2, 0.0, 0.0)
    assert until(lambda: s.r.gate.accepted == 2), s.r.rejected()
    c.unadvertise(10)  # an e-stop channel withdrawn frees its place among the four
    c.send_raw(json.dumps({"op": "advertise", "channels": [channel(15, "/dyret/estop")]}))
    settle(0.3)
    c.publish(15, b"")
    assert until(lambda: s.r.rt.state.value == "estop")


def test_a_client_cannot_touch_the_session_hello(served):
    """The hello's channel id is the front's: a client advertising it (to name its own role) or withdrawing
    it (to drop its session) is ignored."""
    s = served
    eye = s.connect(VIEWER)
    op = s.connect(OPERATOR)
    assert until(lambda: len(s.r.events("remote_auth")) == 2)
    op.send_raw(json.dumps({"op": "advertise", "channels": [
        {"id": fr.HELLO_CHANNEL, "topic": "/cmd_vel", "encoding": "json", "schemaName": ""},
        {"id": "7", "topic": "/cmd_vel", "encoding": "json", "schemaName": ""}, "junk",
        {"id": 9, "topic": "/cmd_vel", "encoding": "json", "schemaName": ""}]}))  # the good one is kept
    for junk in ("junk", 5, None, {"id": 3}):  # not a list: nothing advertised, the connection lives on
        op.send_raw(json.dumps({"op": "advertise", "channels": junk}))
    op.send_raw(json.dumps({"op": "unadvertise", "channelIds": [fr.HELLO_CHANNEL]}))
    op.send_raw("not json")  # the SDK answers it with a status
    op.send_raw(json.dumps(["op"]))
    settle(0.3)
    assert op.wait_for(lambda: len(op.statuses) >= 1, 5)
    assert until(lambda: s.r.rejected() == {"sdk_refused": 2}), s.r.rejected()  # the SDK's, in its log
    op.publish_twist(9, 0.0, 0.0)
    assert until(lambda: s.r.gate.accepted == 1), s.r.rejected()  # still an operator
    assert eye.server_info is not None


def test_the_frame_rate_quota_never_holds_back_an_estop(served, monkeypatch):
    monkeypatch.setattr(fr, "MAX_FRAMES_PER_S", 1e-3)
    monkeypatch.setattr(fr, "FRAME_BURST", 4)
    s = served
    c = s.connect(OPERATOR)
    cmd = c.advertise("/cmd_vel")  # 1
    estop = c.advertise("/dyret/estop", "json", EMPTY)  # 2
    for _ in range(4):
        c.publish_twist(cmd, 0.0, 0.0)  # 3, 4, then two over
    assert until(lambda: s.r.rejected("rate_limited") == 2), s.r.rejected()
    assert s.r.gate.accepted == 2
    assert s.r.events("remote_rejected")[-1]["detail"] == "more than 0.001 frames/s"
    assert s.r.events("remote_rejected")[-1]["source"].startswith("front:127.0.0.1:")
    c.publish(estop, b"")
    assert until(lambda: s.r.rt.state.value == "estop")
    c.advertise("/cmd_vel")  # a text frame counts too
    assert until(lambda: s.r.rejected("rate_limited") == 3)


def test_a_large_server_message_reaches_the_client_through_the_front(served):
    """The SDK's messages to a client are not limited in size on the way through (a URDF, a big layout's
    topics): only what a client sends is."""
    s = served
    big = s.link.declare("/big", "std_msgs/msg/String", "string data")
    c = s.connect(VIEWER)
    c.subscribe("/big")
    settle(0.3)
    blob = bytes(range(256)) * 6000  # 1.5 MB, over websockets' default 1 MiB
    big(blob, 3)
    assert c.wait_for(lambda: len(c.received["/big"]) == 1, 10)
    assert c.messages("/big")[0][:2] == (3, blob)


def test_a_flood_is_read_slowly(served, monkeypatch):
    """Every THROTTLE_EVERY-th dropped frame, and only that one, pauses reading the connection: what comes
    after waits in the socket (an e-stop too: it is read in its turn)."""
    monkeypatch.setattr(fr, "FRAME_BURST", 2)
    monkeypatch.setattr(fr, "MAX_FRAMES_PER_S", 1e-3)
    monkeypatch.setattr(fr, "THROTTLE_EVERY", 4)
    monkeypatch.setattr(fr, "THROTTLE_S", 2.0)
    s = served
    c = s.connect(OPERATOR)
    cmd = c.advertise("/cmd_vel")  # the burst's two frames
    estop = c.advertise("/dyret/estop", "json", EMPTY)
    for _ in range(6):
        c.publish_twist(cmd, 0.0, 0.0)  # all dropped: the fourth pauses reading
    c.publish(estop, b"")
    assert until(lambda: s.r.rejected("rate_limited") == 4, 1.5), s.r.rejected()  # before any pause ends
    last = s.r.events("remote_rejected")[-1]
    assert last["detail"] == "more than 0.001 frames/s" and last["source"].startswith("front:127.0.0.1:")
    settle(0.3)
    assert s.r.rejected("rate_limited") == 4 and s.r.rt.state.value != "estop"  # not read yet
    assert until(lambda: s.r.rt.state.value == "estop", 10)
    assert until(lambda: s.r.rejected("rate_limited") == 6)  # and the two after it, in their turn


def test_a_frame_over_the_limit_closes_the_connection(served):
    s = served
    c = s.connect(OPERATOR)
    c.send_raw(b"\x01" + b"\x00" * fr.MAX_FRAME_BYTES)
    assert until(lambda: s.r.rejected("oversized_frame") == 1), s.r.rejected()
    assert c.wait_for(lambda: c._closed, 5)
    assert s.r.events("remote_rejected")[-1]["detail"] == f"a frame over {fr.MAX_FRAME_BYTES} bytes"
    assert s.r.events("remote_rejected")[-1]["source"].startswith("front:127.0.0.1:")
    assert until(lambda: s.front.connections["operator"] == 0)
    s.connect(OPERATOR)


def test_a_client_that_breaks_the_protocol_is_closed_and_not_called_oversized(served):
    """A frame with a reserved bit set (no extension was agreed) closes the connection with 1002; the
    refusal counters say only what happened, so it is not counted as an oversized frame."""
    s = served
    sock = _upgraded(s.front.port, OPERATOR)
    try:
        sock.sendall(_frame(b"\x01\x01\x00\x00\x00", first=0xC2))  # FIN, RSV1, binary
        assert _close_code(sock) == 1002  # the client is told: a protocol error
        assert until(lambda: s.front.connections["operator"] == 0)
        settle()
        assert s.r.rejected("oversized_frame") == 0 and s.front.dropped == {}, s.r.rejected()
    finally:
        sock.close()
    s.connect(OPERATOR)  # its place is free


def test_a_flood_waits_in_the_kernel_not_in_the_fronts_memory(served, monkeypatch):
    """While a connection's reading is paused (the throttle), websockets keeps at most 16 of its frames;
    the rest stay in the sockets' buffers, where TCP stops the sender. Without that bound the front would
    read a flood into its own memory as fast as the client sends it (64 MB in a fraction of a second)."""
    monkeypatch.setattr(fr, "FRAME_BURST", 1)
    monkeypatch.setattr(fr, "MAX_FRAMES_PER_S", 1e-3)
    monkeypatch.setattr(fr, "THROTTLE_EVERY", 1)
    monkeypatch.setattr(fr, "THROTTLE_S", 2.0)
    s = served
    sock = _upgraded(s.front.port, OPERATOR)
    frame = _frame(b"\x01" + struct.pack("<I", 1) + b"\0" * 60_000)
    try:
        sock.sendall(frame * 2)  # the first passes; the second is dropped and reading pauses
        assert until(lambda: s.r.rejected("rate_limited") == 1), s.r.rejected()
        sock.setblocking(False)
        sent, buf, blocked = 0, frame * 16, None
        while sent < 64 << 20:
            try:
                n = sock.send(buf)
            except BlockingIOError:  # the kernel's buffers are full: wait a little in case the front reads on
                blocked = blocked or time.monotonic()
                if time.monotonic() - blocked > 0.3:
                    break
                time.sleep(0.005)
                continue
            sent, buf, blocked = sent + n, buf[n:] or frame * 16, None
        assert sent < 24 << 20, f"{sent / 2**20:.1f} MB read while paused"
    finally:
        monkeypatch.setattr(fr, "THROTTLE_S", 0.0)  # what is queued is dropped at once now
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()
    assert until(lambda: s.front.connections["operator"] == 0, 10)


def test_a_client_that_stops_reading_is_disconnected(served, monkeypatch):
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    monkeypatch.setattr(fr, "SLOW_READER_S", 0.3)
    s = served
    publish = s.link.declare("/big", "std_msgs/msg/String", "string data")
    # a client that reads nothing more once its two-frame queue is full (TCP then backs up to the front)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connecting: a small window
    sock.connect(("127.0.0.1", s.front.port))
    ws = connect(s.url, sock=sock, subprotocols=[Subprotocol("foxglove.sdk.v1")], max_size=None, max_queue=1, close_timeout=0.5,
                 additional_headers={"Authorization": f"Bearer {VIEWER}"})
    try:
        chans: dict = {}
        while "/big" not in chans:
            doc = json.loads(ws.recv(timeout=5))
            if doc.get("op") == "advertise":
                chans.update({ch["topic"]: ch["id"] for ch in doc["channels"]})
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": chans["/big"]}]}))
        settle(0.3)
        blob = b"x" * 200_000
        deadline = time.monotonic() + 20
        held = 0  # the most the kernel held for it on the front's side
        while s.r.rejected("slow_reader") == 0 and time.monotonic() < deadline:
            publish(blob, 1)
            time.sleep(0.01)
            held = max(held, _tx_queue(s.front.port, sock.getsockname()[1]))
        assert s.r.rejected("slow_reader") == 1, s.r.rejected()
        # bounded by SO_SNDBUF (the kernel doubles it) instead of TCP's autotuning (MBs on loopback): what a
        # stalled viewer costs the machine is a few ticks of data, whatever it subscribed to
        assert 0 < held <= 2 * fr.SEND_BUFFER_BYTES, held
        assert s.r.events("remote_rejected")[-1]["detail"] == "not reading for 0.3 s: disconnected"
        assert s.r.events("remote_rejected")[-1]["source"].startswith("front:127.0.0.1:")
        # its place is free at once (it stayed taken for the 10 s close timeout of the backend connection)
        assert until(lambda: s.front.connections["viewer"] == 0, 3)
    finally:
        ws.close()


def test_close_stops_listening_and_a_port_in_use_is_a_user_error(served):
    s = served
    with pytest.raises(UserError, match=f"^--foxglove-port {s.front.port}: cannot listen on 127.0.0.1:{s.front.port} ") as exc:
        AuthFront(s.reports.report, CREDS, "127.0.0.1", s.front.port, s.link.port, "x")
    assert "address already in use" in str(exc.value).lower()  # the reason, in the same line
    c = s.connect(OPERATOR)
    s.front.close()
    assert c.wait_for(lambda: c._closed, 5)
    with pytest.raises((OSError, WebSocketException)):  # refused, or closed while the server stops
        FoxgloveClient(s.url, timeout_s=1, headers={"Authorization": f"Bearer {OPERATOR}"})


def test_the_front_process_starts_reports_and_stops():
    """FrontProcess (`python -m dyretkit.remote.front`): settings on stdin, `ready PORT`, relays with the
    tokens, exits 0 when its stdin closes; a port in use is its one-line error."""
    secret = AuthFront.new_secret()
    assert len(secret) == 64 and int(secret, 16) >= 0 and secret != AuthFront.new_secret()
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=secret)
    proc = fr.FrontProcess(CREDS, "127.0.0.1", 0, link.port, secret)
    try:
        c = FoxgloveClient(f"ws://127.0.0.1:{proc.port}", headers={"Authorization": f"Bearer {OPERATOR}"})
        try:
            c.publish_twist(c.advertise("/cmd_vel"), 0.0, 0.0)
            assert until(lambda: r.gate.accepted == 1, 10), r.rejected()
        finally:
            c.close()
        with pytest.raises(InvalidStatus):
            FoxgloveClient(f"ws://127.0.0.1:{proc.port}")
        assert until(lambda: r.rejected("unauthorized") == 1, 10)  # through the front's report connection
    finally:
        proc.close()
        link.close()
        r.rt.close()
    assert proc.proc.returncode == 0


def test_the_front_process_on_a_port_in_use_is_a_one_line_error():
    secret = AuthFront.new_secret()
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=secret)
    try:
        with socket.socket() as busy:
            busy.bind(("127.0.0.1", 0))
            busy.listen()
            port = busy.getsockname()[1]
            with pytest.raises(UserError, match=f"^--foxglove-port {port}: cannot listen on 127.0.0.1:{port} "):
                fr.FrontProcess(CREDS, "127.0.0.1", port, link.port, secret)
    finally:
        link.close()
        r.rt.close()


class _Main:
    """`front.main()` in a thread of this process, its stdin and stdout pipes (as FrontProcess gives it): the
    test writes its settings and reads what it prints while it runs, so a line not flushed is not seen."""

    def __init__(self, monkeypatch, cfg: dict):
        rfd, wfd = os.pipe()
        self.stdin, self.feed = os.fdopen(rfd), os.fdopen(wfd, "w")
        ofd, self._ofd = os.pipe()
        self.out = os.fdopen(ofd, "rb", buffering=0)
        monkeypatch.setattr("sys.stdin", self.stdin)
        monkeypatch.setattr("sys.stdout", os.fdopen(self._ofd, "w"))  # a pipe: block-buffered, as in the child
        self.feed.write(json.dumps(cfg) + "\n")
        self.feed.flush()
        self.rc: list[int] = []
        self.thread = threading.Thread(target=lambda: self.rc.append(fr.main()))
        self.thread.start()

    def line(self, timeout_s: float = 10.0) -> str:
        """The first line it printed, read while it still holds its stdout open."""
        got = b""
        deadline = time.monotonic() + timeout_s
        while b"\n" not in got and time.monotonic() < deadline:
            ready, _, _ = select.select([self.out], [], [], 0.05)
            if ready:
                got += os.read(self.out.fileno(), 4096)
        return got.decode()

    def end(self) -> list[int]:
        self.feed.close()
        self.thread.join(10)
        self.stdin.close()
        return self.rc


def _listening_on(port: int) -> list[str]:
    """The local addresses of the TCP sockets listening on `port` (Linux: /proc/net/tcp and tcp6)."""
    import ipaddress

    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for row in f.read().splitlines()[1:]:
                local, state = row.split()[1], row.split()[3]
                addr, hexport = local.split(":")
                if state == "0A" and int(hexport, 16) == port:  # LISTEN
                    raw = bytes.fromhex(addr)
                    raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # per-word byte order
                    found.append(str(ipaddress.ip_address(raw)))
    return found


def test_main_in_this_process(monkeypatch):
    """The front's entry point, run here on pipes: `ready PORT` then a relay until stdin closes; a backend
    that is not there, or a port in use, is one `error:` line and status 2. Every line is flushed at once:
    the server reads it while the front runs."""
    m = _Main(monkeypatch, {"creds": [["operator", OPERATOR]], "host": "127.0.0.1", "port": 0,
                            "backend_port": free_port(), "secret": "s"})
    m.thread.join(10)
    out = m.line()
    assert m.end() == [2]
    assert out.startswith("error: cannot reach the Foxglove server (") and out.count("\n") == 1

    secret = AuthFront.new_secret()
    r = robot(open_access=False)
    link = FoxgloveLink(r.gate, "127.0.0.1", 0, session_secret=secret)
    busy = free_port()
    blocker = AuthFront(lambda *a: None, CREDS, "127.0.0.1", busy, link.port, secret)
    cfg = {"creds": [["operator", OPERATOR]], "host": "127.0.0.1", "backend_port": link.port, "secret": secret}
    try:
        m = _Main(monkeypatch, {**cfg, "port": busy})
        m.thread.join(10)
        out = m.line()
        assert m.end() == [2]
        assert out.startswith(f"error: --foxglove-port {busy}: cannot listen") and out.count("\n") == 1
        m = _Main(monkeypatch, {**cfg, "port": 0})
        out = m.line()
        assert out.startswith("ready ") and out.endswith("\n"), out
        port = int(out.split()[1])
        assert _listening_on(port) == ["127.0.0.1"]  # where it was told, not every interface
        c = FoxgloveClient(f"ws://127.0.0.1:{port}", headers={"Authorization": f"Bearer {OPERATOR}"})
        try:
            c.publish_twist(c.advertise("/cmd_vel"), 0.0, 0.0)
            assert until(lambda: r.gate.accepted == 1), r.rejected()
        finally:
            c.close()
        with pytest.raises(InvalidStatus) as exc:  # refused, and the refusal reaches the robot's gate
            FoxgloveClient(f"ws://127.0.0.1:{port}")
        assert exc.value.response.status_code == 401
        assert until(lambda: r.rejected("unauthorized") == 1), r.rejected()
        assert m.end() == [0]
    finally:
        blocker.close()
        link.close()
        r.rt.close()


def test_token_file_edges(tmp_path):
    f = tmp_path / "tokens"
    for mode in (0o640, 0o604, 0o620, 0o602, 0o610, 0o601):
        f.write_text(f"operator {OPERATOR}\n")
        f.chmod(mode)
        with pytest.raises(UserError, match=rf"readable by others \(mode {stat.filemode(stat.S_IFREG | mode)}\)"):
            load_tokens(str(f))
    f.chmod(0o600)
    for token, ok in (("a" * 16, True), ("a" * 15, False), ("é" * 16, False), ("a" * 15 + "\x07", False)):
        f.write_text(f"  viewer {token}  \n# x\n   \noperator {OPERATOR}\n")
        if ok:
            assert load_tokens(str(f)) == [Credential("viewer", token), Credential("operator", OPERATOR)]
        else:
            with pytest.raises(UserError, match="line 1: a token is at least 16 printable ASCII"):
                load_tokens(str(f))
    f.write_bytes(b"operator \xff\xfe" + b"a" * 20)
    with pytest.raises(UserError, match=r"cannot read it \(UnicodeDecodeError\)"):
        load_tokens(str(f))
    f.write_text(f"operator {OPERATOR}\nviewer {VIEWER}\nviewer {OPERATOR}\n")
    with pytest.raises(UserError, match="line 3: the same token twice"):
        load_tokens(str(f))
    creds = [Credential("viewer", "a" * 16), Credential("operator", "b" * 16), Credential("viewer", "c" * 16)]
    assert [role_of(creds, t) for t in ("a" * 16, "b" * 16, "c" * 16, "d" * 16, "é")] == [
        "viewer", "operator", "viewer", None, None]


def test_bucket_takes_its_burst_then_refills_at_its_rate():
    b = _Bucket(1e-9, 3)
    assert [b.take() for _ in range(5)] == [True, True, True, False, False]
    exact = _Bucket(0.0, 2)  # no refill: the last whole token is still one
    assert [exact.take() for _ in range(3)] == [True, True, False]
    fast = _Bucket(1000.0, 2)
    assert fast.take() and fast.take() and not fast.take()
    time.sleep(0.02)  # 20 ms at 1000 a second: full again, but never beyond the burst of 2
    assert [fast.take() for _ in range(3)] == [True, True, False]
