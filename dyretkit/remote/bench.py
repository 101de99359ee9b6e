"""`dyret bench serve` or `python benchmarks/bench_serve.py`: what remote commanding costs.

1. Latency, in real time at the control rate, over a real WebSocket: a Foxglove client (in this process,
   through the socket and the SDK's server threads) sends a Twist at a random phase of the control period
   while the robot stands; measured from the command's arrival at the server (the SDK's callback) to
   (a) the tick that applies it (its time stamp on the state change to `starting`) and (b) the first
   setpoint sent that differs from the standing one. Then an e-stop's arrival to the bus's e-stop.
2. Cost per tick of live streaming, in lockstep (compute only, the bus and physics excluded): the runtime
   walking with no recorder, with the live stream to a Foxglove server nobody watches, with a subscribed
   Foxglove client, and with a zenoh session as well.
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO, TYPE_CHECKING

import numpy as np

from dyretkit.clock import now_ns

if TYPE_CHECKING:
    import subprocess

    from dyretkit.library.primitive import PrimitiveLibrary
    from dyretkit.remote.messages import Velocity


class _Probe:
    """A recorder that keeps what the latency measurement needs (state changes, setpoints per tick)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.states: list[tuple[int, str]] = []
        self.sent: list[tuple[int, np.ndarray]] = []

    def event(self, t_ns: int, kind: str, info: dict) -> None:
        if kind == "state":
            with self.lock:
                self.states.append((t_ns, info["to"]))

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
    estop_bus: list[int] = []
    bus_estop = bus.estop

    def estop_timed() -> None:
        estop_bus.append(now_ns())
        bus_estop()

    bus.estop = estop_timed  # type: ignore[method-assign]  # wrapped to time when the bus stops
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


def _add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=int, default=15, help="commands for the latency (default 15)")
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per streaming case")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)


def register_bench(bench_subparsers: argparse._SubParsersAction) -> None:
    """Add `dyret bench serve`."""
    _add_args(bench_subparsers.add_parser("serve", help="remote command latency and live-stream cost per tick"))


def main(argv: list[str] | None = None) -> int:
    """The benchmark as a script (`python -m dyretkit.remote.bench`), same options as `dyret bench serve`."""
    ap = argparse.ArgumentParser(prog="bench_serve", description=__doc__.splitlines()[0])
    _add_args(ap)
    args = ap.parse_args(argv)
    return args.func(args)


def run(args: argparse.Namespace) -> int:
    """Run both measurements and print them (or `--json`)."""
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
