"""The one door from remote senders to the runtime: arbitration, e-stop, re-arm, and the reject counters.

Every transport (Foxglove WebSocket, zenoh) hands its messages here from its own threads; nothing else
calls the runtime's command interface. The rules (docs/remote.md):
- One commanding source at a time. The first source to send a valid command owns the robot until it has
  been silent for the dead-man timeout (or disconnects); commands from other sources meanwhile are
  ignored and counted ("busy"). This is what ROS's twist_mux would do with equal priorities, without
  mixing two teleops into one robot.
- An e-stop is honoured from any operator, any time, ahead of everything else, and latches (the runtime's
  own latch). It is never rate-limited: it is the one message a flood must not crowd out.
- A re-arm is a deliberate act: accepted only while an e-stop or fault is latched, once the robot has held
  still for REARM_SETTLE_S since the last e-stop, and at most once per REARM_INTERVAL_S. After it (and after
  every e-stop) velocity commands are ignored until the owner sends a zero command: a joystick held forward
  through the re-arm must not walk off. An e-stop/re-arm flood therefore ends latched, never re-armed
  mid-stride.
- Roles: a viewer may only watch; an operator may command, e-stop and re-arm. Without credentials every
  source is an operator (loopback only, serve.py); with them a source is what its credential says, and an
  unknown one is nothing.
- A malformed, oversized or out-of-range message is counted, logged as an event and dropped: it is not a
  command, so it neither moves the robot nor refreshes the dead-man timer.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from dyretkit.clock import now_ns
from dyretkit.remote.messages import MAX_SPEED, MAX_TURN_RATE, BadMessage, Velocity

if TYPE_CHECKING:
    from dyretkit.runtime.runtime import Runtime

EVENT_LIMIT_PER_KIND = 100  # events per reject kind in the log; the counters keep counting after that
# Refusals of a credential or a role are also a line on stderr (the operator should see them at once), up to
# this many per kind: a hostile client retrying must not fill the terminal.
NOTICE_LIMIT_PER_KIND = 10
SECURITY_KINDS = frozenset({"unauthenticated", "forbidden", "unauthorized"})
# What the Foxglove SDK itself refused (a frame that is not its protocol), one line each up to the limit too:
# it wrote every one to stderr, a client's flood of garbage 2.5 MB/s of it (decision 0036)
SDK_REFUSED = "sdk_refused"
NOTICE_KINDS = SECURITY_KINDS | {SDK_REFUSED}
# Commands per second one source may send: ROS teleops and Nav2 send 10-50, the shipped layout 10. A flood
# beyond this is dropped before it is decoded, so it cannot take the runtime's lock from the control loop.
MAX_RATE_HZ = 200.0
BURST = 20  # messages a source may send back to back (a reconnecting client flushing its queue)
# A re-arm needs the robot to have held still (the e-stop holds the setpoints) this long since the last e-stop:
# an e-stop/re-arm flood keeps the latch, since every e-stop restarts the wait.
REARM_SETTLE_S = 0.5
REARM_INTERVAL_S = 1.0  # at most one accepted re-arm per this long (each one ramps the robot to rest)

VIEWER, OPERATOR = "viewer", "operator"
ROLES = (VIEWER, OPERATOR)


class CommandGate:
    """The one door from every remote transport to the runtime (the module's rules: one owner at a time,
    e-stop from anyone, re-arm then a zero command before walking, bad messages counted and dropped): a
    rule kept in one place holds for Foxglove and zenoh alike."""

    def __init__(self, runtime: Runtime | None, deadman_s: float, limits: tuple[float, float] = (MAX_SPEED, MAX_TURN_RATE),
                 clock: Callable[[], int] = now_ns, on_notice: Callable[[str], None] | None = None,
                 open_access: bool = True):
        self.rt = runtime
        self.limits = limits  # (|speed|, |turn rate|) beyond which a command is rejected (messages.py)
        self.deadman_ns = int(deadman_s * 1e9)
        self._now = clock
        self.on_notice = on_notice
        self._lock = threading.Lock()
        self.owner: str | None = None
        self._owner_t: int = 0
        self.needs_neutral = False
        self.closed = False
        self._pending_estop: str | None = None
        self._bucket: dict[str, tuple[float, int]] = {}  # source -> (tokens, time): a token bucket each
        self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.estops = 0
        self.rearms = 0
        # without credentials every source is an operator; with them, only what `grant` said
        self.open_access = open_access
        self._roles: dict[str, str] = {}
        self._last_estop: int | None = None
        self._last_rearm: int | None = None
        self._later: deque[tuple[str, str, str]] = deque()  # reject_later's, counted at the next counters()

    def attach(self, runtime: Runtime) -> None:
        """The runtime is armed: commands reach it from now on (an e-stop that came earlier applies now)."""
        with self._lock:
            self.rt = runtime
            pending = self._pending_estop
        if pending is not None:
            runtime.estop()
            self.reject(pending, "estop_before_ready", "an e-stop came before the runtime was armed")

    # -- who may do what -------------------------------------------------------------------------------
    def grant(self, source: str, role: str) -> None:
        """`source` authenticated as `role` (a link says so once it has checked the credential)."""
        if role not in ROLES:
            raise ValueError(f"unknown role {role!r}")
        with self._lock:
            self._roles[source] = role
            self._event("remote_auth", {"source": source, "role": role})

    def role(self, source: str) -> str | None:
        """What `source` may do: its granted role, an operator without credentials, else None."""
        with self._lock:
            return self._role(source)

    def _role(self, source: str) -> str | None:
        return self._roles.get(source, OPERATOR if self.open_access else None)

    def _may_act(self, source: str, what: str) -> bool:
        """Called with the lock held: an operator may; anyone else is counted and refused."""
        role = self._role(source)
        if role == OPERATOR:
            return True
        self._count("forbidden" if role == VIEWER else "unauthenticated", source,
                    f"{what} needs the operator role (has {role or 'no credential'})")
        return False

    # -- what transports call ------------------------------------------------------------------------
    def velocity(self, source: str, decode: Callable[[], Velocity]) -> bool:
        """Decode (inside the gate, so that a decoder's BadMessage is counted here) and apply one command."""
        with self._lock:
            if not self._may_act(source, "a command"):
                return False
            if not self._take_token(source):
                self._count("rate_limited", source, f"more than {MAX_RATE_HZ:g} commands/s")
                return False
        try:
            v = decode()
        except BadMessage as exc:
            self.reject(source, exc.kind, exc.detail)
            return False
        except Exception as exc:  # a decoder bug must not take the server down: drop and count it
            self.reject(source, "malformed", f"{type(exc).__name__}: {str(exc)[:80]}")
            return False
        with self._lock:
            if self.closed:
                return False
            if self.rt is None:
                self._count("not_ready", source, "the runtime is not armed yet")
                return False
            t = self._now()
            if self.owner is not None and self.owner != source and t - self._owner_t <= self.deadman_ns:
                busy = True
            else:
                busy = False
                if self.owner != source:
                    self._event("remote_owner", {"source": source, "previous": self.owner})
                self.owner, self._owner_t = source, t
            if not busy and self.needs_neutral:
                if abs(v.speed) > self.rt.cfg.stop_epsilon or abs(v.turn_rate) > self.rt.cfg.stop_epsilon:
                    self._count("awaiting_zero", source, "after an e-stop or re-arm, send a zero command first")
                    return False
                self.needs_neutral = False
        if busy:
            self._count("busy", source, f"{self.owner} is commanding")
            return False
        ok = self.rt.command(v.speed, v.turn_rate, label=f"remote:{source}")
        if ok:
            self.accepted += 1
        return ok

    def estop(self, source: str) -> None:
        """Any message on the e-stop topic from an operator stops the robot: its content is not looked at."""
        if not self.open_access and self._roles.get(source) != OPERATOR:  # one dict read, no lock yet
            with self._lock:
                self._may_act(source, "an e-stop")
            return
        rt = self.rt
        # its time before the runtime latches (one store, no lock): a re-arm whose settle check ran before
        # this store was asked for before the e-stop, and the runtime refuses it (`rearm(estops_seen)`)
        self._last_estop = self._now()
        again = rt is not None and rt.state.value == "estop"
        if rt is not None:
            rt.estop()  # first: the bookkeeping can wait, the robot cannot
        with self._lock:
            self.estops += 1
            self.needs_neutral = True
            if rt is None:
                self._pending_estop = source
                return
            if again:  # a repeat while latched is counted only: a flood wrote an event and a line each
                return  # (10 kHz into the log, to every viewer and the terminal; decision 0036)
            self._event("remote_estop", {"source": source})
        if self.on_notice is not None:
            self.on_notice(f"e-stop from {source}")

    def rearm(self, source: str) -> bool:
        """Re-arm after an e-stop or fault (the module's rules: latched, settled, not too often); the
        runtime's last command becomes a stop and velocity is ignored until the owner sends zero, so a
        joystick held forward through the re-arm does not walk off. True when the re-arm was made."""
        with self._lock:
            if self.closed or self.rt is None:
                return False
            if not self._may_act(source, "a re-arm"):
                return False
            t = self._now()
            # read before the settle check reads `_last_estop` (an e-stop stores that before it latches):
            # an e-stop after this read makes the runtime refuse the re-arm, one before it is waited out
            seen = self.rt.estop_count
            state = self.rt.state.value
            if state not in ("estop", "fault"):
                self._count("rearm_not_latched", source, f"nothing to re-arm: the robot is {state}")
                return False
            if self._last_estop is not None and t - self._last_estop < REARM_SETTLE_S * 1e9:
                self._count("rearm_unsettled", source, f"an e-stop less than {REARM_SETTLE_S:g} s ago")
                return False
            if self._last_rearm is not None and t - self._last_rearm < REARM_INTERVAL_S * 1e9:
                self._count("rearm_rate_limited", source, f"a re-arm less than {REARM_INTERVAL_S:g} s ago")
                return False
            self._last_rearm = t
            self._pending_estop = None
            self.needs_neutral = True
            self._event("remote_rearm", {"source": source, "state": self.rt.state.value})
        try:
            self.rt.rearm(seen)
            # the runtime's last command may still be fresh (a re-arm soon after an e-stop): make it a stop,
            # so that only a command sent after the re-arm (and after a zero one) can walk
            self.rt.stop()
        except Exception as exc:  # a bus that refuses to arm: the latch holds; counted, logged and said
            detail = f"{type(exc).__name__}: {exc}"
            self.reject(source, "rearm_failed", detail)
            if self.on_notice is not None:
                self.on_notice(f"re-arm from {source} failed: {detail[:200]}")
            return False
        with self._lock:
            self.rearms += 1  # re-arms made: a refused one is counted as `rearm_failed` only
        if self.on_notice is not None:
            self.on_notice(f"re-arm from {source}")
        return True

    def release(self, source: str, forget: bool = False) -> None:
        """The source went away (client disconnected or unadvertised): another may take over at once. With
        `forget` (disconnected) its role and rate bucket go too."""
        with self._lock:
            if self.owner == source:
                self.owner = None
                self._event("remote_owner", {"source": None, "previous": source})
            if forget:
                self._roles.pop(source, None)
                self._bucket.pop(source, None)

    def reject(self, source: str, kind: str, detail: str, n: int = 1) -> None:
        """Count (and, up to a limit per kind, log) `n` messages a transport refused before decoding them, so
        every drop shows up in the same counters (the front process reports its refusals in batches)."""
        with self._lock:
            self._count(kind, source, detail, n)

    def reject_later(self, source: str, kind: str, detail: str) -> None:
        """`reject`, from a thread that may hold the gate's lock already: the SDK's log handler runs inside
        whatever SDK call logged, and the gate publishes its events through the SDK with the lock held. No
        lock here (a deque's append is atomic); counted by the next `counters()`."""
        self._later.append((source, kind, detail))

    def close(self) -> None:
        """From now on (shutdown: ramping to rest) only e-stops are honoured."""
        with self._lock:
            self.closed = True

    def counters(self) -> dict:
        """Accepted, rejected per kind, e-stops, re-arms and the current owner, read under the lock: what the
        status topic and the final report show."""
        with self._lock:
            while self._later:  # a refusal counted now may log again (the SDK's log): that one counts too
                source, kind, detail = self._later.popleft()
                self._count(kind, source, detail)
            return {"accepted": self.accepted, "rejected": dict(self.rejected), "estops": self.estops,
                    "rearms": self.rearms, "owner": self.owner}

    # -- bookkeeping (called with the lock held) ------------------------------------------------------
    def _take_token(self, source: str) -> bool:
        t = self._now()
        tokens, last = self._bucket.get(source, (float(BURST), t))
        tokens = min(float(BURST), tokens + (t - last) * 1e-9 * MAX_RATE_HZ)
        if len(self._bucket) > 10_000:  # sources come and go (client ids): forget the idle ones
            self._bucket = {k: v for k, v in self._bucket.items() if t - v[1] < 10 * 1_000_000_000}
        ok = tokens >= 1.0
        self._bucket[source] = (tokens - 1.0 if ok else tokens, t)
        return ok

    def _count(self, kind: str, source: str, detail: str, times: int = 1) -> None:
        n = self.rejected.get(kind, 0) + times
        self.rejected[kind] = n
        if n <= EVENT_LIMIT_PER_KIND:  # a flood of garbage must not flood the log too
            self._event("remote_rejected", {"reason": kind, "source": source, "detail": detail[:200],
                                            "count": n})
        if kind in NOTICE_KINDS and self.on_notice is not None and n <= NOTICE_LIMIT_PER_KIND:
            if kind == SDK_REFUSED:  # the SDK's own words (what it refused, or closing channels it logs on)
                self.on_notice(f"foxglove SDK: {detail[:200]}")
            else:
                more = "; further ones are counted only" if n == NOTICE_LIMIT_PER_KIND else ""
                self.on_notice(f"refused ({kind}) {source}: {detail[:120]}{more}")

    def _event(self, kind: str, info: dict) -> None:
        if self.rt is not None:  # before the runtime exists there is only the counter
            self.rt.recorder.event(self._now(), kind, info)
