"""The topics that let a viewer with no dyretkit draw a run: `/robot_description`, `/tf_static`, `/tf` and
`/diagnostics` (docs/logging.md, "For other viewers").

`/tf` repeats what `/joint_states` and `/odom` already hold, in the form ROS tools read: one transform
per moving joint (parent link -> child link, from the measured joint position and the URDF's joint table)
and `odom -> base` from the robot's own estimate (REP 105). The joint transforms are one numpy expression
and one template fill per tick (`cdr.TFMessageEncoder`), so the cost stays a few microseconds.
"""

from __future__ import annotations

from collections import Counter
from typing import Protocol

import mujoco
import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

from dyretkit.record.cdr import TFMessageEncoder, string_msg
from dyretkit.record.mcap_log import NS, header
from dyretkit.record.schemas import BASE_FRAME, MSGDEFS, ODOM_FRAME, RUN_TOPICS
from dyretkit.robot.urdf import RobotDescription, robot_description

DIAG_PERIOD_NS = NS  # one DiagnosticArray per second of log time, as ROS's diagnostic_updater publishes
OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels
HARDWARE_ID = "dyret"
ALARM_STATES = {"fault", "estop"}
WARN_EVENTS = {"clamp", "watchdog", "fall", "sensor_rejected", "imu_stale"}  # the last two: docs/sensing.md


class CdrWriter(Protocol):
    """Where RobotTopics puts its messages: `McapLog` for the run log, the live stream's publishers for
    `dyret serve` (one encoding path for both, so the live view shows what the log holds)."""

    def write_cdr(self, topic: str, data: bytes, t_ns: int) -> None:
        """Put one already-encoded message on a topic at `t_ns`."""
        ...


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of w x y z quaternions, row by row."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


class JointTransforms:
    """Joint positions (canonical order) -> the (n, 7) transforms parent link -> child link (x y z, x y z w).

    The child's rotation is q_body * (cos q/2, sin q/2 * axis) = cos(q/2) * q_body + sin(q/2) * (q_body * axis):
    both terms are fixed per joint, so a tick costs a sin, a cos and two products."""

    def __init__(self, description: RobotDescription):
        joints = description.joints
        self.frames = [(j.parent, j.child) for j in joints]
        q_body = np.array([j.quat for j in joints], dtype=np.float64)
        pure_axis = np.concatenate([np.zeros((len(joints), 1)), [j.axis for j in joints]], axis=1)
        wxyz_to_xyzw = [1, 2, 3, 0]
        self._cos_term = q_body[:, wxyz_to_xyzw]
        self._sin_term = quat_mul(q_body, pure_axis)[:, wxyz_to_xyzw]
        self._values = np.zeros((len(joints), 7))
        self._values[:, :3] = [j.pos for j in joints]

    def __call__(self, position: np.ndarray) -> np.ndarray:
        half = 0.5 * np.asarray(position, dtype=np.float64)
        self._values[:, 3:] = np.cos(half)[:, None] * self._cos_term + np.sin(half)[:, None] * self._sin_term
        return self._values


