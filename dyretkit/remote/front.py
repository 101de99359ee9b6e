"""The authenticating front of the Foxglove server: tokens checked on the WebSocket upgrade, roles, quotas.

foxglove-sdk 0.30's server has no hook on the HTTP upgrade (its handshake only checks the subprotocol;
docs/decisions/0001-remote-credentials.md), so with credentials the SDK server listens on 127.0.0.1 at a
port of its own and this front listens where the user asked. For each client it checks the token (an
`Authorization: Bearer` header or a `?token=` query) before the upgrade completes, refuses with 401 and no
WebSocket otherwise, then opens one connection to the SDK server, names the credential's role to the link
with a session hello (`foxglove_link.SESSION_PREFIX` + the process's secret), and relays frames both ways.
On the way in it enforces what one connection may use: frames per second (e-stops exempt and first in
line), subscriptions, channels, frame size; a viewer's advertisements and data are dropped here as well as
refused by the gate.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import secrets
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import parse_qs, urlsplit

from dyretkit.errors import UserError
from dyretkit.remote import topics
from dyretkit.remote.gate import OPERATOR, ROLES, VIEWER
from dyretkit.userdata import printable, read_bytes

if TYPE_CHECKING:
    from websockets.asyncio.client import ClientConnection
    from websockets.asyncio.server import Server, ServerConnection
    from websockets.http11 import Request, Response

SUBPROTOCOL = "foxglove.sdk.v1"
MAX_TOKEN_FILE_BYTES = 64 * 1024  # a token file is a few lines; 64 kB is a thousand tokens
MIN_TOKEN_CHARS = 16  # a token is a secret: `openssl rand -hex 16` gives 32 characters
# Clients at once, per role: each costs a backend connection and its buffers. Kept apart so that viewers
# (the many) can never take the operators' places (the few, and the e-stop among them).
MAX_CONNECTIONS = {VIEWER: 24, OPERATOR: 12}
SEND_BUFFER_BYTES = 1 << 16
SLOW_READER_S = 2.0  # a client that takes no data for this long is disconnected (slow_reader)
MAX_FRAME_BYTES = 1 << 16  # a client frame beyond this closes the connection (commands are < 4 KiB)
# Frames one connection may send on (e-stops exempt): a 10 kHz flood is dropped here, in the front's process,
# and what reaches the robot's process is bounded by connections x this (Teleop sends 10/s, Nav2 20).
MAX_FRAMES_PER_S = 100.0
FRAME_BURST = 50
# A connection over its rate has every THROTTLE_EVERY-th dropped frame followed by a pause in reading it: a
# flood costs the front at most THROTTLE_EVERY / THROTTLE_S frames a second to read and drop, not its all.
THROTTLE_EVERY = 50
THROTTLE_S = 0.05
REPORT_PERIOD_S = 0.1  # the front process sends its refusal counts to the robot's process this often
MAX_SUBSCRIPTIONS = 64  # per connection (the server has about 20 channels)
MAX_CHANNELS = 32  # per connection, as the link's own per-client limit
HELLO_CHANNEL = 0xFFFFFFFF  # the session hello's channel id, never a client's (one it advertises is dropped)
_CLIENT_DATA = struct.Struct("<BI")


@dataclass(frozen=True)
class Credential:
    role: str
    token: str


def load_tokens(path: str) -> list[Credential]:
    """The token file: one `ROLE TOKEN` a line (`operator` or `viewer`), `#` comments and blank lines
    ignored; readable by its owner only, since whoever reads it can drive the robot."""
    p = Path(path)
    try:  # a regular file of a few lines: a FIFO would block the read, a huge file fill the memory
        raw = read_bytes(p, "token file", MAX_TOKEN_FILE_BYTES)
    except UserError as exc:
        raise UserError(f"--token-file {exc}") from None
    try:
        mode = p.stat().st_mode
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--token-file {printable(str(path))}: cannot read it ({exc.__class__.__name__})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise UserError(f"--token-file {printable(str(path))}: readable by others (mode {stat.filemode(mode)}); "
                        f"chmod 600 {printable(str(path))}")
    creds: list[Credential] = []
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 2 or parts[0] not in ROLES:
            raise UserError(f"--token-file {printable(str(path))} line {n}: expected 'operator TOKEN' or 'viewer TOKEN'")
        role, token = parts
        if len(token) < MIN_TOKEN_CHARS or not token.isascii() or not token.isprintable():
            raise UserError(f"--token-file {printable(str(path))} line {n}: a token is at least {MIN_TOKEN_CHARS} "
                            "printable ASCII characters (e.g. `openssl rand -hex 16`)")
        if any(c.token == token for c in creds):
            raise UserError(f"--token-file {printable(str(path))} line {n}: the same token twice")
        creds.append(Credential(role, token))
    if not creds:
        raise UserError(f"--token-file {printable(str(path))}: no token in it")
    return creds


def role_of(creds: list[Credential], token: str | None) -> str | None:
    """The role a presented token grants (every credential compared in constant time), None if none."""
    found = None
    if token is None:
        return None
    for c in creds:
        if hmac.compare_digest(c.token.encode(), token.encode("utf-8", "replace")):
            found = c.role
    return found


def presented_token(path: str, headers: Any) -> str | None:
    """`Authorization: Bearer TOKEN`, else `?token=TOKEN` (browsers cannot set headers on a WebSocket)."""
    auth = headers.get("Authorization")
    if auth:
        scheme, _, value = auth.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    values = parse_qs(urlsplit(path).query).get("token")
    return values[0] if values else None


class _Bucket:
    """A token bucket for one connection's frames."""

    def __init__(self, rate: float, burst: int):
        self.rate, self.burst = rate, float(burst)
        self.tokens, self.t = float(burst), time.monotonic()

    def take(self) -> bool:
        t = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (t - self.t) * self.rate)
        self.t = t
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class AuthFront:
    """The listening side of the Foxglove server when credentials are configured (the module says how)."""

    def __init__(self, report: Callable[[str, str, str], None], creds: list[Credential], host: str, port: int,
                 backend_port: int, secret: str):
        try:
            import websockets  # noqa: F401
        except ImportError:
            raise UserError("--token-file needs the websockets package: pip install 'websockets>=13'") from None
        self.report = report  # (source, kind, detail): the gate's reject, through the control connection
        self.creds = creds
        self.backend = f"ws://127.0.0.1:{backend_port}"
        self.secret = secret
        self.connections = {role: 0 for role in ROLES}
        self.dropped: dict[str, int] = {}  # what the front itself dropped, by kind (also in the gate's counters)
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        started = threading.Event()
        failure: list[BaseException] = []

        async def start() -> None:
            from websockets.asyncio.server import serve

            self._server = await serve(self._handle, host, port, process_response=self._check,
                                       subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                                       max_size=MAX_FRAME_BYTES, max_queue=16, ping_interval=None,
                                       compression=None)

        def run() -> None:
            asyncio.set_event_loop(self._loop)
            try:
                self._loop.run_until_complete(start())
            except BaseException as exc:  # noqa: BLE001 - reported to the starting thread
                failure.append(exc)
                started.set()
                return
            started.set()
            self._loop.run_forever()

        self._thread = threading.Thread(target=run, name="foxglove-front", daemon=True)
        self._thread.start()
        started.wait(30)
        if failure:
            raise UserError(f"--foxglove-port {port}: cannot listen on {host}:{port} ({failure[0]})")
        assert self._server is not None
        self.port: int = next(iter(self._server.sockets)).getsockname()[1]

    @staticmethod
    def new_secret() -> str:
        """The per-process secret of the session hello."""
        return secrets.token_hex(32)

    # -- the upgrade ---------------------------------------------------------------------------------------
    def _refuse(self, connection: ServerConnection, kind: str, status: int, detail: str) -> Response:
        peer = self._peer(connection)
        self.report(f"front:{peer}", kind, detail)  # the event, and (gate.SECURITY_KINDS) the line
        self.dropped[kind] = self.dropped.get(kind, 0) + 1
        return connection.respond(status, f"{detail}\n")

    @staticmethod
    def _peer(connection: ServerConnection) -> str:
        addr = connection.remote_address
        return f"{addr[0]}:{addr[1]}" if isinstance(addr, tuple) else str(addr)

    def _check(self, connection: ServerConnection, request: Request, response: Response) -> Response | None:
        """After websockets accepted the upgrade (and before it answers): the token, the role's places."""
        if response.status_code != 101:  # not a WebSocket upgrade at all: websockets' own answer stands
            return None
        token = presented_token(request.path, request.headers)
        role = role_of(self.creds, token)
        if role is None:
            return self._refuse(connection, "unauthorized", 401,
                                "no token" if token is None else "unknown token")
        if self.connections[role] >= MAX_CONNECTIONS[role]:
            return self._refuse(connection, "too_many_connections", 503,
                                f"{MAX_CONNECTIONS[role]} {role} connections already")
        self.connections[role] += 1  # here, in the loop's one thread: the next upgrade sees it
        connection.dyret_role = role  # type: ignore[attr-defined]  # read back in _handle
        return None

    # -- the relay -------------------------------------------------------------------------------------------
    async def _handle(self, client: ServerConnection) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        role = getattr(client, "dyret_role", VIEWER)
        try:
            async with connect(self.backend, subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                               max_size=None, ping_interval=None, compression=None) as backend:
                hello = {"op": "advertise", "channels": [{
                    "id": HELLO_CHANNEL, "topic": f"/dyret/_session/{self.secret}/{role}", "encoding": "json",
                    "schemaName": ""}]}
                await backend.send(json.dumps(hello))
                down = asyncio.ensure_future(self._down(backend, client))
                try:
                    await self._up(client, backend, role)
                except ConnectionClosed as exc:
                    if exc.sent is not None and exc.sent.code == 1009:  # websockets closed it: max_size
                        self._drop(self._peer(client), "oversized_frame", f"a frame over {MAX_FRAME_BYTES} bytes")
                finally:
                    down.cancel()
        except Exception:  # noqa: BLE001 - one client's broken connection is that client's
            pass
        finally:
            self.connections[role] -= 1

    async def _down(self, backend: ClientConnection, client: ServerConnection) -> None:
        """Server to client: a client that reads slowly blocks only its own relay (the SDK then drops its
        data-plane messages, as for any slow client)."""
        from websockets.exceptions import ConnectionClosed

        sock = client.transport.get_extra_info("socket")
        if sock is not None:  # what the kernel holds for one client is bounded too (a few ticks of data)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        try:
            async for msg in backend:
                try:
                    await asyncio.wait_for(client.send(msg), SLOW_READER_S)
                except TimeoutError:
                    self._drop(self._peer(client), "slow_reader",
                               f"not reading for {SLOW_READER_S:g} s: disconnected")
                    client.transport.abort()  # its buffers go with it; the robot's process never waited on it
                    # ... and so does its backend connection: closing that politely waits for the SDK's reply
                    # behind the data queued for this client, which nobody reads now (10 s, the close
                    # timeout, during which the client's place stayed taken)
                    backend.transport.abort()
                    return
            await client.close()
        except ConnectionClosed:
            return

    def _drop(self, peer: str, kind: str, detail: str) -> None:
        self.dropped[kind] = self.dropped.get(kind, 0) + 1
        self.report(f"front:{peer}", kind, detail)

    async def _up(self, client: ServerConnection, backend: ClientConnection, role: str) -> None:
        """Client to server, with this connection's quotas (the module says which)."""
        peer = self._peer(client)
        bucket = _Bucket(MAX_FRAMES_PER_S, FRAME_BURST)
        estops: set[int] = set()
        channels: set[int] = set()
        subscriptions: set[int] = set()
        over = 0
        async for msg in client:
            if isinstance(msg, bytes) and len(msg) >= _CLIENT_DATA.size and msg[0] == 1:
                if role != OPERATOR:
                    self._drop(peer, "forbidden", "a viewer sent data")
                    continue
                if _CLIENT_DATA.unpack_from(msg)[1] in estops:  # an e-stop: no quota, no delay
                    await backend.send(msg)
                    continue
            if not bucket.take():
                self._drop(peer, "rate_limited", f"more than {MAX_FRAMES_PER_S:g} frames/s")
                over += 1
                if over % THROTTLE_EVERY == 0:  # a flood: stop reading it a while (TCP slows the sender)
                    await asyncio.sleep(THROTTLE_S)
                continue
            if isinstance(msg, bytes):
                await backend.send(msg)
                continue
            out = self._text(peer, msg, role, estops, channels, subscriptions)
            if out is not None:
                await backend.send(out)

    def _text(self, peer: str, msg: str, role: str, estops: set[int], channels: set[int],
              subscriptions: set[int]) -> str | None:
        """A client's JSON operation as it goes to the server (trimmed to its quotas), or None to drop it."""
        try:
            doc = json.loads(msg)
            op = doc.get("op") if isinstance(doc, dict) else None
        except (ValueError, RecursionError):
            return msg  # the SDK answers garbage with a status message, as without the front
        if op == "advertise":
            if role != OPERATOR:
                self._drop(peer, "forbidden", "a viewer advertised a channel")
                return None
            kept = []
            for ch in doc.get("channels", []) if isinstance(doc.get("channels"), list) else []:
                cid = ch.get("id") if isinstance(ch, dict) else None
                if not isinstance(cid, int) or cid == HELLO_CHANNEL:
                    continue
                if ch.get("topic") == topics.ESTOP:
                    if len(estops) < 4:
                        estops.add(cid)
                        kept.append(ch)
                elif cid in channels or len(channels) < MAX_CHANNELS:
                    channels.add(cid)
                    kept.append(ch)
                else:
                    self._drop(peer, "too_many_channels", f"{MAX_CHANNELS} advertised by this connection")
            if not kept:
                return None
            doc["channels"] = kept
            return json.dumps(doc)
        if op == "unadvertise" and isinstance(doc.get("channelIds"), list):
            ids = [i for i in doc["channelIds"] if i != HELLO_CHANNEL]
            for i in ids:
                estops.discard(i)
                channels.discard(i)
            doc["channelIds"] = ids
            return json.dumps(doc)
        if op == "subscribe" and isinstance(doc.get("subscriptions"), list):
            kept = []
            for sub in doc["subscriptions"]:
                sid = sub.get("id") if isinstance(sub, dict) else None
                if not isinstance(sid, int):
                    continue  # not a subscription (the SDK would refuse it): it takes no place
                if sid in subscriptions or len(subscriptions) < MAX_SUBSCRIPTIONS:
                    subscriptions.add(sid)
                    kept.append(sub)
                else:
                    self._drop(peer, "too_many_subscriptions", f"{MAX_SUBSCRIPTIONS} by this connection")
            if not kept:
                return None
            doc["subscriptions"] = kept
            return json.dumps(doc)
        if op == "unsubscribe" and isinstance(doc.get("subscriptionIds"), list):
            for i in doc["subscriptionIds"]:
                subscriptions.discard(i)
        return msg

    def close(self) -> None:
        """Stop listening and close every client's connection."""
        async def stop() -> None:
            if self._server is not None:
                self._server.close()
                await self._server.wait_closed()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(stop(), self._loop).result(timeout=10)
            self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)



