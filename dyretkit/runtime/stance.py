"""Levelling: how this robot stands today, learned at rest and applied to every gait as leg heights.

A leg set at another length (a telescopic segment, a worn foot) does not change a single gait's
amplitudes, but it changes every gait: the library was evolved on a robot standing level on four
equally loaded feet (within +-5 mm per foot, the robust evaluation's range), and on a tilted robot its
labels no longer hold (docs/decisions/0014: 20 mm on one tibia and the mean label error goes
from 0.003 to 0.16; levelled, 0.02). What standing shows is enough to undo it:

- the IMU's roll and pitch say how far the chassis plane is from level;
- the joint efforts say how the weight is shared. Four feet carry a rigid body in three ways that the
  centre of mass decides (total, roll, pitch) and one it cannot: the diagonal *twist*, the load on one
  diagonal pair minus the other. A short leg shows as a twist (46 N of 35 N body weight for 20 mm on
  one tibia), and the nominal robot stands with none.

The correction is four leg heights (mm, positive = that foot further from its hip), in three modes that
change those three readings (roll, pitch, twist; the fourth, all legs together, changes none of them and
is left at zero). Each height becomes a change of the leg's knee and hip-pitch offsets that moves its
foot straight down (the leg's Jacobian at the rest pose), and the runtime adds that change to the rest
pose and to every primitive's offsets: the gaits then run about the levelled stance. The sensitivity of
the readings to the modes is measured once per model on the simulated nominal robot; a Newton step on
it, bounded, converges in two or three readings (a reading is one second of standing still).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from dyretkit.estimate.kinematics import LegKinematics

# roll, pitch and twist modes over the legs (fl, fr, bl, br): one unit is 1 mm on each leg, signed
MODE_SIGNS = {"roll": {"left": 1.0, "right": -1.0}, "pitch": {"front": 1.0, "back": -1.0}}
MAX_HEIGHT_MM = 25.0  # per leg: DyRET's tibia extension range is 0-100 mm, a mis-set leg a fraction of it
MAX_STEP_MM = 4.0  # per mode and reading: a reading beyond the linear range (a foot off the ground) moves this far
CONVERGED_MM = 0.5  # a step smaller than this on every leg: level (the nominal robot reads ~0)
MAX_READINGS = 6  # a robot that does not level in this many readings walks as it stands (no worse than before)
PROBE_UNITS = 1.0  # the modes are probed +-1 mm on the nominal robot to measure the sensitivity
SETTLE_S = 2.0  # the simulated nominal robot stands this long before a probe's reading
# A stance from the adaptation file is a starting point, verified by the first reading at it: one that reads
# farther from the nominal robot than this in any mode is discarded and levelling starts afresh. In mm of a
# mode at the nominal robot's sensitivity: 0.62 deg of roll, 0.54 deg of pitch, 27 N of twist (four times
# CONVERGED_MM: a stance saved by a run on this robot reads within CONVERGED_MM of level)
VERIFY_MM = 2.0
# The IMU's roll and pitch are only as good as its filter: an Xsens MTi-30 states 0.2 deg static accuracy
# (docs/model.md, "The IMU"). A tilt within twice that is not told apart from level, so levelling does not
# chase the sensor's own error (each reading would move the legs by it, and never converge).
TILT_DEADBAND_DEG = 0.4
SUM_TOLERANCE_MM = 1e-3  # the four heights of a saved stance sum to zero within the file's 4-decimal rounding


def reachable(heights_mm: np.ndarray) -> str | None:
    """Why `heights_mm` is not a stance levelling can produce (None when it is): levelling moves the roll,
    pitch and twist modes only, so the four heights always sum to zero (all legs together is never
    moved), and it keeps every leg within MAX_HEIGHT_MM (`bounded`). The adaptation file's bound."""
    h = np.asarray(heights_mm, dtype=np.float64)
    if not np.all(np.isfinite(h)) or np.max(np.abs(h)) > MAX_HEIGHT_MM:
        return f"each leg from -{MAX_HEIGHT_MM:g} to {MAX_HEIGHT_MM:g} mm"
    if abs(float(np.sum(h))) > SUM_TOLERANCE_MM:
        return f"the four heights summing to zero (levelling never moves all legs together), not {np.sum(h):+.4g} mm"
    return None


