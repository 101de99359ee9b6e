"""The recorder's method set as a `typing.Protocol`, and the one recorder that does nothing.

`RecorderLike` is the one definition of what a recorder is: `record.Recorder` (MCAP + Rerun), the live
stream, the runtime's report sink and every wrapper around them implement it, and the runtime's guard and
fan-out take their method names from it (`RECORDER_METHODS`). All of this lives apart from
`record.recorder` so that the runtime, the benchmarks and `dyret --help` can name them without importing MuJoCo, mcap or Rerun (`tests/test_design.py` checks the import cost).
"""

from __future__ import annotations

from typing import Any, Protocol, Self, runtime_checkable

import numpy as np

from dyretkit.robot.state import BodyState, ImuSample, JointState, PoseSample


@runtime_checkable
class RecorderLike(Protocol):
    """What a stage may call on the recorder it was handed (the recorder is handed messages; it asks for
    nothing). `record.Recorder` and `NullRecorder` both satisfy it. Every call carries the time the caller
    observed (`clock.now_ns`, or the simulation's), and that is the time the log records: a message handed
    late (a CAN receive thread) still sits where it happened."""

    def command(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """The velocity the operator asked for (m/s, rad/s), before selection: /command, so a log shows
        what was wanted next to what the robot did (`achieved`)."""
        ...

    def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None:
        """The runtime changed primitive (`from_id` None at the first; `info`: the selection's details):
        the one event that explains a change of gait in a plot."""
        ...

    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        """The joint targets (rad, canonical order) sent to the bus this tick, after the safety layer:
        what the servos were told, to compare with `joint_state`."""
        ...

    def joint_state(self, t_ns: int, state: JointState) -> None:
        """What the bus measured; temperatures and fault bits, where the bus reports them, go to
        /servo_status so a thermal cut-out can be read after the run."""
        ...

    def body(self, t_ns: int, body: BodyState) -> None:
        """The chassis pose and twist (world frame) a simulator knows (truth: for a lab's log, never /tf)."""
        ...

    def odom(self, t_ns: int, position: np.ndarray, quaternion: np.ndarray, velocity: np.ndarray,
             angular_velocity: np.ndarray, pose_covariance: np.ndarray, twist_covariance: np.ndarray) -> None:
        """The robot's own estimate of its body (dyretkit.estimate): position (odom frame, m), orientation
        (w x y z), velocity and angular velocity (base_link frame) and their 6x6 covariances, on `/odom`
        (nav_msgs/Odometry, odom -> base_link) and as odom -> base_link on /tf (REP 105)."""
        ...

    def imu(self, t_ns: int, sample: ImuSample) -> None:
        """One IMU sample as the sensors delivered it (noise, drift and all): /imu, `sensor_msgs/Imu` in
        base_link, so an estimate can be re-run from the log and checked against /ground_truth/odom."""
        ...

    def mocap(self, t_ns: int, pose: PoseSample) -> None:
        """One motion-capture pose the runtime was handed: /mocap/pose, `geometry_msgs/PoseStamped` in the
        capture system's frame (`mocap`), where a lab streams one (`--mocap KEY`)."""
        ...

    def ground_truth(self, t_ns: int, body: BodyState) -> None:
        """The simulator's true body state, for scoring only (never the runtime's input): /ground_truth/odom,
        `nav_msgs/Odometry` world -> base_link with the twist in base_link (REP 105)."""
        ...

    def achieved(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """The velocity the robot delivered (m/s, rad/s), beside `command`: how well the gait followed the
        operator, readable from the log alone."""
        ...

    def event(self, t_ns: int, kind: str, info: dict) -> None:
        """Anything that is not a stream (state change, clamp, watchdog, fall, e-stop): one JSON line on
        /events, and a warning or error in /diagnostics for the kinds that are."""
        ...

    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        """The control loop's own timing per tick, so a late tick in the log is told from a slow robot."""
        ...

    def can_frame(self, t_ns: int, arbitration_id: int, data: bytes, is_rx: bool,
                  is_fd: bool = False) -> None:
        """One raw CAN frame in either direction: the bus's traffic can be decoded again later with the
        DBC, independent of the codec that ran."""
        ...

    def bus_health(self, t_ns: int, health: Any) -> None:
        """The bus's `BusHealth` (typed `Any` here: the record stage does not import the bus stage); kept
        for the next /diagnostics, not logged alone."""
        ...

    def adaptation(self, t_ns: int, summary: dict) -> None:
        """The adaptation's posterior after an update (`runtime.adaptation.Adaptation.summary`): what the
        runtime learned about this robot, for the adaptation view."""
        ...

    def flush(self) -> None:
        """Make what was handed so far durable (the MCAP chunk closed): a killed run keeps what was
        flushed."""
        ...

    def close(self) -> None:
        """Finish the log (idempotent): a log not closed is still readable up to its last flush."""
        ...


class NullRecorder(RecorderLike):
    """The recorder when no logging was asked for: same methods, no work, so a stage calls its recorder
    unconditionally instead of testing for one on every tick."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def command(self, t_ns: int, speed: float, turn_rate: float) -> None: ...
    def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None: ...
    def setpoints(self, t_ns: int, position: np.ndarray) -> None: ...
    def joint_state(self, t_ns: int, state: JointState) -> None: ...
    def body(self, t_ns: int, body: BodyState) -> None: ...
    def imu(self, t_ns: int, sample: ImuSample) -> None: ...
    def mocap(self, t_ns: int, pose: PoseSample) -> None: ...
    def ground_truth(self, t_ns: int, body: BodyState) -> None: ...
    def odom(self, t_ns: int, position: np.ndarray, quaternion: np.ndarray, velocity: np.ndarray,
             angular_velocity: np.ndarray, pose_covariance: np.ndarray, twist_covariance: np.ndarray) -> None: ...
    def achieved(self, t_ns: int, speed: float, turn_rate: float) -> None: ...
    def event(self, t_ns: int, kind: str, info: dict) -> None: ...
    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None: ...
    def can_frame(self, t_ns: int, arbitration_id: int, data: bytes, is_rx: bool,
                  is_fd: bool = False) -> None: ...
    def bus_health(self, t_ns: int, health: Any) -> None: ...
    def adaptation(self, t_ns: int, summary: dict) -> None: ...
    def flush(self) -> None: ...
    def close(self) -> None: ...
    def discard(self) -> None: ...


# the calls a stage makes while it runs, in the Protocol's order (`close` belongs to whoever opened it)
RECORDER_METHODS: tuple[str, ...] = tuple(
    name for name, value in vars(RecorderLike).items()
    if callable(value) and not name.startswith("_") and name != "close")