class _Reports:
    """The front process's refusals, counted here and sent to the robot's process every REPORT_PERIOD_S on
    a control connection of its own (session role `front`, topic `foxglove_link.FRONT_TOPIC`): one message a
    tenth of a second whatever the flood, so the counters and events stay the gate's."""

    def __init__(self, backend: str, secret: str):
        from websockets.sync.client import connect

        from dyretkit.remote.foxglove_link import FRONT_TOPIC, SESSION_PREFIX

        self._lock = threading.Lock()
        self._pending: dict[tuple[str, str], list] = {}  # (source, kind) -> [count, first detail]
        self.ws = connect(backend, subprotocols=[SUBPROTOCOL], max_size=None)  # type: ignore[list-item]
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": HELLO_CHANNEL, "topic": f"{SESSION_PREFIX}{secret}/front", "encoding": "json", "schemaName": ""},
            {"id": 1, "topic": FRONT_TOPIC, "encoding": "json", "schemaName": ""}]}))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="front-reports", daemon=True)
        self._thread.start()

    def report(self, source: str, kind: str, detail: str) -> None:
        with self._lock:
            entry = self._pending.setdefault((source, kind), [0, detail])
            entry[0] += 1

    def _run(self) -> None:
        while not self._stop.wait(REPORT_PERIOD_S):
            self.flush()

    def flush(self) -> None:
        with self._lock:
            batch, self._pending = self._pending, {}
        if batch:
            rows = [[source, kind, detail, n] for (source, kind), (n, detail) in batch.items()]
            self.ws.send(_CLIENT_DATA.pack(1, 1) + json.dumps(rows).encode())

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.flush()
        self.ws.close()


