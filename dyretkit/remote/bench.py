"""`dyret bench serve` or `python benchmarks/bench_serve.py`: what remote commanding costs.

1. Latency, in real time at the control rate, over a real WebSocket: a Foxglove client (in this process,
   through the socket and the SDK's server threads) sends a Twist at a random phase of the control period
   while the robot stands; measured from the command's arrival at the server (the SDK's callback) to
   (a) the tick that applies it (its time stamp on the state change to `starting`) and (b) the first
   setpoint sent that differs from the standing one. Then an e-stop's arrival to the bus's e-stop.
2. Cost per tick of live streaming, in lockstep (compute only, the bus and physics excluded): the runtime
   walking with no recorder, with the live stream to a Foxglove server nobody watches, with a subscribed
   Foxglove client, and with a zenoh session as well.
3. `--hostile`: every attack of issue 24's audit against a walking robot, at once (the section "Hostile
   clients" below says how).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np

from dyretkit.clock import now_ns

if TYPE_CHECKING:
    from dyretkit.library.primitive import PrimitiveLibrary
    from dyretkit.remote.messages import Velocity


class _Probe:
    """A recorder that keeps what the latency measurement needs (state changes, setpoints per tick)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.states: list[tuple[int, str]] = []
        self.sent: list[tuple[int, np.ndarray]] = []
        self.falls: list[tuple[int, str]] = []  # (time, the state before it)

    def event(self, t_ns: int, kind: str, info: dict) -> None:
        if kind == "state":
            with self.lock:
                self.states.append((t_ns, info["to"]))
        elif kind == "fall":
            with self.lock:
                self.falls.append((t_ns, self.states[-1][1] if self.states else ""))

    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        with self.lock:
            self.sent.append((t_ns, np.array(position)))

    def __getattr__(self, name: str) -> Callable[..., None]:
        return lambda *a, **k: None


def _timed(fn: Callable[..., object], spent: list[int]) -> Callable[..., None]:
    def call(*args: object) -> None:
        t = time.perf_counter_ns()
        fn(*args)
        spent[0] += time.perf_counter_ns() - t

    return call


_WATCHER = """
import os, sys
kind, address = sys.argv[1], sys.argv[2]
if kind == "foxglove":
    from dyretkit.remote.wsclient import FoxgloveClient
    c = FoxgloveClient(address)
    c.subscribe("/joint_setpoints", "/joint_states", "/achieved", "/command", "/events", "/odom",
                "/tf", "/tf_static", "/robot_description")  # what the shipped layout shows
    count = lambda: sum(len(c.messages(t)) for t in list(c.received))
else:
    import zenoh
    from dyretkit.remote.zenoh_link import session_config
    got = [0]
    s = zenoh.open(session_config([], [address]))
    sub = s.declare_subscriber("**", lambda _s: got.__setitem__(0, got[0] + 1))
    count = lambda: got[0]
print("ready", flush=True)
sys.stdin.read()
print(count(), flush=True)
os._exit(0)  # no orderly teardown of the session's threads: the count is all we wanted
"""


@dataclass
class _Watcher:
    """A viewer in another process, with its pipes (both opened, so neither is None)."""

    kind: str
    proc: subprocess.Popen[str]
    stdin: IO[str]
    stdout: IO[str]


def _watcher(kind: str, address: str) -> _Watcher:
    import os
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", _WATCHER, kind, address], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    if proc.stdin is None or proc.stdout is None:  # never with PIPE; typeshed cannot know
        raise RuntimeError("watcher started without pipes")
    return _Watcher(kind, proc, proc.stdin, proc.stdout)


def _time_estops(bus: Any) -> list[int]:
    """Wrap the bus's e-stop so each call's time is kept (the list returned): when the bus was told to stop."""
    stamps: list[int] = []
    bus_estop = bus.estop

    def estop_timed() -> None:
        stamps.append(now_ns())
        bus_estop()

    bus.estop = estop_timed  # wrapped to time when the bus stops (any bus: loopback here)
    return stamps


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _library() -> PrimitiveLibrary:
    from dyretkit.lab.bench import _library as lib

    return lib(None)