def bounded(heights_mm: np.ndarray) -> np.ndarray:
    """`heights_mm` scaled back until every leg is within MAX_HEIGHT_MM: a scale, not a per-leg clip, so
    the heights stay a sum of the three modes (`reachable`)."""
    peak = float(np.max(np.abs(heights_mm)))
    if peak <= MAX_HEIGHT_MM:
        return heights_mm
    return np.clip(heights_mm * (MAX_HEIGHT_MM / peak), -MAX_HEIGHT_MM, MAX_HEIGHT_MM)  # the clip: rounding only


@dataclass(frozen=True)
class StanceModel:
    """What levelling needs of the robot's model: the modes, the height -> joint map, and the nominal
    robot's readings and their sensitivity to the modes."""

    legs: tuple[str, ...]
    modes: np.ndarray  # (3, L): roll, pitch, twist over the legs, 1 mm per unit
    to_joints: np.ndarray  # (J, L): joint offset change (rad) per mm of each leg's height
    nominal: np.ndarray  # (3,) the nominal robot's reading at rest: roll, pitch (deg), twist (N)
    sensitivity: np.ndarray  # (3, 3) d reading / d mode unit

    def offsets(self, heights_mm: np.ndarray) -> np.ndarray:
        """The joint offsets (rad, per joint) that set each leg `heights_mm` longer."""
        return self.to_joints @ np.asarray(heights_mm, dtype=np.float64)

    def off_level(self, reading: np.ndarray) -> np.ndarray:
        """How far `reading` is from the nominal robot's, in mm of each mode (roll, pitch, twist); a tilt
        within TILT_DEADBAND_DEG of the nominal robot's counts as none (the IMU cannot tell it from level),
        and a larger one counts by what lies beyond it."""
        diff = np.asarray(reading, dtype=np.float64) - self.nominal
        tilt = diff[:2]
        diff = np.concatenate([np.sign(tilt) * np.maximum(np.abs(tilt) - TILT_DEADBAND_DEG, 0.0), diff[2:]])
        return np.linalg.solve(self.sensitivity, diff)

    def step(self, reading: np.ndarray) -> np.ndarray:
        """The change of leg heights (mm) that brings `reading` to the nominal robot's, one bounded
        Newton step in the three modes."""
        return -np.clip(self.off_level(reading), -MAX_STEP_MM, MAX_STEP_MM) @ self.modes