class Diagnostics:
    """Loop, bus and runtime health folded into one DiagnosticArray per period of log time."""

    def __init__(self, bus: str = ""):
        self.bus = bus
        self.next_t: int | None = None
        self.state = "unknown"
        self.health = None  # the newest dyretkit.bus.base.BusHealth the runtime handed over
        self.events_total: Counter[str] = Counter()
        self.can: Counter[str] = Counter()
        self.overruns_total = 0
        self.ticks_total = 0
        self._reset_window()

    def _reset_window(self) -> None:
        # running sums, not lists: the tick that publishes must not pay for statistics over a second of ticks
        self.ticks = 0
        self.period_sum = self.period_max = 0
        self.jitter_sum = self.jitter_max = 0
        self.overruns = 0
        self.events: Counter = Counter()

    def loop(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> bool:
        """One tick's timing; True when a DiagnosticArray is due."""
        jitter_ns = abs(jitter_ns)
        self.ticks += 1
        self.period_sum += period_ns
        self.jitter_sum += jitter_ns
        if period_ns > self.period_max:
            self.period_max = period_ns
        if jitter_ns > self.jitter_max:
            self.jitter_max = jitter_ns
        self.ticks_total += 1
        if overrun:
            self.overruns += 1
            self.overruns_total += 1
        if self.next_t is None:
            self.next_t = t_ns + DIAG_PERIOD_NS
        return t_ns >= self.next_t

    def event(self, kind: str, info: dict) -> None:
        """Count an event for this period's /diagnostics, and follow the runtime's state from the state
        events."""
        self.events[kind] += 1
        self.events_total[kind] += 1
        if kind == "state" and "to" in info:
            self.state = str(info["to"])

    def message(self, t_ns: int) -> dict:
        """The DiagnosticArray (mcap_ros2 dict form) for the window that ends now; starts the next window."""
        status = [self._loop_status(), self._bus_status(), self._runtime_status()]
        self.next_t = t_ns + DIAG_PERIOD_NS
        self._reset_window()
        return {"header": header(t_ns, BASE_FRAME), "status": status}

    @staticmethod
    def _status(level: int, name: str, message: str, values: dict) -> dict:
        return {"level": level, "name": name, "message": message, "hardware_id": HARDWARE_ID,
                "values": [{"key": k, "value": str(v)} for k, v in values.items()]}

    def _loop_status(self) -> dict:
        n = self.ticks
        values: dict[str, int | str] = {"ticks": n, "overruns": self.overruns, "overruns_total": self.overruns_total,
                  "ticks_total": self.ticks_total}
        if not n:
            return self._status(STALE, "dyret/control_loop", "no ticks in this period", values)
        values.update({"period_mean_ms": f"{self.period_sum / n / 1e6:.3f}",
                       "period_max_ms": f"{self.period_max / 1e6:.3f}",
                       "jitter_mean_ms": f"{self.jitter_sum / n / 1e6:.3f}",
                       "jitter_max_ms": f"{self.jitter_max / 1e6:.3f}"})
        if self.overruns:
            return self._status(WARN, "dyret/control_loop", f"{self.overruns} overrun(s) of {n} ticks", values)
        return self._status(OK, "dyret/control_loop", f"{n} ticks, no overrun", values)

    def _bus_status(self) -> dict:
        values: dict = {"can_tx_frames": self.can["tx"], "can_rx_frames": self.can["rx"]} if self.can else {}
        name = f"dyret/bus{'/' + self.bus if self.bus else ''}"
        h = self.health
        if h is None:
            return self._status(STALE, name, "no health report yet (the runtime reports it while armed)", values)
        values.update(h.counters)
        if not h.ok:
            return self._status(ERROR, name, "; ".join(h.faults) or "not ok", values)
        return self._status(OK, name, "ok", values)

    def _runtime_status(self) -> dict:
        values = {"state": self.state, **{f"events_{k}": v for k, v in sorted(self.events_total.items())}}
        if self.state in ALARM_STATES:
            return self._status(ERROR, "dyret/runtime", f"state {self.state}", values)
        warned = {k: n for k, n in self.events.items() if k in WARN_EVENTS}
        if warned:
            text = ", ".join(f"{n} {k}" for k, n in sorted(warned.items()))
            return self._status(WARN, "dyret/runtime", f"state {self.state}; {text} in this period", values)
        return self._status(OK, "dyret/runtime", f"state {self.state}", values)


class RobotTopics:
    """Writes the viewer topics of one run log into its McapLog."""

    def __init__(self, mcap: CdrWriter, model: mujoco.MjModel, bus: str = ""):
        self.mcap = mcap
        self.description = robot_description(model)
        self.joint_tf = JointTransforms(self.description)
        self._joints = TFMessageEncoder(self.joint_tf.frames)
        self._base = TFMessageEncoder([(ODOM_FRAME, self.description.root)])
        self._base_values = np.zeros((1, 7))
        fixed = self.description.fixed
        self._static = TFMessageEncoder([(f.parent, f.child) for f in fixed])
        self._static_values = np.array([[*f.pos, *f.quat[[1, 2, 3, 0]]] for f in fixed]).reshape(-1, 7)
        self.diagnostics = Diagnostics(bus)
        # mcap_ros2's writer compiles a type's encoder at its first message: 1-2 ms in the control loop's
        # second-one tick. Compiled here instead (the same function the writer uses).
        kind = RUN_TOPICS["/diagnostics"]
        self._diag = serialize_dynamic(kind, MSGDEFS[kind])[kind]
        self.last_t: int | None = None

    def start(self, t_ns: int) -> None:
        """The latched topics, stamped with the run's first message time (not the wall clock at open: a
        lockstep simulator's clock starts near zero, and Rerun would draw a timeline from 1970)."""
        self.mcap.write_cdr("/robot_description", string_msg(self.description.urdf), t_ns)
        self.mcap.write_cdr("/tf_static", self._static(t_ns, self._static_values), t_ns)

    def joints(self, t_ns: int, position: np.ndarray) -> None:
        """The moving joints' transforms on /tf from measured positions."""
        self.mcap.write_cdr("/tf", self._joints(t_ns, self.joint_tf(position)), t_ns)

    def base(self, t_ns: int, position: np.ndarray, quat_wxyz: np.ndarray) -> None:
        """The odom-to-base transform on /tf from the robot's estimate (REP 105; simulator truth never goes
        to /tf)."""
        v = self._base_values[0]
        v[:3] = position
        v[3:6] = quat_wxyz[1:]
        v[6] = quat_wxyz[0]
        self.mcap.write_cdr("/tf", self._base(t_ns, self._base_values), t_ns)

    def loop(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        """Fold a tick's timing into /diagnostics, published once per period of log time."""
        self.last_t = t_ns
        if self.diagnostics.loop(t_ns, period_ns, jitter_ns, overrun):
            self.mcap.write_cdr("/diagnostics", self._diag(self.diagnostics.message(t_ns)), t_ns)

    def close(self) -> None:
        """The last, partial window (a run shorter than a second still gets one DiagnosticArray)."""
        if self.last_t is not None and self.diagnostics.ticks:
            self.mcap.write_cdr("/diagnostics", self._diag(self.diagnostics.message(self.last_t)), self.last_t)