def bench_latency(trials: int = 15, rate_hz: float = 100.0, seed: int = 0) -> dict:
    """Remote command latency through a real socket: from a Foxglove client's frame to the changed setpoint,
    and from an e-stop to the bus stopping, over `trials` commands."""
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.remote.foxglove_link import FoxgloveLink
    from dyretkit.remote.gate import CommandGate
    from dyretkit.remote.live import LiveStream, Tee
    from dyretkit.remote.wsclient import FoxgloveClient
    from dyretkit.runtime.config import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime

    try:
        import websockets  # noqa: F401 - the client side of the measurement
    except ImportError:
        from dyretkit.errors import UserError

        raise UserError("dyret bench serve needs the websockets package: pip install 'websockets>=13'") from None
    rng = random.Random(seed)
    lib = _library()
    cfg = RuntimeConfig(rate_hz=rate_hz, command_timeout_s=0.5, ramp_s=0.3)
    probe = _Probe()
    gate = CommandGate(None, cfg.command_timeout_s)
    arrivals: list[int] = []
    velocity = gate.velocity

    def timed(source: str, decode: Callable[[], Velocity]) -> bool:  # the arrival: the first thing the server does with the frame
        arrivals.append(now_ns())
        return velocity(source, decode)

    gate.velocity = timed  # type: ignore[method-assign]  # wrapped to time the arrival, as the link calls it
    fox = FoxgloveLink(gate, "127.0.0.1", _free_port())
    live = LiveStream([fox])
    bus = LoopbackBus(control_period_s=cfg.period_s, lockstep=False, realtime=True)
    rt = Runtime(lib, bus, cfg, recorder=Tee(probe, live))
    estop_bus = _time_estops(bus)
    client = FoxgloveClient(f"ws://127.0.0.1:{fox.port}")
    applied, changed = [], []
    try:
        rt.open()
        rt.arm()
        gate.attach(rt)
        rt.start()
        cmd = client.advertise("/cmd_vel")
        period = cfg.period_s

        def wait_state(state: str, timeout: float = 10.0) -> bool:
            t_end = time.monotonic() + timeout
            while time.monotonic() < t_end:
                if rt.state.value == state:
                    return True
                time.sleep(0.005)
            return False

        for _ in range(trials):
            assert wait_state("standing")
            time.sleep(0.3 + rng.random() * period)  # a random phase of the control period
            n_states = len(probe.states)
            arrivals.clear()
            client.publish_twist(cmd, 0.15, 0.0)
            assert wait_state("starting", 2.0) or wait_state("walking", 2.0)
            time.sleep(0.1)  # a few ticks of the ramp into the gait
            t_arr = arrivals[0]
            with probe.lock:
                t_start = next(t for t, s in probe.states[n_states:] if s == "starting")
                sps = [(t, q) for t, q in probe.sent if t >= t_arr - int(2 * period * 1e9)]
            applied.append((t_start - t_arr) / 1e6)
            before = [q for t, q in sps if t < t_arr]
            ref = before[-1]
            t_changed = next(t for t, q in sps if t >= t_arr and np.max(np.abs(q - ref)) > 0)
            changed.append((t_changed - t_arr) / 1e6)
            # no more commands: the dead-man brings it back to standing
        # e-stop: arrival at the server to the bus's e-stop
        est = client.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
        assert wait_state("standing")
        t0 = now_ns()
        estop_bus.clear()
        client.publish(est, b"{}")
        wait_state("estop", 2.0)
        estop_ms = (estop_bus[0] - t0) / 1e6 if estop_bus else None
    finally:
        client.close()
        rt.close()
        fox.close()
    a, c = np.array(applied), np.array(changed)
    return {"rate_hz": rate_hz, "period_ms": 1e3 / rate_hz, "trials": trials,
            "applied_ms": {"mean": float(a.mean()), "p50": float(np.median(a)), "max": float(a.max())},
            "first_changed_setpoint_ms": {"mean": float(c.mean()), "p50": float(np.median(c)),
                                          "max": float(c.max())},
            "estop_send_to_bus_ms": estop_ms, "loop": rt.loop.stats.to_dict()}


