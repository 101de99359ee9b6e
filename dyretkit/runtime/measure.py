"""What the robot achieved, with the evaluator's definitions applied to the robot's own estimate
(dyretkit.estimate): yaw rate as the wrapped differences of the estimated yaw, speed along the heading."""

from __future__ import annotations

from collections import deque

from dyretkit.estimate import Estimate
from dyretkit.evaluate.config import EvalConfig
from dyretkit.robot.fall import fallen_one, wrap_angle_one


class Achieved:
    """Instantaneous and moving-average (one gait period) speed and turn rate."""

    def __init__(self, window_ticks: int, fall: EvalConfig | None = None):
        self.window = max(1, int(window_ticks))
        self._yaw: float | None = None
        self._t_ns: int | None = None
        self._speed: deque[float] = deque(maxlen=self.window)
        self._turn: deque[float] = deque(maxlen=self.window)
        self._std: deque[float] = deque(maxlen=self.window)
        self._sum_speed = 0.0
        self._sum_turn = 0.0
        self._sum_std = 0.0
        self.speed = 0.0  # instantaneous, this tick
        self.turn_rate = 0.0
        self._fall = fall or EvalConfig()
        self.valid = False

    def reset_window(self) -> None:
        """Forget the averages, not the last yaw: a new window fills from the next tick, with no turn-rate gap."""
        self._speed.clear()
        self._turn.clear()
        self._std.clear()
        self._sum_speed = self._sum_turn = self._sum_std = 0.0

    @property
    def full(self) -> bool:
        """Whether the window holds a whole gait period: before that the averages are of a partial cycle."""
        return len(self._speed) == self.window

    @property
    def mean_speed(self) -> float:
        """Forward speed (m/s, along the body's heading) averaged over the window; 0.0 before the first tick."""
        return self._sum_speed / len(self._speed) if self._speed else 0.0

    @property
    def mean_turn_rate(self) -> float:
        """Yaw rate (rad/s) averaged over the window; 0.0 until two ticks have given one."""
        return self._sum_turn / len(self._turn) if self._turn else 0.0

    @property
    def mean_speed_std(self) -> float:
        """The estimate's own forward-speed std (m/s) averaged over the window, as `mean_speed`: how far the
        feet the speed was read from were believed (it grows when the estimator's vote outvotes sliding feet,
        docs/decisions/0030-slip-doubt.md); 0.0 for a measure of the truth."""
        return self._sum_std / len(self._std) if self._std else 0.0

    def update(self, est: Estimate) -> None:
        """One tick's estimate; the turn rate needs two, so the averages start from the second."""
        v = est.speed_var
        self.add(est.t_ns, float(est.yaw), est.forward_speed, v ** 0.5 if v > 0.0 else 0.0)

    def add(self, t_ns: int, yaw: float, speed: float, speed_std: float = 0.0) -> None:
        """One tick's heading (rad), forward speed (m/s) and that speed's std (m/s): `update`'s work, for a
        measure of something other than the estimate (a lab scoring a run on the simulator's truth)."""
        self.speed = speed
        if self._yaw is not None and self._t_ns is not None and t_ns > self._t_ns:  # both set together
            self.turn_rate = wrap_angle_one(yaw - self._yaw) / ((t_ns - self._t_ns) * 1e-9)
            self.valid = True
        self._yaw, self._t_ns = yaw, t_ns
        if not self.valid:
            return
        # the two windows' running sums, written out (a tick's work: no loop over attribute names)
        speeds, turns = self._speed, self._turn
        if len(speeds) == self.window:
            self._sum_speed = self._sum_speed - speeds[0]
        speeds.append(speed)
        self._sum_speed = self._sum_speed + speed
        if len(turns) == self.window:
            self._sum_turn = self._sum_turn - turns[0]
        turns.append(self.turn_rate)
        self._sum_turn = self._sum_turn + self.turn_rate
        stds = self._std
        if len(stds) == self.window:
            self._sum_std = self._sum_std - stds[0]
        stds.append(speed_std)
        self._sum_std = self._sum_std + speed_std

    def fallen(self, est: Estimate) -> bool:
        """The one fall rule with the evaluator's limits on the estimate: tilt from the IMU, height from the
        leg kinematics, and the knee test on knee heights from the kinematics and that height."""
        f = self._fall  # `fallen` of one pose in plain floats (`fall.fallen_one`: the same verdict)
        return fallen_one(est.quaternion_wxyz, float(est.height), est.knee_floats(), f.tilt_limit_rad,
                          f.min_height_m, f.knee_min_height_m)
