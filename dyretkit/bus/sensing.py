"""Where the runtime's sensor readings come from, chosen by `--imu` and `--mocap`, behind the one `Bus`
interface: the runtime still only sees `Feedback` (docs/sensing.md).

`SensedBus` wraps the backend. Each `cycle` it takes the backend's feedback and sets `Feedback.imu` from
the chosen IMU source (the backend's own: loopback's simulated unit or the CAN IMU frames; an external
stream such as DyRET's Xsens driver on zenoh; or none at all) and `Feedback.mocap` from the lab's motion
capture, when one is streamed. External samples arrive on other threads into `LatestSamples`, which
keeps the newest valid one and turns garbage away (undecodable, NaN, a non-unit quaternion, a stamp going
backwards): each case is counted in the bus's health counters and logged as an event, never raised.

It also logs what the sensors delivered (/imu and /mocap/pose, each sample once) and, where the CLI hands
it a truth tap (a function returning the simulator's `BodyState`), the simulator's truth as
/ground_truth/odom. The truth
goes to the recorder only: it is never put into a `Feedback`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dyretkit.bus.base import (
    BodyState,
    Bus,
    BusHealth,
    Feedback,
    ImuSample,
    JointCommand,
    JointState,
    PoseSample,
)
from dyretkit.clock import now_ns
from dyretkit.errors import UserError

DEFAULT_IMU_KEY = "dyret/sensor/imu"  # DyRET's Xsens driver publishes /dyret/sensor/imu (zenoh: no leading /)
UNIT_TOLERANCE = 1e-3  # |q| within this of 1: a filter's quaternion, rounded; beyond it, garbage
STALE_AFTER_S = 0.1  # ten missed 100 Hz samples: the source is counted (once per outage) as stale
MAX_EVENTS = 64  # queued for the log between two cycles; beyond it only the counters go up
# A stamp behind the last kept one is one late message, unless this many come in a row, in order among
# themselves: then the sender's clock stepped back (an NTP step, `ros2 bag play --loop` starting over) and
# its new timeline is taken (`{stream}_stamp_resync`). A single future stamp refused every later sample.
RESYNC_SAMPLES = 10
# ... and only while nothing was kept for this long: a live sender keeps its timeline. A second publisher
# of old stamps (`ros2 bag play --rate 10` of an old bag on the live key) bursts ten stale samples between
# two live ones, and each burst's tenth was taken, the old bag's pose handed to the estimator as new.
RESYNC_QUIET_S = 0.05


@dataclass(frozen=True)
class ImuChoice:
    """The parsed `--imu` value: `bus` (the backend's own), `can` (the CAN IMU frames: the backend's own,
    on --bus can only), `zenoh` with its key, or `none`."""

    kind: str
    key: str = ""

    @property
    def label(self) -> str:
        """How the choice reads in a notice or an event: `zenoh:KEY`, `none`, ..."""
        return f"{self.kind}:{self.key}" if self.key else self.kind


def parse_imu(text: str | None, bus_kind: str) -> ImuChoice:
    """`--imu can|zenoh[:KEY]|none` (None: whatever the bus gives). A choice the bus cannot give is refused
    before anything opens."""
    if text is None or text == "bus":
        return ImuChoice("bus")
    kind, _, key = text.partition(":")
    if kind == "can":
        if bus_kind != "can" or key:
            raise UserError("--imu can: the IMU frames on the CAN bus need --bus can (and take no key)")
        return ImuChoice("can")
    if kind == "none" and not key:
        return ImuChoice("none")
    if kind == "zenoh":
        key = key or DEFAULT_IMU_KEY
        check_key(key, "--imu zenoh:KEY")
        return ImuChoice("zenoh", key)
    raise UserError(f"--imu {text[:60]!r}: expected can, zenoh[:KEY] or none")


def check_key(key: str, flag: str) -> None:
    """A zenoh key for one topic: ROS-name segments, no wildcard (which would take every robot's stream)."""
    segs = key.strip("/").split("/")
    if not key.strip("/") or not all(s and all(c.isalnum() or c in "_.-" for c in s) for s in segs):
        raise UserError(f"{flag}: {key[:60]!r} is not a key of letters, digits, '_', '.', '-' and '/' "
                        "(no wildcards)")


def _unit(q: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(q))) and abs(float(np.linalg.norm(q)) - 1.0) <= UNIT_TOLERANCE


