"""The contract between the runtime and a backend. Arrays are in the canonical joint order of
models/dyret.yaml (never servo-id order: a backend maps ids itself). Times are integer nanoseconds on
one monotonic clock (`dyretkit.clock.now_ns`) unless a lockstep backend says it runs simulated time."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from dyretkit.robot.state import (  # re-exported: the bus carries them
    BodyState,
    ImuSample,
    JointState,
    PoseSample,
)

__all__ = ["ArmRefused", "BodyState", "Bus", "BusHealth", "Feedback", "ImuSample", "JointCommand", "JointState", "PoseSample"]


class ArmRefused(RuntimeError):
    """A bus that will not arm now, and why (the CAN host's faults have not cleared). Raised rather than
    returned quietly: the runtime keeps its latch and its reason only if it learns of the refusal before it
    commits the arm (a quiet return used to clear an e-stop into `arming`, then a fault naming the bus)."""


@dataclass
class JointCommand:
    """Position setpoints that have already passed the runtime's safety layer."""

    t_ns: int
    position: np.ndarray  # (12,) rad
    seq: int = 0


@dataclass
class BusHealth:
    """What a backend says about itself each tick: the runtime faults on `ok` False with the `faults` as
    the reason, and logs the backend's counters, so a run shows why it stopped."""

    ok: bool
    faults: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)


@dataclass
class Feedback:
    """Everything one exchange with the robot brings back, read together after the setpoints went out, so
    that a backend drains its receive queue, checks its timeouts and sends its heartbeat once per tick
    (moteus's `Transport.cycle` returns its servos' replies the same way)."""

    joints: JointState | None
    body: BodyState | None
    health: BusHealth
    imu: ImuSample | None = None  # the newest IMU reading, where the bus carries one (issue 25)
    mocap: PoseSample | None = None  # the newest motion-capture pose, where a lab streams one


class Bus(ABC):
    """One backend. Lockstep backends advance their simulation by one control period per `send` (or per
    `cycle` with a command)."""

    name: str = "bus"
    lockstep: bool = False

    @abstractmethod
    def open(self) -> None:
        """Acquire the backend (a CAN interface, a simulation) before the first tick; opening an open bus
        does nothing, so `with bus:` around an already opened bus is safe."""

    @abstractmethod
    def close(self) -> None:
        """Release what `open` acquired; closing a closed bus does nothing, so a cleanup path may always call
        it."""

    @abstractmethod
    def send(self, command: JointCommand) -> None:
        """Hand one tick's setpoints to the servos (non-blocking on a real bus)."""

    @abstractmethod
    def receive(self) -> JointState | None:
        """The freshest joint state, or None if nothing has arrived yet. Never blocks long."""

    def body(self) -> BodyState | None:
        """The body's pose and velocity, where the backend knows them (loopback); None otherwise."""
        return None

    def estop(self) -> None:
        """Tell the robot side to stop now (latched on that side too): the servos freeze at the pose measured
        as they stop, and a repeated e-stop keeps that hold (docs/decisions/0025). Default: nothing to tell."""

    def arm(self) -> None:
        """Tell the robot side that setpoints may be followed (after an explicit re-arm). A backend that
        cannot arm now raises (`ArmRefused`, with the reason); it never returns without arming."""

    def disarm(self) -> None:
        """Tell the robot side to stop following setpoints and hold the pose measured as it stops."""

    @abstractmethod
    def health(self) -> BusHealth:
        """The backend's own verdict and counters now: the runtime faults on `ok` False with the `faults` as
        the reason."""

    def cycle(self, command: JointCommand | None) -> Feedback:
        """One tick's exchange: send `command` (None sends nothing: a read after the bus was told something
        out of band, or before the first setpoint), then return what the robot reports. The runtime calls
        this once per tick and acts on the feedback in the next tick. This default is built from `send`,
        `receive`, `body` and `health` so a third-party backend works unchanged; the shipped backends
        implement it directly so their housekeeping runs once."""
        if command is not None:
            self.send(command)
        return Feedback(self.receive(), self.body(), self.health())

    def __enter__(self) -> Bus:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
