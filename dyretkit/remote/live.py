"""The live stream: what the run log holds, as it happens, to every connected viewer or ROS 2 system.

`LiveStream` takes the recorder's calls (the runtime does not know it exists) and publishes the same
CDR messages, under the same topic names and ROS 2 types as run.mcap, to its sinks: Foxglove WebSocket
channels and zenoh publishers. One encoder for the log and the stream (`dyretkit.record.cdr`, and the
log's own `RobotTopics` for the URDF and /tf), so a Foxglove layout made on a log works live and the
reverse. `Tee` puts it beside the run's recorder.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, Protocol

import mujoco
import numpy as np

from dyretkit.clock import EpochStamps, stamped
from dyretkit.record.cdr import (
    ImuEncoder,
    JointStateEncoder,
    OdometryEncoder,
    StampedDoublesEncoder,
    odometry_values,
    string_msg,
)
from dyretkit.record.mcap_log import json_text
from dyretkit.record.null import RecorderLike
from dyretkit.record.robot_topics import RobotTopics
from dyretkit.record.schemas import BASE_FRAME, LATCHED_TOPICS, MSGDEFS, ODOM_FRAME, RUN_TOPICS
from dyretkit.robot import build_model, load_meta
from dyretkit.robot.imu_noise import DRIVER_COVARIANCE
from dyretkit.robot.state import ImuSample, JointState

# The run log's topics that go live. Not the raw CAN frames (a thousand a second, for a bus analyser, not
# a dashboard), servo status or loop timing (the log keeps them; the live view shows their consequences).
# The robot in 3D for a viewer without dyretkit (Foxglove's 3D panel, RViz through the bridge): the URDF and
# the fixed frames (latched: re-sent to a viewer that subscribes later) and /tf per joint state and estimate.
# /adaptation (per gait cycle, under --adapt): what adaptation learned and the prior it adapts on top of (the
# chosen condition and every prior's weight, issue 27), so a dashboard sees which condition explains the robot.
LIVE_TOPICS = ("/command", "/achieved", "/primitive/switch", "/joint_setpoints", "/joint_states",
               "/odom", "/imu", "/events", "/adaptation", "/robot_description", "/tf_static", "/tf")

# Live only (not in the log, whose /events already hold every change): the state and the gate's view,
# twice a second and on every change, so that a viewer connecting late sees where the robot is at once.
STATUS_TOPICS = {"/dyret/state": "std_msgs/msg/String",    # the state name: walking, estop, ...
                 "/dyret/remote": "std_msgs/msg/String"}   # JSON: owner, accepted, rejected counts

Publish = Callable[[bytes, int], None]  # may carry `wanted() -> bool`: has this topic any subscriber now?


def _always() -> bool:
    return True


def watched(publish: Publish, wanted: Callable[[], bool]) -> Publish:
    """`publish` that can also say whether anyone listens now (`publish.wanted()`): a sink that can tell
    saves the stream encoding /tf for nobody; a plain function (a sink that cannot) is taken as wanted."""
    # an optional attribute on a function is what a Callable type cannot say; the one place it is set
    publish.wanted = wanted  # type: ignore[attr-defined]
    return publish


class Sink(Protocol):
    """Where the live stream publishes (the Foxglove server, a zenoh session): one method, so `LiveStream`
    encodes each message once for every sink."""

    def declare(self, topic: str, datatype: str, msgdef: str, latched: bool = False) -> Publish:
        """A publisher for `topic`. A latched topic's last message must reach a subscriber that comes later
        (ROS's transient-local durability): the sink keeps it and re-sends it its own way."""
        ...


def robot_root(model: mujoco.MjModel | None) -> str:
    """The chassis link's name (`/odom`'s child frame) when no RobotTopics was made for the stream."""
    from dyretkit.robot.urdf import robot_description

    return robot_description(model if model is not None else build_model()).root


class _Writer:
    """What RobotTopics writes into (McapLog's one method), published instead: the log's code, live."""

    def __init__(self, send: Callable[[str, bytes, int], None]):
        self.write_cdr = send


class LiveStream:
    """The recorder interface (dyretkit.record.NullRecorder's methods), published instead of written."""

    def __init__(self, sinks: Iterable[Sink], topics: Iterable[str] = LIVE_TOPICS,
                 model: mujoco.MjModel | None = None, stamps: EpochStamps | None = None):
        """`model`: the run's compiled model (its leg lengths), as the recorder gets it; the URDF and /tf
        are made from it by the recorder's own RobotTopics. `stamps`: the run log's, so a live message and
        its logged copy carry one stamp (a stream of its own otherwise)."""
        self.joints = load_meta().joints
        self.stamps = stamps if stamps is not None else EpochStamps()
        self._joints = JointStateEncoder(self.joints, BASE_FRAME)
        self._twist = StampedDoublesEncoder(6, BASE_FRAME)
        self._imu = ImuEncoder(BASE_FRAME, DRIVER_COVARIANCE)
        self._pub: dict[str, list[Publish]] = {}
        sinks = list(sinks)
        topics = tuple(topics)
        for topic in topics:
            datatype = RUN_TOPICS[topic]
            latched = topic in LATCHED_TOPICS
            self._pub[topic] = [s.declare(topic, datatype, MSGDEFS[datatype], latched=latched) for s in sinks]
        for topic, datatype in STATUS_TOPICS.items():
            self._pub[topic] = [s.declare(topic, datatype, MSGDEFS[datatype]) for s in sinks]
        self.sent: dict[str, int] = dict.fromkeys(self._pub, 0)
        self.robot: RobotTopics | None = None
        if "/tf" in topics or "/robot_description" in topics:
            self.robot = RobotTopics(_Writer(self._send), model if model is not None else build_model())
        self._started = self.robot is None
        root = self.robot.description.root if self.robot is not None else robot_root(model)
        self._odom = OdometryEncoder(ODOM_FRAME, root)

    def _wanted(self, topic: str) -> bool:
        """Whether any sink has a subscriber on `topic` (a sink that cannot tell says yes): /tf is computed
        and encoded only then, as it doubled the stream's cost per tick with nobody watching."""
        return any(getattr(p, "wanted", _always)() for p in self._pub.get(topic, ()))

    def _start(self, t_ns: int) -> None:
        """The latched topics just before the first message, with its time (as the log writes them)."""
        self._started = True
        if self.robot is not None:
            self.robot.start(t_ns)

    def _send(self, topic: str, data: bytes, t_ns: int) -> None:
        pubs = self._pub.get(topic)
        if not pubs:
            return
        for p in pubs:
            p(data, t_ns)
        self.sent[topic] += 1

    @stamped
    def command(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """The commanded velocity on /command, as the log encodes it."""
        self._send("/command", self._twist(t_ns, speed, 0.0, 0.0, 0.0, 0.0, turn_rate), t_ns)

    @stamped
    def achieved(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """The delivered velocity on /achieved."""
        self._send("/achieved", self._twist(t_ns, speed, 0.0, 0.0, 0.0, 0.0, turn_rate), t_ns)

    @stamped
    def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None:
        """A primitive switch on /primitive/switch."""
        self._send("/primitive/switch", string_msg(json_text({"from": from_id, "to": to_id, **info})), t_ns)

    @stamped
    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        """Joint setpoints on /joint_setpoints (the latched topics go out first, at the first message)."""
        if not self._started:
            self._start(t_ns)
        self._send("/joint_setpoints", self._joints(t_ns, position), t_ns)

    @stamped
    def joint_state(self, t_ns: int, state: JointState) -> None:
        """Measured joints on /joint_states, and /tf from them only while someone subscribes to /tf (computing
        it for nobody doubled the stream's cost per tick)."""
        if not self._started:
            self._start(t_ns)
        self._send("/joint_states", self._joints(t_ns, state.position, state.velocity, state.effort), t_ns)
        if self.robot is not None and self._wanted("/tf"):
            self.robot.joints(t_ns, state.position)

    @stamped
    def odom(self, t_ns: int, position: np.ndarray, quaternion: np.ndarray, velocity: np.ndarray,
             angular_velocity: np.ndarray, pose_covariance: np.ndarray, twist_covariance: np.ndarray) -> None:
        """The estimate on /odom, and odom -> base on /tf while /tf is wanted (as the log writes them)."""
        self._send("/odom", self._odom(t_ns, odometry_values(position, quaternion, velocity, angular_velocity,
                                                             pose_covariance, twist_covariance)), t_ns)
        if self.robot is not None and self._wanted("/tf"):
            self.robot.base(t_ns, position, quaternion)

    @stamped
    def imu(self, t_ns: int, sample: ImuSample) -> None:
        """Each IMU sample the runtime was handed on /imu, as the log encodes it (bus.sensing logs it)."""
        self._send("/imu", self._imu(t_ns, sample), t_ns)

    @stamped
    def event(self, t_ns: int, kind: str, info: dict) -> None:
        """An event on /events."""
        self._send("/events", string_msg(json_text({"kind": kind, **info})), t_ns)

    @stamped
    def adaptation(self, t_ns: int, summary: dict) -> None:
        """The adaptation's posterior after an update on /adaptation, as the log writes it (the JSON of
        `Adaptation.summary`: its `priors` hold the condition in use and every prior's weight)."""
        self._send("/adaptation", string_msg(json_text(summary)), t_ns)

    @stamped
    def status(self, t_ns: int, state: str, remote: dict) -> None:
        """The runtime state and the gate's counters on /dyret/state and /dyret/remote, for the layout's
        status panel."""
        self._send("/dyret/state", string_msg(state), t_ns)
        self._send("/dyret/remote", string_msg(json_text(remote)), t_ns)

    @stamped
    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        """Not a live topic (`LIVE_TOPICS`): the loop's timing is kept by the run log."""

    @stamped
    def can_frame(self, t_ns: int, arbitration_id: int, data: bytes, is_rx: bool, is_fd: bool = False) -> None:
        """Not a live topic: raw CAN frames are kept by the run log."""

    def flush(self) -> None:
        """Nothing to flush: every message went to the sinks when it came."""

    def close(self) -> None:
        """Nothing to close: the sinks belong to whoever made them (`dyret serve`)."""


def _ignore(*args: Any, **kwargs: Any) -> None:
    return None


class Tee:
    """The run's recorder and the live stream as one recorder. A call the stream does not know (a channel
    the recorder gained later) goes to the recorder only; the live side never raises into the control
    loop: a viewer's failure is counted, not propagated. A recorder without one of the live channels (one
    written before the channel existed, such as `imu`) still gets the rest, and the viewers that one."""

    _LIVE = ("command", "achieved", "switch", "setpoints", "joint_state", "odom", "imu", "event", "adaptation")

    def __init__(self, recorder: RecorderLike, live: LiveStream) -> None:
        self.recorder = recorder
        self.live = live
        self.live_errors = 0
        self.last_live_error: str | None = None
        for name in self._LIVE:
            setattr(self, name, self._both(getattr(recorder, name, _ignore), getattr(live, name)))

    def _both(self, rec: Callable[..., None], live: Callable[..., None]) -> Callable[..., None]:
        def call(*args: Any, **kwargs: Any) -> None:
            rec(*args, **kwargs)
            try:
                live(*args, **kwargs)
            except Exception as exc:  # noqa: BLE001 - a viewer must never stop the robot's loop
                self.live_errors += 1
                self.last_live_error = f"{type(exc).__name__}: {exc}"[:200]

        return call

    def __getattr__(self, name: str) -> Any:
        return getattr(self.recorder, name)

    def close(self) -> None:
        """Close the recorder; the live side is closed by whoever opened its sinks."""
        self.recorder.close()
