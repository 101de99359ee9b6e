"""`dyret serve`: the runtime in real time until stopped, commanded and watched from other processes.

Start-up: library, bus and recorder exactly as `dyret run` makes them (dyretkit.runtime.cli), the live
stream beside the recorder, the Foxglove server and the zenoh session feeding one CommandGate; then arm
(ramp to rest) and tick until SIGINT or SIGTERM. Stopping: the gate closes to everything but e-stops, the
runtime ramps to rest and disarms while the viewers still watch, then the servers and the log close and
the exit status is 0, or 1 (with the reason, as `dyret run`) when the session ended in an e-stop or a fault
or its log stopped. A second signal during that ramp is an e-stop.

Credentials (docs/remote.md, docs/decisions/0001-remote-credentials.md): nothing listens beyond loopback
without them. With `--token-file` the SDK's server moves to a private loopback port behind the
authenticating front (front.py); with `--zenoh-config` zenoh's own TLS, user-password or access control
guards the session.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING, Any

from dyretkit.clock import now_ns
from dyretkit.errors import UserError
from dyretkit.remote.gate import OPERATOR, CommandGate
from dyretkit.remote.live import LiveStream, Tee
from dyretkit.remote.zenoh_link import DEFAULT_CONNECT, endpoint_host, is_local_endpoint, is_loopback
from dyretkit.userdata import shown

if TYPE_CHECKING:
    from dyretkit.remote.front import Credential, FrontProcess

FOREVER = 1 << 62  # ticks: the loop runs until told to stop
STATUS_PERIOD_S = 0.5


MAX_LIMIT = 100.0  # m/s or rad/s: a command limit beyond it is a typo (DyRET walks at tenths of a m/s)
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "wss")  # zenoh locators with HOST:PORT
_KEY_SEGMENT = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")  # a ROS 2 name's segment (and a zenoh key chunk)


def check_remote_options(args: argparse.Namespace) -> None:
    """The remote options a server must not start with. A NaN limit made every comparison false, so no
    command was ever out of range: the limit switched off without a word. A wildcard in the namespace
    (`*`, `**`, `$*`) would take commands from every robot's namespace; `?` or `#` crashed zenoh."""
    for flag, v in (("--max-speed", args.max_speed), ("--max-turn-rate", args.max_turn_rate)):
        if not (math.isfinite(v) and 0 < v <= MAX_LIMIT):
            raise UserError(f"{flag} must be a finite number in (0, {MAX_LIMIT:g}], got {v}")
    if not (args.foxglove_port == -1 or 0 <= args.foxglove_port <= 65535):
        raise UserError(f"--foxglove-port must be 0-65535, or -1 for no Foxglove server, got {args.foxglove_port}")
    ns = args.namespace.strip("/")
    if ns and not all(_KEY_SEGMENT.fullmatch(seg) for seg in ns.split("/")):
        raise UserError(f"--namespace {shown(args.namespace)}: segments of letters, digits, '_', '.' and '-', "
                        "separated by '/' (no wildcards, no empty segment)")
    for flag, eps in (("--zenoh-listen", args.zenoh_listen), ("--zenoh-connect", args.zenoh_connect)):
        for ep in eps or []:
            protocol, _, address = ep.partition("/")
            if not address:
                raise UserError(f"{flag} {shown(ep)}: expected PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447")
            if protocol not in _IP_PROTOCOLS:  # unixsock-stream/PATH and the like carry no port
                continue
            port = re.split(r"[?#]", address, maxsplit=1)[0].rsplit(":", 1)[-1]  # ?metadata, #config
            low = 0 if flag == "--zenoh-listen" else 1  # listening on port 0 takes any free port
            if not (port.isdigit() and low <= int(port) <= 65535):
                raise UserError(f"{flag} {shown(ep)}: expected {protocol}/HOST:PORT with a port {low}-65535")


def _check_exposure(args: argparse.Namespace) -> None:
    """Nothing listens beyond this machine unless --listen says so, and nothing beyond it without
    credentials: a token file for the Foxglove server, zenoh's own authentication for zenoh."""
    wide = not is_loopback(args.listen)
    if wide and args.foxglove_port >= 0 and args.token_file is None:
        raise UserError(f"--listen {shown(args.listen)}: beyond loopback the Foxglove server needs "
                        "--token-file FILE (docs/remote.md, 'Credentials')")
    if args.zenoh:
        for ep in args.zenoh_listen or []:
            host = endpoint_host(ep)
            if not is_loopback(host) and not wide:
                raise UserError(f"--zenoh-listen {ep}: not a loopback address; add --listen {host or '0.0.0.0'} "
                                "to accept commands from other machines")
            if not is_loopback(host) and args.zenoh_config is None:
                raise UserError(f"--zenoh-listen {ep}: beyond loopback zenoh needs --zenoh-config FILE with "
                                "TLS, user-password or access control (docs/remote.md, 'Credentials')")
        # connecting out lets in too: whatever publishes on that router or peer drives the robot (the session
        # is granted the operator's role), so beyond loopback it needs credentials as a listen does
        for ep in getattr(args, "zenoh_connect", None) or []:
            if not is_local_endpoint(ep) and args.zenoh_config is None:
                raise UserError(f"--zenoh-connect {ep}: beyond loopback whatever publishes there drives the "
                                "robot; give --zenoh-config FILE with TLS, user-password or access control "
                                "(docs/remote.md, 'Credentials')")
    if args.zenoh and args.zenoh_config is not None:
        from dyretkit.remote.zenoh_link import check_secured

        check_secured(args.zenoh_config)