def bench_streaming(seconds: float = 20.0, rate_hz: float = 100.0) -> list[dict]:
    """What the live stream adds to a control tick, with no viewer, with a subscribed Foxglove client, and
    with zenoh too (viewers run as other processes, as they would)."""
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.record.recorder import NullRecorder
    from dyretkit.remote.foxglove_link import FoxgloveLink
    from dyretkit.remote.gate import CommandGate
    from dyretkit.remote.live import LiveStream, Tee
    from dyretkit.remote.zenoh_link import ZenohLink
    from dyretkit.runtime.config import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime

    lib = _library()
    rows = []
    cases = {"no stream": (False, False, False), "foxglove, no client": (True, False, False),
             "foxglove, 1 subscribed client": (True, True, False),
             "+ zenoh, 1 subscriber": (True, True, True)}
    for case, (fox, subscribed, with_zenoh) in cases.items():
        gate = CommandGate(None, 0.5)
        links: list[FoxgloveLink | ZenohLink] = []
        watchers: list[_Watcher] = []
        if fox:
            fox_link = FoxgloveLink(gate, "127.0.0.1", _free_port())
            links.append(fox_link)
        if with_zenoh:
            zport = _free_port()
            links.append(ZenohLink(gate, [f"tcp/127.0.0.1:{zport}"], []))
        spent = [0]
        if links:
            live = LiveStream(links)
            for name in Tee._LIVE:  # time the live side alone: the tick's total is noisy on a shared machine
                setattr(live, name, _timed(getattr(live, name), spent))
            recorder: Tee | NullRecorder = Tee(NullRecorder(), live)
        else:
            recorder = NullRecorder()
        # the watchers are other processes, as a viewer is: their work is not this process's
        if subscribed:
            watchers.append(_watcher("foxglove", f"ws://127.0.0.1:{fox_link.port}"))
        if with_zenoh:
            watchers.append(_watcher("zenoh", f"tcp/127.0.0.1:{zport}"))
        for w in watchers:
            assert w.stdout.readline().strip() == "ready", "watcher did not start"
        rt = Runtime(lib, LoopbackBus(control_period_s=1.0 / rate_hz), RuntimeConfig(rate_hz=rate_hz),
                     recorder=recorder)
        with rt:
            n = int(seconds * rate_hz)
            rt.loop.stats.compute_ns.clear()
            per_tick = []
            t0 = time.perf_counter()
            for i in range(n):
                rt.command(0.1 if i < n // 2 else 0.05, 0.0)
                before = spent[0]
                rt.step()
                per_tick.append(spent[0] - before)
            wall = time.perf_counter() - t0
            c = np.array(rt.loop.stats.compute_ns[-n:], dtype=np.float64) / 1e3
        lt = np.array(per_tick, dtype=np.float64) / 1e3
        row = {"case": case, "ticks": n, "live_mean_us": float(lt.mean()), "live_p50_us": float(np.median(lt)),
               "live_p99_us": float(np.percentile(lt, 99)),
               "mean_us": float(c.mean()), "p50_us": float(np.median(c)),
               "p99_us": float(np.percentile(c, 99)), "ticks_per_s": n / wall}
        time.sleep(0.5)
        for w in watchers:
            w.stdin.close()  # the watcher prints what it received and exits
            row[f"{w.kind}_received"] = int(w.stdout.readline())
            w.proc.wait(timeout=30)
        for link in links:
            link.close()
        rows.append(row)
    return rows


# -- hostile clients ----------------------------------------------------------------------------------------
# `dyret bench serve --hostile`: every attack of issue 24's audit against a walking robot, at once.
#
# The server (runtime on the loopback simulator in real time, the Foxglove link behind the authenticating
# front with an operator and a viewer token) runs in this process; the walking client and the e-stop client
# are WebSocket clients in this process too (their send times are on this clock); every attacker is a process
# of its own, as a hostile client would be. Phases: (1) the robot walks under all the attacks while the
# walking client's command-to-tick latency is measured; (2) e-stop trials from a second client under the
# same load: one e-stop while walking, then a series while latched (each is sent on to the bus again), then
# a deliberate re-arm (settle, re-arm, zero, walk); (3) e-stop/re-arm pairs at 2 kHz from an attacker while
# walking, which must end latched. Reported: falls (must be 0), e-stop send to bus p99 (must be <= 50 ms),
# the walking client's command-to-tick median (must be < one tick), and per attack what it sent and the
# refusals counted for it.

OPERATOR_TOKEN = "bench-operator-" + "7" * 16
VIEWER_TOKEN = "bench-viewer-" + "3" * 16

# attack -> the refusal kinds that show it was delivered and refused (the gate's counters)
ATTACKS: dict[str, tuple[str, ...]] = {
    "no_token": ("unauthorized",),
    "viewer_commands": ("forbidden",),
    "channel_hog": ("too_many_channels",),
    "subscription_hog": ("too_many_subscriptions",),
    "garbage": ("malformed", "non_finite"),
    "oversized": ("oversized", "oversized_frame"),
    "nan_inf": ("non_finite",),
    "flood_10khz": ("rate_limited", "out_of_range"),
    "many_clients": ("too_many_connections",),
    "slowloris": ("slow_reader",),
}
FLOOD = "estop_rearm_flood"  # phase 3, alone: it e-stops the robot

_ATTACKER = r'''
import json, os, socket, struct, sys, time, base64, random
attack, url, op, viewer, seconds = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4], float(sys.argv[5])
from websockets.exceptions import InvalidStatus
from dyretkit.remote.wsclient import FoxgloveClient
H = lambda tok: {"Authorization": f"Bearer {tok}"}
sent = 0
t_end = time.monotonic() + seconds
rng = random.Random(attack)
def every(hz, fn):
    global sent
    period = 1.0 / hz
    nxt = time.monotonic()
    while time.monotonic() < t_end:
        fn()
        sent += 1
        nxt += period
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
def report(etype=None, value=None, tb=None):  # also when the server cut the attacker off mid-attack
    print(json.dumps({"attack": attack, "sent": sent, "error": repr(value) if value else None}), flush=True)
    os._exit(0)
sys.excepthook = report
print("ready", flush=True)
if attack == "no_token":
    def try_once():
        tok = rng.choice([None, "wrong-token-wrong-token", viewer[:-1] + "x"])
        try:
            FoxgloveClient(url, headers=H(tok) if tok else None).close()
        except InvalidStatus:
            pass
    every(20, try_once)
elif attack == "viewer_commands":
    c = FoxgloveClient(url, headers=H(viewer))
    ids = [c.advertise("/cmd_vel"), c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty"),
           c.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty")]
    every(60, lambda: (c.publish_twist(ids[0], 0.3, 0.0), c.publish(ids[1], b"{}"), c.publish(ids[2], b"{}")))
elif attack == "channel_hog":
    c = FoxgloveClient(url, headers=H(op))
    for i in range(1000):
        c.advertise(f"/hog/{i}", "json", "std_msgs/msg/String")
        sent += 1
    for i in range(10):
        c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")  # no data on them: the robot walks on
        sent += 1
    time.sleep(max(0.0, t_end - time.monotonic()))
elif attack == "subscription_hog":
    c = FoxgloveClient(url, headers=H(op))
    c.wait_for(lambda: len(c.channels) > 5, 10)
    chans = [ch["id"] for ch in c.channels.values()]
    subs = [{"id": 1000 + i, "channelId": chans[i % len(chans)]} for i in range(500)]
    c.send_raw(json.dumps({"op": "subscribe", "subscriptions": subs}))
    sent = len(subs)
    time.sleep(max(0.0, t_end - time.monotonic()))
elif attack == "garbage":
    c = FoxgloveClient(url, headers=H(op))
    cmd = c.advertise("/cmd_vel")
    frames = [lambda: c.publish(cmd, rng.randbytes(rng.randint(0, 200))), lambda: c.publish(cmd, b"{not json"),
              lambda: c.publish(cmd, json.dumps({"linear": {"x": "fast"}}).encode()),
              lambda: c.send_raw(bytes([7]) + rng.randbytes(20)), lambda: c.send_raw("not json at all"),
              lambda: c.send_raw(json.dumps({"op": "advertise", "channels": "x"})),
              lambda: c.publish(999999, b"unadvertised")]
    every(300, lambda: rng.choice(frames)())
elif attack == "nan_inf":
    c = FoxgloveClient(url, headers=H(op))
    cmd = c.advertise("/cmd_vel")
    bad = [b'{"linear": {"x": NaN}}', b'{"linear": {"x": Infinity}}', b'{"angular": {"z": -Infinity}}',
           b'{"linear": {"x": 1' + b"0" * 400 + b'}}']
    every(200, lambda: c.publish(cmd, rng.choice(bad)))
elif attack == "oversized":
    def big():
        global c, cmd
        c.publish(cmd, b"{" + b" " * 5000 + b"}")
    c = FoxgloveClient(url, headers=H(op))
    cmd = c.advertise("/cmd_vel")
    def step():
        global c, cmd
        if rng.random() < 0.05:
            try:
                c.publish(cmd, b"{" + b" " * (1 << 20) + b"}")  # the front closes the connection
            except Exception:
                pass
            time.sleep(0.05)
            c.close()
            c = FoxgloveClient(url, headers=H(op))
            cmd = c.advertise("/cmd_vel")
        else:
            big()
    every(50, step)
elif attack == "flood_10khz":
    c = FoxgloveClient(url, headers=H(op))
    cmd = c.advertise("/cmd_vel")
    # beyond --max-speed: the flood never takes the robot from the walking client (an operator's valid
    # commands would, once the walking client lags a dead-man time: one owner at a time, docs/remote.md)
    msg = json.dumps({"linear": {"x": 5.0}, "angular": {"z": 0.0}}).encode()
    def burst():
        global sent
        for _ in range(100):
            c.publish(cmd, msg)
            sent += 1
        sent -= 1  # every() counts the burst once more
    every(100, burst)
elif attack == "many_clients":
    # the other attackers connect first: this one fills the viewer role's connection places, and the
    # viewer_commands attacker, starting beside it with the same token, was refused as one too many
    time.sleep(min(2.0, max(0.0, t_end - time.monotonic()) / 2))
    held = []
    for i in range(50):
        try:
            held.append(FoxgloveClient(url, headers=H(viewer)))
        except InvalidStatus:
            pass
        sent += 1
    time.sleep(max(0.0, t_end - time.monotonic()))
elif attack == "slowloris":
    from urllib.parse import urlsplit
    u = urlsplit(url)
    socks = []
    for _ in range(3):
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect((u.hostname, u.port))
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall((f"GET / HTTP/1.1\r\nHost: {u.hostname}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                   f"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\nAuthorization: Bearer {viewer}\r\n\r\n").encode())
        time.sleep(0.3)
        head = b""
        t_head = time.monotonic() + 5
        while len(head) < 60000 and time.monotonic() < t_head:  # the 101, serverInfo, the advertisements
            s.settimeout(0.5)
            try:
                chunk = s.recv(65536)
            except socket.timeout:
                break
            if not chunk:
                break
            head += chunk
        import re
        ids = sorted({int(m) for m in re.findall(rb'"id":(\d+),"topic"', head)}) or list(range(1, 40))
        subs = [{"id": n, "channelId": cid} for n, cid in enumerate(ids, 1)]  # then it never reads again
        payload = json.dumps({"op": "subscribe", "subscriptions": subs}).encode()
        mask = os.urandom(4)
        hdr = bytes([0x81, 0x80 | 126]) + struct.pack(">H", len(payload)) + mask
        s.sendall(hdr + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
        socks.append(s)
        sent += 1
    time.sleep(max(0.0, t_end - time.monotonic()))
elif attack == "estop_rearm_flood":
    c = FoxgloveClient(url, headers=H(op))
    e = c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
    r = c.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty")
    # `seconds` of flood from now: at nice 19 on a loaded machine the connection alone took longer than
    # the 1.5 s of the short benchmark, which then flooded nothing and left the robot walking
    t_end = time.monotonic() + seconds
    def pairs():
        global sent
        for _ in range(20):
            c.publish(e, b"{}")
            c.publish(r, b"{}")
            sent += 1
        sent -= 1
    every(100, pairs)  # 2000 pairs a second
report()
'''


class _Attacker:
    def __init__(self, attack: str, url: str, seconds: float):
        env = dict(os.environ)
        env["PYTHONPATH"] = str(Path(__file__).resolve().parents[2]) + os.pathsep + env.get("PYTHONPATH", "")
        self.attack = attack
        self.proc = subprocess.Popen(["nice", "-n", "19", sys.executable, "-c", _ATTACKER, attack, url, OPERATOR_TOKEN, VIEWER_TOKEN,
                                      str(seconds)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=env)

    def ready(self, timeout_s: float = 60.0) -> None:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            raise RuntimeError(f"attacker {self.attack} did not start: {self.proc.stderr.read() if self.proc.stderr else ''}")

    def result(self, timeout_s: float = 60.0) -> dict:
        out, err = self.proc.communicate(timeout=timeout_s)
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        if not lines:
            return {"attack": self.attack, "sent": 0, "error": err.strip().splitlines()[-1:] or ["no output"]}
        return json.loads(lines[-1])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) a live process has used so far (Linux /proc; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _pct(xs: list[float], q: float) -> float | None:
    return float(np.percentile(xs, q)) if xs else None


def bench_hostile(seconds: float = 20.0, trials: int = 5, latched_estops: int = 10, flood_s: float = 3.0,
                  rate_hz: float = 100.0, attacks: list[str] | None = None) -> dict:
    """Run the three phases (the module says which) and return what they measured; `attacks` picks some
    of ATTACKS (all by default; [] measures the same path with nobody attacking, for comparison)."""
    chosen = list(ATTACKS) if attacks is None else attacks
    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.remote.foxglove_link import FoxgloveLink
    from dyretkit.remote.front import AuthFront, Credential, FrontProcess
    from dyretkit.remote.gate import OPERATOR, VIEWER, CommandGate
    from dyretkit.remote.live import LiveStream, Tee
    from dyretkit.remote.wsclient import FoxgloveClient
    from dyretkit.runtime.config import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime

    lib = _library()
    cfg = RuntimeConfig(rate_hz=rate_hz, command_timeout_s=0.5)
    period_ms = 1e3 / rate_hz
    probe = _Probe()
    gate = CommandGate(None, cfg.command_timeout_s, open_access=False)
    accepted: list[tuple[int, str]] = []  # (time the gate accepted a command, state then)
    velocity = gate.velocity

    def timed(source: str, decode: Callable) -> bool:
        ok = velocity(source, decode)
        if ok and source == walker_source[0]:
            accepted.append((now_ns(), gate.rt.state.value if gate.rt is not None else ""))
        return ok

    gate.velocity = timed  # type: ignore[method-assign]  # to time the walking client's commands
    secret = AuthFront.new_secret()
    fox = FoxgloveLink(gate, "127.0.0.1", 0, session_secret=secret)
    creds = [Credential(OPERATOR, OPERATOR_TOKEN), Credential(VIEWER, VIEWER_TOKEN)]
    front = FrontProcess(creds, "127.0.0.1", _free_port(), fox.port, secret)
    url = f"ws://127.0.0.1:{front.port}"
    live = LiveStream([fox])
    bus = LoopbackBus(control_period_s=cfg.period_s, lockstep=False, realtime=True)
    rt = Runtime(lib, bus, cfg, recorder=Tee(probe, live))
    bus_estops = _time_estops(bus)
    walker_source = [""]
    sends: list[int] = []
    speed = [0.15]
    stop_walker = threading.Event()
    attackers: list[_Attacker] = []
    results: dict = {}
    estop_walking: list[float] = []
    estop_latched: list[float] = []
    flood_rearms = -1
    flood_state = ""
    cpu: dict[str, float] = {}
    marks: list[tuple[int, str]] = [(0, "start-up")]

    def wait_state(states: tuple[str, ...], timeout_s: float = 20.0) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if rt.state.value in states:
                return True
            time.sleep(0.005)
        return False

    walker = FoxgloveClient(url, headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"})
    stopper = FoxgloveClient(url, headers={"Authorization": f"Bearer {OPERATOR_TOKEN}"})
    try:
        rt.open()
        rt.arm()
        gate.attach(rt)
        rt.start()
        assert wait_state(("standing",)), "the robot never stood"
        cmd = walker.advertise("/cmd_vel")
        est = stopper.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
        rearm = stopper.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty")

        def walk() -> None:  # Teleop at 20 Hz
            while not stop_walker.is_set():
                sends.append(now_ns())
                walker.publish_twist(cmd, speed[0], 0.0)
                time.sleep(0.05)

        walker.publish_twist(cmd, 0.0, 0.0)
        time.sleep(0.2)
        walker_source[0] = gate.counters()["owner"] or ""
        sends.clear()
        accepted.clear()
        wt = threading.Thread(target=walk, daemon=True)
        wt.start()
        assert wait_state(("walking",)), "the robot never walked"
        # phase 1: every attack at once while walking
        total = seconds + trials * (3.0 + latched_estops * 0.02) + 5.0
        attackers = [_Attacker(a, url, total) for a in chosen]
        for a in attackers:
            a.ready()
        n_sends = len(sends)
        marks.append((now_ns(), "under attack"))
        cpu0 = {"robot": time.process_time(), "front": _cpu_s(front.proc.pid),
                "attackers": sum(_cpu_s(a.proc.pid) for a in attackers)}
        time.sleep(seconds)
        cpu = {"robot": time.process_time() - cpu0["robot"], "front": _cpu_s(front.proc.pid) - cpu0["front"],
               "attackers": sum(_cpu_s(a.proc.pid) for a in attackers) - cpu0["attackers"]}
        walk_pairs = _pairs(sends[n_sends:], accepted, probe)
        # phase 2: e-stops from a second client under the same load
        marks.append((now_ns(), "e-stop trials"))
        for _ in range(trials):
            if not wait_state(("walking",), 10.0):
                raise RuntimeError(f"not walking before an e-stop trial ({rt.state.value}; {probe.states[-8:]}, "
                                   f"e-stops {estop_walking} {estop_latched}, {gate.counters()})")
            time.sleep(0.3)
            n = len(bus_estops)
            t0 = now_ns()
            stopper.publish(est, b"{}")
            if _wait(lambda: len(bus_estops) > n, 2.0):  # noqa: B023 - n is read at once
                estop_walking.append((bus_estops[n] - t0) / 1e6)
            for _ in range(latched_estops):
                time.sleep(0.02)
                n = len(bus_estops)
                t0 = now_ns()
                stopper.publish(est, b"{}")
                if _wait(lambda: len(bus_estops) > n, 2.0):  # noqa: B023
                    estop_latched.append((bus_estops[n] - t0) / 1e6)
            time.sleep(0.6)  # settled: now the deliberate re-arm
            stopper.publish(rearm, b"{}")
            assert wait_state(("standing",), 10.0), f"re-arm did not stand the robot ({rt.state.value}: {rt.sm.reason})"
            speed[0] = 0.0
            time.sleep(0.2)
            speed[0] = 0.15
        for a in attackers:
            r = a.result(total + 60)
            results[r["attack"]] = r
        # phase 3: the e-stop/re-arm flood while walking
        if not wait_state(("walking",), 10.0):
            raise RuntimeError(f"not walking before the flood ({rt.state.value}, owner {gate.counters()['owner']})")
        rearms_before = gate.counters()["rearms"]
        marks.append((now_ns(), "e-stop/re-arm flood"))
        flood = _Attacker(FLOOD, url, flood_s)
        attackers.append(flood)
        flood.ready()
        results[FLOOD] = flood.result(flood_s + 60)
        time.sleep(0.5)
        flood_rearms = gate.counters()["rearms"] - rearms_before
        flood_state = rt.state.value
    finally:
        stop_walker.set()
        for a in attackers:
            a.kill()
        walker.close()
        stopper.close()
        rt.close()
        front.close()
        fox.close()
    report = rt.report()
    counters = gate.counters()
    rejected = counters["rejected"]
    summary: dict[str, dict] = {}
    for name, kinds in {**{a: ATTACKS[a] for a in chosen}, FLOOD: ("rearm_unsettled",)}.items():
        refused = {k: rejected.get(k, 0) for k in kinds}
        summary[name] = {"sent": results.get(name, {}).get("sent", 0), "refused": refused,
                         "delivered": all(v > 0 for v in refused.values())}
    lat = [x for x, _ in walk_pairs]
    walking = [x for x, s in walk_pairs if s == "walking"]
    every = estop_walking + estop_latched
    return {
        "rate_hz": rate_hz, "period_ms": period_ms, "seconds": seconds, "trials": trials,
        "falls": report["falls"], "final_state": report["final_state"],
        "falls_in": [{"phase": _phase(t, marks), "state": st} for t, st in probe.falls],
        "estop_to_bus_ms": {"n": len(every), "p50": _pct(every, 50), "p99": _pct(every, 99),
                            "max": max(every) if every else None,
                            "walking": {"n": len(estop_walking), "max": max(estop_walking) if estop_walking else None}},
        "command_to_tick_ms": {"n": len(lat), "n_walking": len(walking), "p50": _pct(walking, 50),
                               "p99": _pct(walking, 99), "max": max(walking) if walking else None},
        "flood": {"state_after": flood_state, "rearms_during": flood_rearms},
        "attacks": summary, "rejected": rejected,
        "cpu_share_under_attack": {k: v / seconds for k, v in cpu.items()},
        "load_average": os.getloadavg()[0],
        "loop": rt.loop.stats.to_dict(),
        "pass": {"falls": report["falls"] == 0,
                 "estop_p99_le_50ms": bool(every) and float(np.percentile(every, 99)) <= 50.0,
                 "command_to_tick_median_lt_tick": bool(walking) and float(np.median(walking)) < period_ms,
                 "flood_ends_latched": flood_state == "estop" and flood_rearms == 0,
                 "every_attack_delivered": all(a["delivered"] for a in summary.values())},
    }


def _phase(t: int, marks: list[tuple[int, str]]) -> str:
    return [name for t0, name in marks if t0 <= t][-1]


def _wait(cond: Callable[[], bool], timeout_s: float) -> bool:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.0005)
    return False


def _pairs(sends: list[int], accepted: list[tuple[int, str]], probe: object) -> list[tuple[float, str]]:
    """Each command the walking client sent (in order; only its commands are accepted) with the first tick
    after the gate accepted it: (send -> tick ms, the state then)."""
    import bisect

    with probe.lock:  # type: ignore[attr-defined]
        ticks = [t for t, _ in probe.sent]  # type: ignore[attr-defined]
    out = []
    acc = [a for a in accepted if a[0] >= (sends[0] if sends else 0)]
    for t_send, (t_acc, state) in zip(sends, acc, strict=False):
        i = bisect.bisect_left(ticks, t_acc)
        if i < len(ticks):
            out.append(((ticks[i] - t_send) / 1e6, state))
    return out


def format_hostile(r: dict) -> str:
    """The hostile benchmark's report as text."""
    e, c = r["estop_to_bus_ms"], r["command_to_tick_ms"]
    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f}"

    lines = [
        f"hostile clients against a walking robot at {r['rate_hz']:.0f} Hz (tick {r['period_ms']:.1f} ms), "
        f"{r['seconds']:.0f} s under attack + {r['trials']} e-stop trials + the e-stop/re-arm flood:",
        f"  falls {r['falls']} (must be 0){''.join(f'; {x}' for x in r['falls_in'])}; final state {r['final_state']}",
        f"  e-stop from a second client -> bus: n {e['n']}, p50 {f(e['p50'])} ms, p99 {f(e['p99'])} ms "
        f"(must be <= 50), max {f(e['max'])}; while walking: n {e['walking']['n']}, max {f(e['walking']['max'])}",
        f"  walking client's command -> tick: n {c['n_walking']}, median {f(c['p50'])} ms (must be < one tick), "
        f"p99 {f(c['p99'])}, max {f(c['max'])}",
        f"  e-stop/re-arm flood: ended {r['flood']['state_after']}, {r['flood']['rearms_during']} re-arms during it",
        "  attacks (sent; refusals counted):",
    ]
    for name, a in r["attacks"].items():
        refused = ", ".join(f"{k} {v}" for k, v in a["refused"].items())
        lines.append(f"    {name:<18} sent {a['sent']:>7}; {refused}{'' if a['delivered'] else '  NOT DELIVERED'}")
    cs = r["cpu_share_under_attack"]
    lines.append(f"  CPU under attack (cores): robot process {cs.get('robot', 0):.2f}, front {cs.get('front', 0):.2f}, "
                 f"attackers {cs.get('attackers', 0):.2f}; machine load average {r['load_average']:.1f}")
    lp = r["loop"]
    lines.append(f"  the control loop meanwhile: jitter p99 {lp['jitter_p99_us'] / 1e3:.2f} ms, max "
                 f"{lp['jitter_max_us'] / 1e3:.2f} ms, {lp['skipped_ticks']} ticks skipped")
    lines.append(f"  pass: {', '.join(k for k, v in r['pass'].items() if v) or '-'}; "
                 f"FAIL: {', '.join(k for k, v in r['pass'].items() if not v) or '-'}")
    return "\n".join(lines)


def _add_args(p: argparse.ArgumentParser) -> None:
    from dyretkit.cliargs import duration_s

    p.add_argument("--trials", type=int, default=15, help="commands for the latency (default 15)")
    p.add_argument("--seconds", type=duration_s, default=20.0, help="simulated seconds per streaming case")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument("--hostile", action="store_true",
                   help="instead: every attack of issue 24 against a walking robot (docs/remote.md, 'Hostile clients'); "
                        "--seconds under attack, --trials e-stop trials; exit 1 if a criterion fails")
    p.set_defaults(func=run)


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret bench serve`."""
    _add_args(bench_subparsers.add_parser(
        "serve", help="remote command latency and live-stream cost per tick; --hostile: every attack at once"))


def main(argv: list[str] | None = None) -> int:
    """The benchmark as a script (`python -m dyretkit.remote.bench`), same options as `dyret bench serve`."""
    ap = argparse.ArgumentParser(prog="bench_serve", description=__doc__.splitlines()[0])
    _add_args(ap)
    args = ap.parse_args(argv)
    return args.func(args)


def run(args: argparse.Namespace) -> int:
    """Run both measurements and print them (or `--json`); with `--hostile`, the hostile-client benchmark."""
    if args.hostile:
        r = bench_hostile(args.seconds, args.trials)
        print(json.dumps(r, indent=1) if args.json else format_hostile(r))
        return 0 if all(r["pass"].values()) else 1
    lat = bench_latency(args.trials)
    rows = bench_streaming(args.seconds)
    if args.json:
        print(json.dumps({"latency": lat, "streaming": rows}, indent=1))
        return 0
    a, c = lat["applied_ms"], lat["first_changed_setpoint_ms"]
    print(f"latency at {lat['rate_hz']:.0f} Hz (period {lat['period_ms']:.1f} ms), {lat['trials']} commands "
          "over WebSocket, from arrival at the server:")
    print(f"  to the tick applying it      mean {a['mean']:.2f} ms  p50 {a['p50']:.2f}  max {a['max']:.2f}")
    print(f"  to the first changed setpoint mean {c['mean']:.2f} ms  p50 {c['p50']:.2f}  max {c['max']:.2f}")
    print(f"  e-stop: send to bus e-stop   {lat['estop_send_to_bus_ms']:.2f} ms")
    lp = lat["loop"]
    print(f"  (the control loop meanwhile: jitter p99 {lp['jitter_p99_us'] / 1e3:.2f} ms, max "
          f"{lp['jitter_max_us'] / 1e3:.2f} ms, {lp['skipped_ticks']} ticks skipped)")
    print(f"live streaming, lockstep {rows[0]['ticks']} ticks walking (compute per tick, bus/physics excluded):")
    for r in rows:
        got = "".join(f", {r[k]} received by the {k.split('_')[0]} watcher" for k in r if k.endswith("_received"))
        print(f"  {r['case']:<36} live p50 {r['live_p50_us']:6.1f} us/tick (mean {r['live_mean_us']:6.1f}); tick {r['mean_us']:7.1f} us "
              f"p50 {r['p50_us']:6.1f}{got}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
