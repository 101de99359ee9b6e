"""`dyret bench serve --hostile`: every attack of issue 24's audit against a walking robot, at once.

The server (runtime on the loopback simulator in real time, the Foxglove link behind the authenticating
front with an operator and a viewer token) runs in this process; the walking client and the e-stop client
are WebSocket clients in this process too (their send times are on this clock); every attacker is a process
of its own, as a hostile client would be. Phases: (1) the robot walks under all the attacks while the
walking client's command-to-tick latency is measured; (2) e-stop trials from a second client under the
same load: one e-stop while walking, then a series while latched (each is sent on to the bus again), then
a deliberate re-arm (settle, re-arm, zero, walk); (3) e-stop/re-arm pairs at 2 kHz from an attacker while
walking, which must end latched. Reported: falls (must be 0), e-stop send to bus p99 (must be <= 50 ms),
the walking client's command-to-tick median (must be < one tick), and per attack what it sent and the
refusals counted for it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dyretkit.clock import now_ns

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
        for _ in range(100):
            c.publish(cmd, msg)
    every(100, burst)
    sent *= 100
elif attack == "many_clients":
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
    def pairs():
        for _ in range(20):
            c.publish(e, b"{}")
            c.publish(r, b"{}")
    every(100, pairs)  # 2000 pairs a second
    sent *= 20
print(json.dumps({"attack": attack, "sent": sent}), flush=True)
os._exit(0)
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
    from dyretkit.remote.bench import _free_port, _library, _Probe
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
    bus_estops: list[int] = []
    bus_estop = bus.estop

    def estop_timed() -> None:
        bus_estops.append(now_ns())
        bus_estop()

    bus.estop = estop_timed  # type: ignore[method-assign]  # to time when the bus stops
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
            assert wait_state(("standing",), 10.0), f"re-arm did not stand the robot ({rt.state.value})"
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


def format_text(r: dict) -> str:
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

