"""A real simulated run handed to a Recorder, channel by channel: the reference producer for the tests, the
benchmark and the kill test (`python -m dyretkit.record.simrun DIR`). Not the runtime: no safety layer, no
primitive selection; it exercises every recorder channel with data from real MuJoCo physics.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dyretkit.gait import builtin_layout, setpoints
from dyretkit.record.recorder import NullRecorder, Recorder, base_metadata
from dyretkit.robot.physics import SimRobot

TICK_S = 0.01  # 100 Hz
GENES = np.array([0.5, 0.7, 0.5])


@dataclass
class SimRun:
    """A scripted simulated run that feeds a recorder as the runtime would: the fixture the logging tests,
    `dyret bench record` and the README's kill demo share."""

    robot: SimRobot
    params: np.ndarray
    tick: int = 0
    primitive: str | None = None

    @classmethod
    def start(cls) -> SimRun:
        """A run of the simple layout's fixed gait on a fresh simulated robot: the same run every time, so a
        log's size and content are comparable across machines."""
        return cls(SimRobot(), builtin_layout("simple").params(GENES))

    def step(self, rec: NullRecorder, can: bool = True) -> int:
        """One 100 Hz control tick: command, (switch), setpoints, physics, measured state, timing."""
        r = self.robot
        t = r.time_ns
        if self.tick % 100 == 0:  # a switch each simulated second, like a runtime re-selecting
            to_id = f"simple-{(self.tick // 100) % 2}"
            rec.switch(t, self.primitive, to_id, {"reason": "command", "speed": 0.2})
            self.primitive = to_id
        rec.command(t, 0.2, 0.0)
        q = setpoints(self.params, t / 1e9)
        rec.setpoints(t, q)
        if can:
            rec.can_frame(t, 0x100, (np.round(q[:4] * 1000).astype("<i2")).tobytes(), is_rx=False)
        if self.tick == 0:
            rec.event(t, "state", {"from": "arming", "to": "active"})
        r.set_targets(q)
        r.step(TICK_S)
        t = r.time_ns
        js, body = r.joint_state(), r.body_state()
        rec.joint_state(t, js)
        rec.body(t, body)
        # the fixture has no estimator: its /odom (and odom -> base on /tf) is the truth, a perfect estimate
        rot = r.data.xmat[1].reshape(3, 3)
        rec.odom(t, body.position, body.quaternion, rot.T @ body.linear_velocity, rot.T @ body.angular_velocity,
                 np.zeros((6, 6)), np.zeros((6, 6)))
        w = body.quaternion
        yaw = np.arctan2(2 * (w[0] * w[3] + w[1] * w[2]), 1 - 2 * (w[2] ** 2 + w[3] ** 2))
        speed = float(body.linear_velocity[0] * np.cos(yaw) + body.linear_velocity[1] * np.sin(yaw))
        rec.achieved(t, speed, float(body.angular_velocity[2]))
        rec.loop_timing(t, period_ns=int(TICK_S * 1e9), jitter_ns=0, overrun=False)
        self.tick += 1
        return t


def run(rec: NullRecorder, seconds: float, can: bool = True) -> SimRun:
    """Play `seconds` of the simulated run into `rec` (with raw CAN frames unless `can` is False)."""
    sim = SimRun.start()
    for _ in range(int(round(seconds / TICK_S))):
        sim.step(rec, can=can)
    return sim


def main(argv: list[str] | None = None) -> int:
    """Record until killed; after every flush print the newest log time that is safe on disk."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--flush-period", type=float, default=0.2)
    args = ap.parse_args(argv)
    sim = SimRun.start()
    meta = {**base_metadata(model=sim.robot.model), "producer": "dyretkit.record.simrun"}
    rec = Recorder(args.run_dir, metadata=meta, model=sim.robot.model,
                   flush_period_s=args.flush_period)
    seen = 0
    while True:
        sim.step(rec)
        if rec.mcap.flushes != seen:
            seen = rec.mcap.flushes
            print(f"flushed {rec.mcap.last_flushed_t_ns} {rec.mcap.flushed_counts['/joint_states']}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