def main() -> int:
    """`python -m dyretkit.remote.front`, started by `dyret serve`: its settings and secrets arrive on stdin
    (one JSON line, never in the arguments, which `ps` shows); it prints `ready PORT` or `error: ...`, and
    runs until its stdin closes (the server stopping, or dying)."""
    import sys

    cfg = json.loads(sys.stdin.readline())
    creds = [Credential(role, token) for role, token in cfg["creds"]]
    try:
        reports = _Reports(f"ws://127.0.0.1:{cfg['backend_port']}", cfg["secret"])
    except OSError as exc:
        print(f"error: cannot reach the Foxglove server ({exc})", flush=True)
        return 2
    try:
        front = AuthFront(reports.report, creds, cfg["host"], cfg["port"], cfg["backend_port"], cfg["secret"])
    except UserError as exc:
        reports.close()  # its hello made this process the front: a front that failed must not stay one
        print(f"error: {exc}", flush=True)
        return 2
    print(f"ready {front.port}", flush=True)
    sys.stdin.read()
    front.close()
    reports.close()
    return 0


class FrontProcess:
    """The front in a process of its own (docs/decisions/0001-remote-credentials.md): a flood is parsed and
    dropped there, on its own interpreter lock, and never competes with the control loop for the robot
    process's."""

    def __init__(self, creds: list[Credential], host: str, port: int, backend_port: int, secret: str):
        import os
        import subprocess
        import sys

        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen([sys.executable, "-m", "dyretkit.remote.front"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps({"creds": [[c.role, c.token] for c in creds], "host": host, "port": port,
                                          "backend_port": backend_port, "secret": secret}) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline().strip()
        if not line.startswith("ready "):
            self.close()
            raise UserError(line.removeprefix("error: ") if line else "the authenticating front did not start")
        self.port = int(line.split()[1])

    def close(self) -> None:
        """Close its stdin (it stops listening and exits); kill it if it does not."""
        import subprocess

        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()


if __name__ == "__main__":
    raise SystemExit(main())
