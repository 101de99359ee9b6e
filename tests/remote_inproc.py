"""Shared by the in-process link tests (tests/test_remote_*_inproc.py): a real runtime on the loopback bus
behind a real gate, on a scripted clock, with its events and notices kept. No tests here.

The links run in this process (so that mutmut, which cannot follow a subprocess, sees what the tests
reach); the servers and clients are the real ones, talking over 127.0.0.1."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.record.null import NullRecorder
from dyretkit.remote.gate import CommandGate
from dyretkit.runtime.runtime import Runtime


@lru_cache(maxsize=1)
def shipped():
    from dyretkit.library.loader import default_library_dir, load_library

    return load_library(default_library_dir())


class Tape(NullRecorder):
    """A recorder that keeps the events it is handed (the runtime's `/events`)."""

    def __init__(self) -> None:
        self.events: list[tuple[str, dict]] = []

    def event(self, t_ns: int, kind: str, info: dict) -> None:
        self.events.append((kind, info))


class Clock:
    """The gate's clock, moved by the test (the settle and re-arm intervals without sleeping)."""

    def __init__(self) -> None:
        self.t = 10**12

    def __call__(self) -> int:
        return self.t

    def advance(self, s: float) -> None:
        self.t += int(s * 1e9)


@dataclass
class Robot:
    rt: Runtime
    gate: CommandGate
    clock: Clock
    tape: Tape
    notices: list[str] = field(default_factory=list)

    def rejected(self, kind: str | None = None) -> int | dict:
        r = self.gate.counters()["rejected"]
        return r if kind is None else r.get(kind, 0)

    def events(self, kind: str) -> list[dict]:
        return [info for k, info in self.tape.events if k == kind]


def robot(open_access: bool = True) -> Robot:
    """An opened runtime (disarmed, on the loopback bus) behind a gate."""
    tape = Tape()
    rt = Runtime(shipped(), LoopbackBus(), recorder=tape).open()
    clock = Clock()
    notices: list[str] = []
    gate = CommandGate(rt, 0.5, clock=clock, on_notice=notices.append, open_access=open_access)
    return Robot(rt, gate, clock, tape, notices)


def until(predicate: Callable[[], object], timeout_s: float = 5.0) -> bool:
    """Wait (polling) until `predicate()` is true: the servers hand us frames on their own threads."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return bool(predicate())
        time.sleep(0.005)
    return True


def settle(seconds: float = 0.15) -> None:
    """Time for frames already sent to arrive (used before asserting that something did NOT happen)."""
    time.sleep(seconds)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def usrpwd_config(path: Path, user: str, password: str, peers: dict[str, str] | None = None) -> str:
    """A --zenoh-config file with zenoh's user-password authentication, as an operator writes one: the
    credentials this side presents and, for the robot, the dictionary of the peers it lets in (written beside
    it). The robot and its peers in the tests are all made from this, so they differ only in what they know."""
    auth: dict[str, str] = {"user": user, "password": password}
    if peers is not None:
        users = path.with_name(path.stem + "-users.txt")
        users.write_text("".join(f"{u}:{pw}\n" for u, pw in peers.items()))
        auth["dictionary_file"] = str(users)
    path.write_text(json.dumps({"transport": {"auth": {"usrpwd": auth}}}))
    return str(path)