class Kinematics(LegKinematics):
    """The legs' geometry (estimate.kinematics, one definition) with what levelling reads from it: the
    tilt and the diagonal load of a robot standing still, the three modes and the height map."""

    def reading(self, joints: np.ndarray, effort: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
        """(roll deg, pitch deg, twist N) of a robot standing still: the chassis tilt from the IMU's
        quaternion (w x y z), the diagonal load difference from the efforts (F = -J^-T tau per leg)."""
        w, x, y, z = (float(v) for v in quaternion)
        roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        return np.array([roll, pitch, self._twist(self.loads(joints, effort, quaternion))])

    def _twist(self, loads: np.ndarray) -> float:
        """The diagonal load difference, by the twist mode's own signs (one definition of the diagonals)."""
        return float(np.dot(self.modes()[2], loads))

    def modes(self) -> np.ndarray:
        """(3, L) roll, pitch and twist over the legs: +-1 by side, by end, and by diagonal."""
        meta = self.meta
        roll = [MODE_SIGNS["roll"][meta.side[leg]] for leg in meta.legs]
        pitch = [MODE_SIGNS["pitch"]["front" if leg.startswith("f") else "back"] for leg in meta.legs]
        twist = [r * p for r, p in zip(roll, pitch, strict=True)]
        return np.array([roll, pitch, twist], dtype=np.float64)

    def height_map(self) -> np.ndarray:
        """(J, L): per mm of a leg's height, its knee and hip-pitch change that moves the foot straight
        down at the rest pose (the abduction joint is left alone)."""
        meta = self.meta
        out = np.zeros((len(meta.joints), len(meta.legs)))
        for i, jac in enumerate(self.jacobians(meta.rest_pose)):
            sagittal = jac[[0, 2]][:, 1:3]  # x and z of the foot by the leg's two pitch joints
            dq = np.linalg.solve(sagittal, np.array([0.0, -1e-3]))
            out[3 * i + 1: 3 * i + 3, i] = dq
        return out


def _stand(femur_mm: float, tibia_mm: float, kin: Kinematics, to_joints: np.ndarray,
           heights_mm: np.ndarray) -> np.ndarray:
    from dyretkit.robot.physics import SimRobot

    robot = SimRobot(femur_mm=femur_mm, tibia_mm=tibia_mm)
    robot.set_targets(kin.meta.rest_pose + to_joints @ heights_mm)
    robot.step(SETTLE_S)
    js, imu = robot.joint_state(), robot.imu_sample()  # the IMU sits at the chassis origin, unrotated
    return kin.reading(js.position, js.effort, imu.orientation)


@functools.lru_cache(maxsize=4)
def stance_model(femur_mm: float = 0.0, tibia_mm: float = 0.0) -> StanceModel:
    """The model's levelling data, measured on the simulated nominal robot (about 0.5 s, once per process
    and leg extension): the nominal robot's reading and the readings' sensitivity to the three modes."""
    kin = Kinematics(femur_mm, tibia_mm)
    modes, to_joints = kin.modes(), kin.height_map()
    nominal = _stand(femur_mm, tibia_mm, kin, to_joints, np.zeros(len(kin.meta.legs)))
    sens = np.zeros((3, 3))
    for k in range(3):
        up = _stand(femur_mm, tibia_mm, kin, to_joints, PROBE_UNITS * modes[k])
        down = _stand(femur_mm, tibia_mm, kin, to_joints, -PROBE_UNITS * modes[k])
        sens[:, k] = (up - down) / (2 * PROBE_UNITS)
    return StanceModel(kin.meta.legs, modes, to_joints, nominal, sens)


class Leveller:
    """The runtime's side of levelling: readings while the robot stands still, a step after each, and
    the leg heights every setpoint carries. Until the stance is known (levelled in this run, or loaded
    from the robot's adaptation file and confirmed by the first reading) the runtime holds a walk command
    back (`pending`). A loaded stance is a prior, never a command: a first reading farther than VERIFY_MM
    from level discards it (`discarded`), and so does a robot that cannot be read at all."""

    def __init__(self, femur_mm: float = 0.0, tibia_mm: float = 0.0, heights_mm: np.ndarray | None = None,
                 settle_s: float = 0.75, window_s: float = 0.5):
        self.model = stance_model(float(femur_mm), float(tibia_mm))
        self.kin = Kinematics(femur_mm, tibia_mm)  # its own scratch data: the cached model's is shared
        self.known = False
        self.heights = (np.zeros(len(self.model.legs)) if heights_mm is None
                        else np.asarray(heights_mm, dtype=np.float64).copy())
        self.verifying = heights_mm is not None  # a loaded stance, until a reading at it confirms it
        self.discarded: dict | None = None  # a loaded stance the robot disagreed with, and why
        self._afresh_at = 0  # the readings taken when levelling (re)started: pending counts from here
        self.settle_ns = int(settle_s * 1e9)
        self.window_ns = int(window_s * 1e9)
        self.readings = 0
        self._stand_readings = 0  # readings in this stand: levelling stops when level or after MAX_READINGS
        self.skipped = 0  # readings that were not finite (a bad effort or IMU value): never acted on
        self.unavailable: str | None = None  # why this robot cannot be levelled (no IMU on its bus)
        self.last_reading: np.ndarray | None = None  # (roll deg, pitch deg, twist N) of the last reading
        self.last_samples = 0  # the ticks it averaged
        self._since: int | None = None
        self._sum: list[np.ndarray] | None = None
        self._n = 0

    @property
    def pending(self) -> bool:
        """Whether a walk command waits for levelling: the stance is not known yet and readings are left."""
        return not self.known and self.readings - self._afresh_at < MAX_READINGS

    def offsets(self) -> np.ndarray:
        """The joint offsets (rad) every setpoint carries: the rest pose's and every primitive's."""
        return self.model.offsets(self.heights)

    def give_up(self, reason: str) -> bool:
        """Levelling cannot read this robot (its bus reports no body orientation): it walks as it stands,
        at once, instead of waiting for readings that never come. A loaded stance nothing can verify is
        dropped; True when that moved the legs (the runtime fades to the new rest)."""
        self.unavailable = reason
        self.known = True
        return self._discard(f"it cannot be verified ({reason})", None) if self.verifying else False

    def _discard(self, why: str, reading: np.ndarray | None) -> bool:
        """Drop the loaded stance: back to the model's own, levelling afresh. True: the legs moved."""
        self.discarded = {"leg_height_mm": [round(float(h), 3) for h in self.heights], "why": why,
                          "reading": None if reading is None else [round(float(x), 4) for x in reading]}
        self.verifying = False
        moved = bool(np.any(self.heights != 0.0))
        self.heights = np.zeros_like(self.heights)
        self._stand_readings = 0
        self._afresh_at = self.readings
        return moved

    def interrupt(self) -> None:
        """The robot is not standing still at the levelled rest: the next reading starts afresh."""
        self._new_window()
        self._stand_readings = 0

    def _new_window(self) -> None:
        self._since, self._sum, self._n = None, None, 0

    def _reading_done(self) -> None:
        self._new_window()
        self.readings += 1
        self._stand_readings += 1

    def still(self, t_ns: int, joints: np.ndarray, effort: np.ndarray, quaternion: np.ndarray) -> bool:
        """One tick of standing still at the levelled rest pose; True when a reading moved the heights
        (the runtime then fades to the new rest pose, and the next reading waits for it to settle). A
        stand levels until a step is below CONVERGED_MM or MAX_READINGS readings were taken; the next
        stand (after walking) checks again."""
        if self._stand_readings >= MAX_READINGS:
            return False
        if self._since is None:
            self._since = t_ns
        if t_ns - self._since < self.settle_ns:
            return False
        sample = (np.asarray(joints, np.float64), np.asarray(effort, np.float64), np.asarray(quaternion, np.float64))
        self._sum = list(sample) if self._sum is None else [a + b for a, b in zip(self._sum, sample, strict=True)]
        self._n += 1
        if t_ns - self._since < self.settle_ns + self.window_ns:
            return False
        j, e, q = (s / self._n for s in self._sum)
        self.last_samples = self._n
        self._reading_done()  # another reading, if one is due, starts settling when the fade it causes ends
        try:
            reading = self.kin.reading(j, e, q / np.linalg.norm(q))
            step = self.model.step(reading)
        except np.linalg.LinAlgError:  # a leg stretched straight: no load can be read from it
            reading, step = np.full(3, np.nan), np.full(len(self.model.legs), np.nan)
        self.last_reading = reading
        if not np.all(np.isfinite(step)):
            self.skipped += 1
            return self._settled_if_out()
        if self.verifying:
            off = self.model.off_level(reading)
            if np.max(np.abs(off)) > VERIFY_MM:
                return self._discard(f"the robot stands {np.max(np.abs(off)):.1f} mm off level at it "
                                     f"(tolerance {VERIFY_MM:g} mm)", reading)
            self.verifying = False  # this robot's stance: levelling goes on from it
        if np.max(np.abs(step)) < CONVERGED_MM:
            self.known = True
            self._stand_readings = MAX_READINGS  # level: nothing more to read in this stand
            return False
        self.heights = bounded(self.heights + step)
        self._settled_if_out()
        return True

    def _settled_if_out(self) -> bool:
        """Out of readings in this stand: the robot walks with the heights it has (no worse than unlevelled),
        but never with a loaded stance no reading confirmed. True when that dropped it (the legs moved)."""
        if self._stand_readings < MAX_READINGS:
            return False
        self.known = True
        if not self.verifying:
            return False
        moved = self._discard("no reading at it was finite", None)
        self._stand_readings = MAX_READINGS  # walks as it stands, unlevelled; the next stand reads again
        return moved

    def stats(self) -> dict:
        """For the run's report: the heights (mm per leg), how many readings, and whether it levelled."""
        return {"leg_height_mm": {leg: round(float(h), 3) for leg, h in zip(self.model.legs, self.heights, strict=True)},
                "readings": self.readings, "skipped": self.skipped, "known": self.known,
                "unavailable": self.unavailable, "discarded": self.discarded,
                "last_reading": None if self.last_reading is None else
                [round(float(x), 4) if np.isfinite(x) else None for x in self.last_reading]}