class LatestSamples:
    """The newest valid IMU sample and mocap pose from external sources, filled from their threads and read
    once a tick. `imu(sample, stamp_ns)` and `mocap(pose, stamp_ns)` take a decoded message and its own
    header stamp (the sender's clock, used only to see it go backwards); `reject(stream, kind, detail)` is
    for a message that did not decode. The sample handed on is stamped with `clock()` at arrival, the bus's
    clock, since the sender's is another machine's."""

    def __init__(self, clock: Callable[[], int] = now_ns):
        self._clock = clock
        self._lock = threading.Lock()
        self.latest_imu: ImuSample | None = None
        self.latest_mocap: PoseSample | None = None
        self._last_stamp: dict[str, int] = {}
        self._behind: dict[str, tuple[int, int]] = {}  # stream -> (stamp, how many in a row) behind the last kept
        self._kept_at: dict[str, int] = {}  # stream -> this clock when a sample was last kept
        self.counters: dict[str, int] = {}
        self._events: list[tuple[int, str, dict]] = []

    def _count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1

    def reject(self, stream: str, kind: str, detail: str) -> None:
        """Count a message turned away (`{stream}_{kind}`) and queue one event for the log."""
        with self._lock:
            self._reject(stream, kind, detail)

    def _reject(self, stream: str, kind: str, detail: str) -> None:
        self._count(f"{stream}_{kind}")
        if len(self._events) < MAX_EVENTS:
            self._events.append((self._clock(), "sensor_rejected",
                                 {"stream": stream, "reason": kind, "detail": detail[:160]}))

    def _stamp_ok(self, stream: str, stamp_ns: int) -> bool:
        last = self._last_stamp.get(stream)
        if last is not None and stamp_ns < last:
            run = self._behind.get(stream)
            n = run[1] + 1 if run is not None and stamp_ns >= run[0] else 1
            if n < RESYNC_SAMPLES or self._clock() - self._kept_at.get(stream, 0) < RESYNC_QUIET_S * 1e9:
                self._behind[stream] = (stamp_ns, n)
                self._reject(stream, "stamp_backwards", f"stamp {stamp_ns} ns after {last} ns")
                return False
            self._count(f"{stream}_stamp_resync")
            if len(self._events) < MAX_EVENTS:
                self._events.append((self._clock(), "sensor_stamp_resync",
                                     {"stream": stream, "stamp_ns": stamp_ns, "was_ns": last}))
        self._behind.pop(stream, None)
        self._last_stamp[stream] = stamp_ns
        self._kept_at[stream] = self._clock()  # the kept sample's own stamp (`imu`, `mocap`)
        return True

    def imu(self, sample: ImuSample, stamp_ns: int) -> None:
        """One decoded IMU message: kept if its numbers are finite, its quaternion a unit one and its stamp
        not older than the last kept one's."""
        q = np.asarray(sample.orientation, dtype=np.float64)
        rates = np.concatenate([sample.angular_velocity, sample.linear_acceleration])
        with self._lock:
            if not (np.all(np.isfinite(rates)) and np.all(np.isfinite(q))):
                self._reject("imu", "non_finite", "NaN or inf in the sample")
            elif not _unit(q):
                self._reject("imu", "non_unit_quaternion", f"|q| = {float(np.linalg.norm(q)):.6g}")
            elif self._stamp_ok("imu", stamp_ns):
                self.latest_imu = ImuSample(self._kept_at["imu"], q / np.linalg.norm(q),
                                            np.array(sample.angular_velocity, dtype=np.float64),
                                            np.array(sample.linear_acceleration, dtype=np.float64))
                self._count("imu_samples")

    def mocap(self, pose: PoseSample, stamp_ns: int) -> None:
        """One decoded motion-capture pose, under the same checks as an IMU sample."""
        q = np.asarray(pose.orientation, dtype=np.float64)
        with self._lock:
            if not (np.all(np.isfinite(pose.position)) and np.all(np.isfinite(q))):
                self._reject("mocap", "non_finite", "NaN or inf in the pose")
            elif not _unit(q):
                self._reject("mocap", "non_unit_quaternion", f"|q| = {float(np.linalg.norm(q)):.6g}")
            elif self._stamp_ok("mocap", stamp_ns):
                self.latest_mocap = PoseSample(self._kept_at["mocap"], np.array(pose.position, dtype=np.float64),
                                               q / np.linalg.norm(q))
                self._count("mocap_samples")

    def counts(self) -> dict[str, int]:
        """The counters now (what `take` hands over, without taking the events)."""
        with self._lock:
            return dict(self.counters)

    def take(self) -> tuple[ImuSample | None, PoseSample | None, dict[str, int], list[tuple[int, str, dict]]]:
        """The newest of each, the counters, and the events queued since the last take (once a tick)."""
        with self._lock:
            events, self._events = self._events, []
            return self.latest_imu, self.latest_mocap, dict(self.counters), events


