"""The runtime's state machine (design.md, docs/runtime.md): every decision about what state follows what,
as pure functions of the current `Mode` and an input, so that it can be tested without a robot or MuJoCo.

disarmed -> arming (ramp from the measured pose to rest) -> standing -> starting (ramp from the measured
pose into the gait) -> walking -> stopping (ramp to rest) -> standing. An e-stop or a fault latches from
any state; only an explicit `rearm` leaves them, and it lands in disarmed: nothing re-arms by itself.

Each function returns a `Transition`: the new mode and the `Action`s the runtime must carry out, in order,
before the change is committed (`actions`: an `ARM_BUS` that raises leaves the state as it was) and after
it (`after`: the e-stop is latched on the host before the bus is told). The runtime (`Runtime._apply`)
only executes; it decides nothing about states. One tick asks `tick` (an arming ramp that ended, then the
command) and, once those actions ran, `settle` (a start or stop ramp that ended during the tick).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum, StrEnum


class State(StrEnum):
    """The runtime's states (docs/runtime.md): FAULT and ESTOP latch until an explicit re-arm."""

    DISARMED = "disarmed"
    ARMING = "arming"
    STANDING = "standing"
    STARTING = "starting"
    WALKING = "walking"
    STOPPING = "stopping"
    FAULT = "fault"
    ESTOP = "estop"


ARMED = frozenset({State.ARMING, State.STANDING, State.STARTING, State.WALKING, State.STOPPING})
LATCHED = frozenset({State.FAULT, State.ESTOP})
MOVING = frozenset({State.STARTING, State.WALKING})  # on a gait: a stop or a timeout fades to rest

ALLOWED: dict[State, set[State]] = {
    State.DISARMED: {State.ARMING},
    State.ARMING: {State.STANDING, State.DISARMED},
    State.STANDING: {State.STARTING, State.DISARMED},
    State.STARTING: {State.WALKING, State.STOPPING, State.DISARMED},
    State.WALKING: {State.STOPPING, State.DISARMED},
    State.STOPPING: {State.STANDING, State.STARTING, State.DISARMED},
    State.FAULT: {State.DISARMED},  # via rearm only
    State.ESTOP: {State.DISARMED},  # via rearm only
}


class IllegalTransition(RuntimeError):
    """A transition the table does not allow: a bug in the caller, never a user error."""


class Latched(RuntimeError):
    """`arm()` while an e-stop or fault is latched: the operator must clear it with `rearm()` on purpose."""

    def __init__(self, state: State):
        super().__init__(f"runtime is in {state.value}: call rearm() to clear the latch")


class Action(StrEnum):
    """What the runtime does for a transition. The values say it for a log or a test failure."""

    ARM_BUS = "arm the bus"
    DISARM_BUS = "disarm the bus"
    ESTOP_BUS = "pass the e-stop on to the bus"
    FORGET_COMMAND = "forget the command from before the arm"
    RESET_SELECTION = "selector and closed loop start afresh"
    RESTART_TELEMETRY = "the telemetry timeout counts from the next tick"
    RAMP_TO_REST = "ramp from the measured pose to rest"
    START_DEADMAN = "a command that waited for the arming ramp counts from now"
    FROM_MEASURED = "a new gait generator at the measured pose"
    START_WALKING = "select for the command and fade into it over the ramp"
    SELECT = "select for the command, cross-fade on a change"
    STOP_WALKING = "fade to rest"
    WALK_CLOCK = "the closed loop's cycle samples count from now"
    FAULT_RAMP = "ramp from the last setpoint to rest on fixed poses"
    NOTIFY_FAULT_RAMP = "tell the operator the robot ramps to rest, then disarms"
    RELEASE = "no longer armed: the generator and its primitive are dropped"


class Ramp(Enum):
    """The gait generator's fade at the moment a decision is taken."""

    NONE = "no generator"
    RUNNING = "fading"
    DONE = "settled"


class Source(StrEnum):
    """Where a tick's setpoint comes from."""

    HOLD = "the last setpoint again"  # nothing armed, or no pose to ramp from yet
    MIX = "the gait generator"  # a cross-faded mix of fixed poses (measured, rest) and primitives


@dataclass(frozen=True)
class Mode:
    """The machine's whole state: where it is, why, and the reason of a software fault whose ramp to rest is
    running (the robot is fine, the software around it is not: ramp, then disarm)."""

    state: State = State.DISARMED
    reason: str = ""
    fault_ramp: str | None = None

    @property
    def armed(self) -> bool:
        """Whether the robot side may follow setpoints (arming through stopping); the latched states are not
        armed."""
        return self.state in ARMED

    @property
    def latched(self) -> bool:
        """Whether a fault or e-stop holds the machine until an explicit `rearm()`."""
        return self.state in LATCHED

    @property
    def obeys_commands(self) -> bool:
        """Whether the command and its dead-man timeout count this tick: not while arming (a command waits
        for the ramp), not during a fault's ramp (nothing but rest follows), not while disarmed."""
        return self.armed and self.state != State.ARMING and self.fault_ramp is None