def zenoh_endpoints(args: argparse.Namespace) -> tuple[list[str], list[str]]:
    """Where the zenoh link listens and connects; with neither given, it connects to a zenoh-bridge-ros2dds on
    this machine, the usual set-up."""
    listen = list(args.zenoh_listen or [])
    connect = list(args.zenoh_connect or [])
    if not listen and not connect:
        connect = [DEFAULT_CONNECT]  # the usual set-up: a zenoh-bridge-ros2dds on this machine
    return listen, connect


class Server:
    """The pieces of one `dyret serve`, in the order they start; `close` undoes them in reverse."""

    def __init__(self, args: argparse.Namespace, notice: Callable[[str], None]) -> None:
        from dyretkit.remote.foxglove_link import FoxgloveLink
        from dyretkit.remote.zenoh_link import ZenohLink
        from dyretkit.robot import build_model
        from dyretkit.runtime.cli import (
            _adaptation,
            _bus,
            _extensions,
            _library,
            _recorder,
            check_outputs,
            runtime_config,
        )

        self.notice = notice
        if not (args.deadman > 0):
            raise UserError(f"--deadman must be a positive number of seconds, got {args.deadman}")
        check_remote_options(args)
        _check_exposure(args)
        self.cfg = runtime_config(args, command_timeout_s=args.deadman)
        self.library = _library(args.library)
        check_outputs(args, self.library)  # nothing lands inside the library either
        args.realtime = True  # `dyret run`'s loopback flag: a served robot lives on the wall clock
        self.args = args
        # --adapt --adaptation FILE: loaded (or refused) now, learned in the worker thread, saved at the end
        self.adaptation = _adaptation(args, self.library, self.cfg)
        self.bus = _bus(args, self.library, self.cfg.period_s)
        from dyretkit.bus.sensing import imu_notice

        said = imu_notice(self.bus.choice)  # --imu none / zenoh: told at start, as `dyret run` tells it
        if said:
            notice(said)
        if self.bus.lockstep:  # a backend on simulated time would serve a robot faster than the wall clock
            raise UserError(f"bus '{self.bus.name}' runs in lockstep (simulated time); dyret serve needs the wall clock")
        self.recorder: Any = None  # made last: a start that fails (a port taken) writes no log
        self.links: list[FoxgloveLink | ZenohLink] = []
        self.foxglove: FoxgloveLink | None = None
        self.zenoh: ZenohLink | None = None
        self._last_state: str | None = None
        self.close_error: str | None = None
        self._next_status = 0
        self.creds: list[Credential] | None = None
        self.front: FrontProcess | None = None
        if args.token_file is not None:
            from dyretkit.remote.front import load_tokens

            self.creds = load_tokens(args.token_file)
        self.gate = CommandGate(None, args.deadman, (args.max_speed, args.max_turn_rate), on_notice=notice,
                                open_access=self.creds is None)
        self.gate.grant("signal", OPERATOR)  # the terminal's second Ctrl-C
        if args.zenoh:  # who may put on the command keys is zenoh's access control's to decide
            self.gate.grant("zenoh", OPERATOR)
        try:
            if args.foxglove_port >= 0:
                if self.creds is None:
                    self.foxglove = FoxgloveLink(self.gate, args.listen, args.foxglove_port)
                else:  # the SDK's server on a private port, the front where the user asked
                    from dyretkit.remote.front import AuthFront, FrontProcess

                    secret = AuthFront.new_secret()
                    self.foxglove = FoxgloveLink(self.gate, "127.0.0.1", 0, session_secret=secret)
                    self.front = FrontProcess(self.creds, args.listen, args.foxglove_port, self.foxglove.port,
                                              secret)
                self.links.append(self.foxglove)
            if args.zenoh:
                listen, connect = zenoh_endpoints(args)
                self.zenoh = ZenohLink(self.gate, listen, connect, args.namespace, config_file=args.zenoh_config)
                self.links.append(self.zenoh)
            self.recorder = _recorder(args, self.library, self.bus, self.cfg, notice=notice)
            # the robot the viewers draw: the run's leg lengths, as in the log's URDF; the log's stamps
            self.live = LiveStream(self.links, model=build_model(*_extensions(args, self.library)),
                                   stamps=getattr(self.recorder, "stamps", None))
            self.tee = Tee(self.recorder, self.live)
            self.bus.record_to(self.tee)  # the sensors' /imu goes to the log and the viewers alike
            from dyretkit.runtime.runtime import Runtime

            self.rt = Runtime(self.library, self.bus, self.cfg, recorder=self.tee, on_notice=notice,
                              adaptation=self.adaptation)
        except BaseException:
            self.close()
            raise

    def run(self, stop: threading.Event, on_ready: Callable[[], None] | None = None) -> dict:
        rt = self.rt
        try:
            rt.open()
            rt.arm_or_fault()  # a bus that refuses serves latched in its fault: /dyret/rearm may try again
            self.gate.attach(rt)
            if on_ready is not None:
                on_ready()
            rt.loop.run(FOREVER, before=self._status, until=stop.is_set)
        finally:
            self.gate.close()
            try:
                rt.close()  # ramp to rest and disarm, streamed live; then the bus closes
            finally:
                self._close_links()
                try:
                    self.recorder.close()
                except OSError as exc:  # the log's footer did not fit: the log reads as a killed one
                    self.close_error = f"{type(exc).__name__}: {exc}"
        report = rt.report()
        if self.adaptation is not None and self.args.adaptation is not None:  # rt.close() drained the worker
            self.adaptation.save(self.args.adaptation, robot=self.args.scenario or "")
            report["adaptation"]["file"] = self.args.adaptation
        # a remote sender's every new value is a segment (Nav2: twenty a second): the summary, not the list
        report.pop("segments")
        report["segment_count"] = rt.segments.count
        report["remote"] = {**self.gate.counters(), "live_messages": dict(self.live.sent),
                            "live_errors": self.tee.live_errors}
        return report

    def _status(self, _t_rel_s: float) -> None:
        """Before each tick: the live status topics, on a change of state and every STATUS_PERIOD_S."""
        t = now_ns()
        state = self.rt.state.value
        if state != self._last_state or t >= self._next_status:
            self._last_state = state
            self._next_status = t + int(STATUS_PERIOD_S * 1e9)
            try:
                self.live.status(t, state, self.gate.counters())
            except Exception:  # noqa: BLE001 - as for every live message: counted, never raised into the loop
                self.tee.live_errors += 1

    def close(self) -> None:
        """Undo a start-up that never ran (the bus was not opened)."""
        self._close_links()
        if self.recorder is not None:
            self.recorder.discard()  # a run that never started leaves no log behind

    def _close_links(self) -> None:
        if self.front is not None:  # first: no client reaches the server while it closes
            try:
                self.front.close()
            except Exception as exc:  # noqa: BLE001 - closing the rest (and the log) matters more
                self.notice(f"closing the front: {exc}")
            self.front = None
        for link in reversed(self.links):
            try:
                link.close()
            except Exception as exc:  # noqa: BLE001 - closing the rest (and the log) matters more
                self.notice(f"closing {type(link).__name__}: {exc}")


