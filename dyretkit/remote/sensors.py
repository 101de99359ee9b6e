"""External sensor streams over zenoh: DyRET's Xsens driver's `sensor_msgs/Imu` and a lab's motion-capture
`geometry_msgs/PoseStamped`, as a ROS 2 system publishes them through zenoh-bridge-ros2dds (CDR).

One peer session with multicast scouting off, on the endpoints the user names (`--sensor-connect`, by
default the bridge on this machine), as `dyretkit.remote.zenoh_link` opens its own: nothing on the LAN is
heard by accident. Each message is decoded strictly on zenoh's thread and handed to the bus's
`LatestSamples` (which checks its numbers and stamps); anything that does not decode is counted there.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from dyretkit.bus.sensing import LatestSamples
from dyretkit.errors import UserError
from dyretkit.remote.messages import IMU_DOUBLES, POSE_DOUBLES, BadMessage, decode_stamped_doubles
from dyretkit.remote.zenoh_link import DEFAULT_CONNECT, session_config
from dyretkit.robot.state import ImuSample, PoseSample

if TYPE_CHECKING:
    import zenoh

__all__ = ["DEFAULT_CONNECT", "ZenohSensors", "decode_imu", "decode_pose"]


def decode_imu(data: bytes) -> tuple[int, ImuSample]:
    """A CDR sensor_msgs/Imu: (its header stamp, ns; the sample, stamped with that stamp). The covariances
    are read past, not used: the estimator has its own noise model (docs/sensing.md)."""
    stamp, _frame, v = decode_stamped_doubles(data, IMU_DOUBLES, "sensor_msgs/Imu")
    q = np.array([v[3], v[0], v[1], v[2]])  # x y z w on the wire, w x y z here
    return stamp, ImuSample(stamp, q, np.array(v[13:16]), np.array(v[25:28]))


def decode_pose(data: bytes) -> tuple[int, PoseSample]:
    """A CDR geometry_msgs/PoseStamped: (its header stamp, ns; the pose)."""
    stamp, _frame, v = decode_stamped_doubles(data, POSE_DOUBLES, "geometry_msgs/PoseStamped")
    return stamp, PoseSample(stamp, np.array(v[0:3]), np.array([v[6], v[3], v[4], v[5]]))


class ZenohSensors:
    """Subscribers on the IMU key and, optionally, the mocap key, feeding `samples`."""

    def __init__(self, samples: LatestSamples, imu_key: str | None, mocap_key: str | None,
                 connect: list[str] | None = None, listen: list[str] | None = None,
                 config_file: str | None = None):
        import zenoh

        self.samples = samples
        connect = [DEFAULT_CONNECT] if connect is None else connect
        try:
            self.session = zenoh.open(session_config(listen or [], connect, config_file))
        except zenoh.ZError as exc:
            first = str(exc).split(" at /", 1)[0]
            raise UserError(f"zenoh sensors: cannot open a session (connect {connect}, listen {listen or []}): "
                            f"{first}") from None
        self._subs = []
        if imu_key:
            self._subs.append(self.session.declare_subscriber(imu_key, self._on("imu", decode_imu, samples.imu)))
        if mocap_key:
            self._subs.append(self.session.declare_subscriber(mocap_key,
                                                              self._on("mocap", decode_pose, samples.mocap)))

    def _on(self, stream: str, decode: Callable[[bytes], tuple[int, Any]],
            accept: Callable[[Any, int], None]) -> Callable[[zenoh.Sample], None]:
        def handler(sample: zenoh.Sample) -> None:
            try:
                stamp, value = decode(sample.payload.to_bytes())
            except BadMessage as exc:
                self.samples.reject(stream, exc.kind, exc.detail)
                return
            except Exception as exc:  # noqa: BLE001 - whatever a payload does wrong is counted, not raised
                self.samples.reject(stream, "malformed", f"{type(exc).__name__}: {exc}")
                return
            accept(value, stamp)

        return handler

    def close(self) -> None:
        """Undeclare the subscribers and close the session."""
        for s in self._subs:
            s.undeclare()
        self.session.close()