@dataclass(frozen=True)
class Transition:
    """`old` -> `new`, with what to do before the change is committed and after it."""

    old: Mode
    new: Mode
    actions: tuple[Action, ...] = ()
    after: tuple[Action, ...] = ()

    @property
    def moved(self) -> bool:
        """Whether the state changes (a `stay` with actions only does not): the runtime logs a `state`
        event only for a transition that moved."""
        return self.old.state != self.new.state


def stay(m: Mode, *actions: Action) -> Transition:
    """No change of state (the reason stays), only actions."""
    return Transition(m, m, actions)


def _entry(old: State, new: State) -> tuple[Action, ...]:
    """What entering `new` from `old` always implies, whatever caused it."""
    if new == State.ARMING:
        return (Action.RESTART_TELEMETRY,)
    if new == State.STANDING and old == State.ARMING:
        return (Action.START_DEADMAN,)
    if new == State.WALKING:
        return (Action.WALK_CLOCK,)
    if new not in ARMED:
        return (Action.RELEASE,)
    return ()


def to(m: Mode, new: State, reason: str, actions: tuple[Action, ...] = (),
       after: tuple[Action, ...] = ()) -> Transition:
    """`m` -> `new`, checked against `ALLOWED`. Any state may latch; an e-stop is never downgraded to a
    fault, and a transition to the state it is in changes nothing but runs its actions."""
    old = m.state
    if new == old or (new in LATCHED and old == State.ESTOP):
        return Transition(m, m, actions, after)
    if new not in LATCHED and new not in ALLOWED[old]:
        raise IllegalTransition(f"{old.value} -> {new.value}")
    fault_ramp = m.fault_ramp if new in ARMED else None
    return Transition(m, Mode(new, reason, fault_ramp), actions + _entry(old, new), after)


# -- the operator's inputs ---------------------------------------------------------------------------
def arm(m: Mode, bus_armed: bool = False) -> Transition:
    """Disarmed -> arming; armed: nothing; latched: refused (`Latched`). A command given before the arm
    is forgotten, so the robot walks only on one given from now on. `bus_armed`: the bus was armed already
    (a re-arm arms it while the latch still holds, so a refusal leaves the latch as it was)."""
    if m.latched:
        raise Latched(m.state)
    if m.state != State.DISARMED:
        return stay(m)
    tell = () if bus_armed else (Action.ARM_BUS,)
    return to(m, State.ARMING, "arm", (*tell, Action.FORGET_COMMAND, Action.RESET_SELECTION))


def rearm(m: Mode) -> Transition:
    """The one way out of a latch: to disarmed (the runtime then arms, ramping from wherever it is)."""
    return to(m, State.DISARMED, "rearm") if m.latched else stay(m)


def disarm(m: Mode) -> Transition:
    """Armed -> disarmed, telling the bus; a latch stays (disarming does not clear it)."""
    return to(m, State.DISARMED, "disarm", (Action.DISARM_BUS,)) if m.armed else stay(m)


def estop(m: Mode) -> Transition:
    """From any state: latch first, then tell the bus (if the bus cannot be told, the host has latched)."""
    return to(m, State.ESTOP, "estop", after=(Action.ESTOP_BUS,))


def fault(m: Mode, reason: str) -> Transition:
    """A fault that disarms now: the robot's state is unknown (telemetry, bus health, a fall)."""
    if m.state == State.FAULT:
        return stay(m)
    return to(m, State.FAULT, reason, (Action.DISARM_BUS,))


def disarm_failed(t: Transition, error: str) -> Transition:
    """`t` after its `DISARM_BUS` raised: a disarm becomes a fault with the bus's error as its reason; a
    fault keeps its reason and adds the error."""
    if t.new.state == State.FAULT:
        return replace(t, new=replace(t.new, reason=f"{t.new.reason}; {error}"))
    if t.new.state == State.DISARMED:
        return to(t.old, State.FAULT, error, (Action.DISARM_BUS,))
    return t


def software_fault(m: Mode, reason: str) -> Transition:
    """A fault of the software around the robot (library contents, a callback, an exception from the bus):
    the robot itself is fine, so ramp to rest from the last setpoint on fixed poses (the gait that failed
    is not used again) and disarm when the ramp ends. A second one during the ramp disarms at once; one
    while nothing is armed latches a fault (unless something is latched already)."""
    if not m.armed:
        return stay(m) if m.latched else to(m, State.FAULT, reason)
    if m.fault_ramp is not None:
        return fault(m, f"{m.fault_ramp}; then {reason}")
    ramping = replace(m, fault_ramp=reason)
    notify = (Action.NOTIFY_FAULT_RAMP,)  # after the state moved, as the operator would see it
    if m.state in MOVING:
        return replace(to(ramping, State.STOPPING, f"fault: {reason}", (Action.FAULT_RAMP,), notify), old=m)
    return Transition(m, ramping, (Action.FAULT_RAMP,), notify)