def summary(report: dict) -> str:
    """The one-paragraph account of a session `dyret serve` prints at exit."""
    r = report["remote"]
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(r["rejected"].items())) or "none"
    return (f"served {report['duration_s']:.1f} s: {r['accepted']} commands accepted, rejected: {rejected}; "
            f"e-stops {r['estops']}, re-arms {r['rearms']}; falls {report['falls']}, "
            f"switches {report['switches']}; final state {report['final_state']}")


def serve_command(args: argparse.Namespace) -> int:
    """`dyret serve`: run the robot under remote command until Ctrl-C or SIGTERM (a second one stops at once),
    then print the session's summary."""
    def notice(msg: str) -> None:
        sys.stderr.write(f"dyret serve: {msg}\n")
        sys.stderr.flush()

    stop = threading.Event()
    server: Server | None = None

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        if stop.is_set() and server is not None:  # a second Ctrl-C while ramping down: stop now
            server.gate.estop("signal")
        stop.set()

    # before start-up (seconds: MuJoCo, Rerun): a signal meanwhile arms nothing and exits as cleanly
    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}

    def ready() -> None:
        if server is None:  # never: only the server's run loop calls this
            return
        parts = []
        if server.front is not None:
            parts.append(f"foxglove ws://{args.listen}:{server.front.port} (token required)")
        elif server.foxglove is not None:
            parts.append(f"foxglove ws://{args.listen}:{server.foxglove.port}")
        if server.zenoh is not None:
            listen, connect = zenoh_endpoints(args)
            parts.append(f"zenoh listen {listen or '-'} connect {connect or '-'}")
        notice(f"ready ({'; '.join(parts) or 'no remote link'}); Ctrl-C to stop")

    try:
        server = Server(args, notice)
        if stop.is_set():
            server.close()
            notice("stopped during start-up")
            return 0
        report = server.run(stop, ready)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if args.json:
        print(json.dumps(report, indent=1, default=str))
    else:
        print(summary(report))
    from dyretkit.runtime.cli import _exit_status

    return _exit_status(report, args.log, server.close_error)