class SensedBus(Bus):
    """`inner` with its IMU chosen (`imu`: the backend's own, an external `LatestSamples`, or none) and the
    lab's motion capture added; logs /imu and, with a truth tap, /ground_truth/odom. Everything else is the
    inner backend's, unchanged (lockstep, arming, health)."""

    def __init__(self, inner: Bus, imu: ImuChoice, external: LatestSamples | None = None,
                 mocap: bool = False, truth: Callable[[], BodyState | None] | None = None,
                 close: Callable[[], None] | None = None):
        if (imu.kind == "zenoh" or mocap) and external is None:
            raise ValueError("an external IMU or mocap needs the LatestSamples its source fills")
        self.inner = inner
        self.name = inner.name
        self.lockstep = inner.lockstep
        self.choice = imu
        self.external = external
        self.use_mocap = mocap
        self._truth = truth
        self._close_sources = close
        self.recorder: Any = None
        self.counters: dict[str, int] = {}
        self.log_error: str | None = None
        self._t_ns = 0
        self._logged_imu: ImuSample | None = None
        self._pending_imu: ImuSample | None = None
        self._logged_mocap: PoseSample | None = None
        self._pending_mocap: PoseSample | None = None
        self._pending_truth: BodyState | None = None
        self._last_new_ns: int | None = None
        self._stale = False
        self._announced = False

    def record_to(self, recorder: Any) -> None:
        """Log the sensors' samples and the truth into `recorder` (a `RecorderLike`) from now on. A recorder
        that raises is dropped: logging stops, the robot does not (as the runtime's own guard does)."""
        self.recorder = recorder

    @property
    def model(self) -> Any:
        """The inner backend's model, for a recorder's geometry (loopback, CAN --emulate)."""
        return getattr(self.inner, "model", None)

    # -- the Bus interface, passed on ------------------------------------------------------------------
    def open(self) -> None:
        self.inner.open()

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            if self._close_sources is not None:
                close, self._close_sources = self._close_sources, None
                close()

    def send(self, command: JointCommand) -> None:
        self.inner.send(command)

    def receive(self) -> JointState | None:
        return self.inner.receive()

    def body(self) -> BodyState | None:
        return self.inner.body()

    def estop(self) -> None:
        self.inner.estop()

    def arm(self) -> None:
        self.inner.arm()

    def disarm(self) -> None:
        self.inner.disarm()

    def health(self) -> BusHealth:
        ext = self.external.counts() if self.external is not None else {}
        return self._with_counters(self.inner.health(), ext)

    def _with_counters(self, health: BusHealth, extra: dict[str, int]) -> BusHealth:
        if not (self.counters or extra):
            return health
        return BusHealth(health.ok, health.faults, {**health.counters, **self.counters, **extra})

    def cycle(self, command: JointCommand | None) -> Feedback:
        """The inner backend's exchange, then the sensors chosen: the IMU from its source and the mocap pose.
        What this feedback brings is logged at the next cycle, stamped with that tick's time: the tick that
        acts on it, as the runtime records the joints and body it reads (so /imu, /ground_truth/odom and
        /joint_states of one tick line up)."""
        if command is not None:
            self._t_ns = command.t_ns
        elif not self.lockstep:
            self._t_ns = now_ns()
        t = self._t_ns
        self._flush_pending(t)
        fb = self.inner.cycle(command)
        ext_counters: dict[str, int] = {}
        mocap = fb.mocap
        if self.choice.kind == "none":
            imu = None
        elif self.choice.kind == "zenoh" or self.use_mocap:
            assert self.external is not None
            ext_imu, ext_mocap, ext_counters, events = self.external.take()
            imu = ext_imu if self.choice.kind == "zenoh" else fb.imu
            if self.use_mocap:
                mocap = ext_mocap
            for et, kind, info in events:
                self._log("event", t if self.lockstep else et, kind, info)
        else:
            imu = fb.imu
        if not self._announced:
            self._announced = True
            self._log("event", t, "sensors", {"imu": self.choice.label, "mocap": bool(self.use_mocap)})
        self._watch_staleness(t, imu)
        if imu is not None and imu is not self._logged_imu:
            self._logged_imu = imu
            self._pending_imu = imu
        if mocap is not None and mocap is not self._logged_mocap:
            self._logged_mocap = mocap
            self._pending_mocap = mocap
        if self._truth is not None and self.recorder is not None:
            self._pending_truth = self._truth()
        return Feedback(fb.joints, fb.body, self._with_counters(fb.health, ext_counters), imu, mocap)

    def _flush_pending(self, t: int) -> None:
        if self._pending_imu is not None:
            self._log("imu", t, self._pending_imu)
            self._pending_imu = None
        if self._pending_mocap is not None:
            self._log("mocap", t, self._pending_mocap)
            self._pending_mocap = None
        if self._pending_truth is not None:
            self._log("ground_truth", t, self._pending_truth)
            self._pending_truth = None

    def _watch_staleness(self, t: int, imu: ImuSample | None) -> None:
        """Count (and log, once per outage) an IMU that stopped delivering new samples; `imu_stale` events
        say when it went quiet, `imu_resumed` when a new sample came."""
        if self.choice.kind == "none":
            return
        if imu is not None and imu is not self._logged_imu:
            self._last_new_ns = t
            if self._stale:
                self._stale = False
                self._log("event", t, "imu_resumed", {"source": self.choice.label})
            return
        since = self._last_new_ns
        if since is None:
            self._last_new_ns = since = t
        if not self._stale and t - since > STALE_AFTER_S * 1e9:
            self._stale = True
            self.counters["imu_stale"] = self.counters.get("imu_stale", 0) + 1
            self._log("event", t, "imu_stale", {"source": self.choice.label,
                                                "silent_s": round((t - since) / 1e9, 3)})

    def _log(self, method: str, *args: Any) -> None:
        rec = self.recorder
        if rec is None:
            return
        try:
            getattr(rec, method)(*args)
        except Exception as exc:  # noqa: BLE001 - a failing log stops logging, never the loop
            self.recorder = None
            self.log_error = f"{type(exc).__name__}: {exc}"[:200]
            self.counters["sensor_log_failed"] = 1


def imu_notice(choice: ImuChoice) -> str | None:
    """What the operator is told at start about the IMU, where there is something to tell."""
    if choice.kind == "none":
        return ("no IMU (--imu none): nothing senses the body's orientation or rate; features that need it "
                "cannot run (docs/sensing.md)")
    if choice.kind == "zenoh":
        return f"IMU from zenoh key {choice.key} (sensor_msgs/Imu)"
    return None