# -- one tick ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TickInput:
    """What a tick's decisions depend on, as the runtime measured it at the start of the tick."""

    ramp: Ramp  # the gait generator's fade
    pose_known: bool  # a measured joint state exists (the arming ramp starts from it)
    go: bool  # the command in force asks to walk: fresh (the dead-man's verdict) and not a stop
    timed_out: bool  # the command's dead-man timeout fired (why a walk stops)


@dataclass(frozen=True)
class Plan:
    """A tick's transitions, in order, where its setpoint comes from, and a transition due once that
    setpoint is out (a fault's ramp sends its last pose, rest, and then disarms)."""

    steps: tuple[Transition, ...] = ()
    source: Source = Source.MIX
    after_send: Transition | None = None


def tick(m: Mode, x: TickInput) -> Plan:
    """The tick's decisions before its setpoint: an arming ramp that ended (the command then applies in the
    same tick), and what the command asks of the state it is in."""
    if not m.armed:
        return Plan(source=source(m))
    if m.fault_ramp is not None:
        if x.ramp is Ramp.NONE:
            return Plan((fault(m, m.fault_ramp),), Source.HOLD)
        return Plan(after_send=fault(m, m.fault_ramp) if x.ramp is Ramp.DONE else None)
    steps: list[Transition] = []
    if m.state == State.ARMING:
        if x.ramp is Ramp.NONE:
            if not x.pose_known:
                return Plan(source=Source.HOLD)
            return Plan((stay(m, Action.RAMP_TO_REST),))
        if x.ramp is Ramp.RUNNING:
            return Plan()
        steps.append(to(m, State.STANDING, "ramped to rest"))
        m = steps[-1].new
    if m.state == State.STANDING and x.go:
        steps.append(to(m, State.STARTING, "command", (Action.FROM_MEASURED, Action.START_WALKING)))
    elif m.state in MOVING:
        if x.go:
            steps.append(stay(m, Action.SELECT))
        else:
            why = "command timeout" if x.timed_out else "stop command"
            steps.append(to(m, State.STOPPING, why, (Action.STOP_WALKING,)))
    elif m.state == State.STOPPING and x.go:
        steps.append(to(m, State.STARTING, "command", (Action.START_WALKING,)))
    return Plan(tuple(steps))


def settle(m: Mode, ramp: Ramp) -> Transition | None:
    """After the tick's actions: a ramp into the gait or to rest that has ended. Asked after the selection
    because a switch during `starting` restarts the fade; a fade begun in this tick has not ended."""
    if m.fault_ramp is not None or ramp is not Ramp.DONE:
        return None
    if m.state == State.STARTING:
        return to(m, State.WALKING, "ramped into the gait")
    if m.state == State.STOPPING:
        return to(m, State.STANDING, "ramped to rest")
    return None


def source(m: Mode) -> Source:
    """Which setpoint a state sends: disarmed, e-stopped or faulted hold the last one; every armed state
    sends the gait generator's mix (the arming ramp, rest, the start ramp, the gait, the stop ramp)."""
    return Source.MIX if m.armed else Source.HOLD


class StateMachine:
    """The runtime's current `Mode` and the transition due after this tick's send; `go` is the checked
    direct transition (no actions) for the one place that must latch without any: a failing fault handler."""

    def __init__(self) -> None:
        self.mode = Mode()
        self.after_send: Transition | None = None

    @property
    def state(self) -> State:
        """The current state (a shortcut to `mode.state`, which the rest of the mode goes with)."""
        return self.mode.state

    @property
    def reason(self) -> str:
        """Why the machine is where it is (a fault's or e-stop's cause), as the report and the log show it."""
        return self.mode.reason

    @property
    def fault_ramp(self) -> str | None:
        """The reason of a software fault whose ramp to rest is running; None when no such ramp is."""
        return self.mode.fault_ramp

    @property
    def armed(self) -> bool:
        """See `Mode.armed`: whether the robot side may follow setpoints now."""
        return self.mode.armed

    @property
    def latched(self) -> bool:
        """See `Mode.latched`: whether only an explicit `rearm()` leaves the current state."""
        return self.mode.latched

    def commit(self, t: Transition) -> None:
        """Take `t`'s new mode (after its actions ran); a transition due after a send ends with the arming."""
        self.mode = t.new
        if not t.new.armed:
            self.after_send = None

    def go(self, new: State, reason: str = "") -> tuple[State, State]:
        """Move to `new` without actions (checked as `to` checks); (old, new state) as they ended up."""
        t = to(self.mode, new, reason)
        self.commit(t)
        return t.old.state, t.new.state
