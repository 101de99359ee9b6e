"""The recorder every stage hands its messages to: run.mcap always, a Rerun recording when asked.

The caller's `t_ns` (monotonic, or a lockstep simulator's time) becomes one epoch stamp (`clock.EpochStamps`,
one offset per log, recorded in the `dyret_clock` metadata): it is the MCAP log time, the ROS header stamp
and the Rerun time, so the MCAP and the `.rrd` of a run line up exactly. Everything is written from the caller's thread (no
background writer to race with a kill); the periodic flush costs one chunk compression a second.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Concatenate, ParamSpec

import mujoco
import numpy as np

from dyretkit.clock import EpochStamps, now_ns, stamped
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path, exclusive_lock, refuse_directory_name
from dyretkit.record.cdr import (
    CanFrameEncoder,
    ImuEncoder,
    JointStateEncoder,
    OdometryEncoder,
    StampedDoublesEncoder,
    odometry_values,
    string_msg,
)
from dyretkit.record.mcap_log import McapLog, json_text
from dyretkit.record.null import NullRecorder  # noqa: F401 - re-exported (one definition, in null.py)
from dyretkit.record.robot_topics import RobotTopics
from dyretkit.record.schemas import (
    BASE_FRAME,
    CAN_FRAME,
    CLOCK_METADATA,
    LATCHED_TOPICS,
    MOCAP_FRAME,
    MODEL_ATTACHMENT,
    ODOM_FRAME,
    RUN_METADATA,
    RUN_TOPICS,
    WORLD_FRAME,
)
from dyretkit.robot import build_model, load_meta
from dyretkit.robot.imu_noise import DRIVER_COVARIANCE
from dyretkit.robot.state import BodyState, ImuSample, JointState, PoseSample

if TYPE_CHECKING:
    from dyretkit.record.rerun_log import RerunLog

RUN_LOG = "run.mcap"
RUN_PREFIX = "run-"  # a run directory under a log root: run-YYYYMMDD-HHMMSS[-N], its name the run's id
LIVE_BATCH_S = 0.25  # a live viewer gets Rerun batches this often, whatever the MCAP flush period


_NO_COVARIANCE = np.zeros(36)  # the simulator's truth is exact: ROS writes that as zeros (REP 145 leaves -1 for unknown)


def quat_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """The rotation matrix of a w x y z quaternion (MuJoCo's own conversion)."""
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q_wxyz, dtype=np.float64))
    return m.reshape(3, 3)


def new_run_dir(root: Path, now: float | None = None) -> Path:
    """A fresh run directory under the log root `root` (made here, so two runs never get one): named for the
    start time, `-2`, `-3`, ... when a run already started in that second (docs/reference/logs.md)."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    root = Path(root)
    refuse_directory_name(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except FileExistsError:  # a file, a pipe, `/dev/stdout`: it said "cannot make the log root (File exists)"
        raise UserError(f"{root}: not a directory (--log takes a directory the runs go under)") from None
    except OSError as exc:
        raise UserError(f"{root}: cannot make the log root ({exc.strerror or exc})") from None
    if not root.is_dir():
        raise UserError(f"{root}: not a directory (--log takes a directory the runs go under)")
    for n in range(1, 1000):
        run = root / f"{RUN_PREFIX}{stamp}{'' if n == 1 else f'-{n}'}"
        try:
            run.mkdir()
            return run
        except FileExistsError:
            continue
        except OSError as exc:
            raise UserError(f"{run}: cannot make the run directory ({exc.strerror or exc})") from None
    raise UserError(f"{root}: a thousand runs started in the second {stamp}")


def newest_run_dir(root: Path) -> Path | None:
    """The newest run under a log root (names sort by start time), or None if it holds none."""
    runs = sorted((d for d in Path(root).glob(f"{RUN_PREFIX}*") if (d / RUN_LOG).is_file()),
                  key=lambda d: _run_order(d.name))
    return runs[-1] if runs else None


def _run_order(name: str) -> tuple[str, int]:
    """run-20261223-150000-10 after run-20261223-150000-9 (a string sort would put it first)."""
    base = name.removeprefix(RUN_PREFIX)
    parts = base.split("-")
    if len(parts) == 3 and parts[2].isdigit():
        return "-".join(parts[:2]), int(parts[2])
    return base, 1


def model_bytes(model: mujoco.MjModel) -> bytes:
    """The compiled model as MJB: replay poses exactly the robot of the run (leg lengths included)."""
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def model_from_bytes(data: bytes) -> mujoco.MjModel:
    """The MuJoCo model a log carries as an attachment, so a replay poses the robot that actually ran."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / MODEL_ATTACHMENT
        path.write_bytes(data)
        return mujoco.MjModel.from_binary_path(str(path))


def base_metadata(argv: list[str] | None = None, model: mujoco.MjModel | None = None) -> dict[str, str]:
    """What every log's metadata holds whoever writes it; a stage adds its own keys (the runtime: library
    name, version and hash). `model_hash` is of the model files; `model_sha256_mjb` of the compiled model."""
    import datetime
    import hashlib

    from dyretkit import __version__
    from dyretkit.resources import portable_command
    from dyretkit.robot import model_hash

    meta = {
        "toolkit_version": __version__,
        "command_line": portable_command(sys.argv if argv is None else argv),
        "model_hash": model_hash(),
        "mujoco_version": mujoco.__version__,
        "started_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    if model is not None:
        meta["model_sha256_mjb"] = hashlib.sha256(model_bytes(model)).hexdigest()
    return meta


P = ParamSpec("P")  # the arguments of a recorder method, kept through the lock decorator


def _locked(method: Callable[Concatenate[Recorder, P], None]) -> Callable[Concatenate[Recorder, P], None]:
    """One lock per recorder: a CAN receive thread may hand frames while the control loop logs its tick
    (uncontended, the lock costs about a tenth of a microsecond). A failed or closed recorder ignores the
    call; the first failure (a full disk, a file size limit) latches: the log is abandoned where it stands
    and the exception goes to this one caller, so a control loop above learns that logging stopped and
    nobody writes into the broken file again."""

    @functools.wraps(method)
    def wrapper(self: Recorder, *args: P.args, **kwargs: P.kwargs) -> None:
        with self._lock:
            if self.failed is not None or self.closed:
                return None
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:
                self._fail(exc)
                raise

    return wrapper


class Recorder(NullRecorder):
    """A run's log: MCAP in ROS 2 encoding (the source of truth, flushed about once a second so a killed run
    keeps all but the last second) and optionally Rerun, fed by the runtime's calls (docs/logging.md)."""

    def __init__(self, run_dir: Path, *, metadata: dict[str, str], rrd: Path | None = None,
                 rerun_connect: str | None = None, model: mujoco.MjModel | None = None,
                 flush_period_s: float = 1.0):
        self.run_dir = Path(run_dir)
        self._made_dir = not self.run_dir.exists()  # a start that fails removes what it made
        self.joints = load_meta().joints
        self._joints = JointStateEncoder(self.joints, BASE_FRAME)
        self._twist = StampedDoublesEncoder(6, BASE_FRAME)
        self.stamps = EpochStamps()
        self.stamps.on_first = self._clock_metadata
        self._world_twist = StampedDoublesEncoder(6, WORLD_FRAME)
        self._pose = StampedDoublesEncoder(7, WORLD_FRAME)
        self._can = CanFrameEncoder(CAN_FRAME)
        self._imu = ImuEncoder(BASE_FRAME, DRIVER_COVARIANCE)
        self._truth = OdometryEncoder(WORLD_FRAME, BASE_FRAME)
        self._mocap = StampedDoublesEncoder(7, MOCAP_FRAME)
        self._stack = contextlib.ExitStack()
        self._lock = threading.RLock()  # re-entered by _clock_metadata, which a live stream sharing the stamps may call
        self.rerun: RerunLog | None = None
        self.closed = False
        self.failed: str | None = None  # why logging stopped ("OSError: [Errno 28] ..."), once it has
        try:
            self._open(metadata, rrd, rerun_connect, model, flush_period_s)
        except OSError as exc:  # a full disk or a size limit already while writing the header
            if getattr(self, "mcap", None) is not None:
                self.mcap.abandon()
            with contextlib.suppress(Exception):
                self._stack.__exit__(*sys.exc_info())
            self._remove_made()
            raise UserError(f"{self.run_dir / RUN_LOG}: cannot write the log ({exc.strerror or exc})") from None
        except BaseException:
            # a half-opened recorder closes its log and removes its temp .rrd (atomic_path sees the error)
            self._stack.__exit__(*sys.exc_info())
            self._remove_made()
            raise

    def _open(self, metadata: dict[str, str], rrd: Path | None, rerun_connect: str | None,
              model: mujoco.MjModel | None, flush_period_s: float) -> None:
        if rrd is not None and Path(rrd).is_dir():
            raise UserError(f"{rrd}: is a directory; --rrd takes a file name (e.g. {Path(rrd) / 'run.rrd'})")
        if rrd is not None or rerun_connect:
            # the Rerun SDK only for a recording that draws (~1 s of CPU to import; `dyret serve` and a plain
            # `dyret run --log-dir` log MCAP alone)
            from dyretkit.record.rerun_log import RerunLog, open_stream, viewer_url
            from dyretkit.record.robot3d import RobotPoser
        if rerun_connect:
            rerun_connect = viewer_url(rerun_connect)  # no viewer there: a one-line error before any file exists
        # Two recorders on one directory would both pass the check below and one log would be lost.
        self._stack.enter_context(exclusive_lock(self.run_dir, "run log directory"))
        if (self.run_dir / RUN_LOG).exists():
            raise UserError(f"{self.run_dir / RUN_LOG}: already holds a run log; log each run to a new directory")
        self.mcap = McapLog(self.run_dir / RUN_LOG, RUN_TOPICS, metadata=metadata, metadata_name=RUN_METADATA,
                            flush_period_s=flush_period_s, latched=LATCHED_TOPICS)
        self._stack.callback(self.mcap.close)
        self._open_robot_topics(model, metadata)
        if model is not None:
            self.mcap.attach(MODEL_ATTACHMENT, "application/x-mujoco-mjb", model_bytes(model), time.time_ns())
        self._rerun_period = int(min(flush_period_s, LIVE_BATCH_S if rerun_connect else flush_period_s) * 1e9)
        self._rerun_next = now_ns() + self._rerun_period
        if rrd is not None or rerun_connect:
            # The .rrd is not needed to survive a kill (replay rebuilds it from run.mcap): write it atomically.
            tmp = self._stack.enter_context(atomic_path(rrd, follow_links=True)) if rrd is not None else None
            stream = open_stream(rrd=tmp, connect=rerun_connect, spawn=False, joints=self.joints,
                                 application_id="dyret_run")
            poser = RobotPoser(model if model is not None else build_model(), self.joints)
            self.rerun = RerunLog(stream, poser, self.joints, metadata)
            self._stack.callback(self.rerun.close)  # runs before the rename above (LIFO)

    def _open_robot_topics(self, model: mujoco.MjModel | None, metadata: dict[str, str]) -> None:
        """URDF, /tf and /diagnostics for viewers without dyretkit; the latched topics go out just before the
        first message, with its time."""
        self.robot_topics = RobotTopics(self.mcap, model if model is not None else build_model(),
                                        bus=str(metadata.get("bus", "")))
        self._odom = OdometryEncoder(ODOM_FRAME, self.robot_topics.description.root)
        self.mcap.on_first = self.robot_topics.start
        self._stack.callback(self.robot_topics.close)  # before the MCAP closes (LIFO)

    def _clock_metadata(self, offset_ns: int, first_ns: int) -> None:
        """At the first stamp: how this log's stamps relate to the loop's clock (subtract `offset_ns` from a
        stamp to get the caller's time back: monotonic, or simulated in lockstep)."""
        with self._lock:
            self.mcap.metadata(CLOCK_METADATA, {"stamps": "epoch", "offset_ns": str(offset_ns),
                                                "first_source_ns": str(first_ns)})

    # -- channels ------------------------------------------------------------------------------------
    # Encoded by dyretkit.record.cdr (byte-identical to mcap_ros2, a tenth of the cost; tested).
    @_locked
    @stamped
    def command(self, t_ns: int, speed: float, turn_rate: float) -> None:
        self.mcap.write_cdr("/command", self._twist(t_ns, speed, 0.0, 0.0, 0.0, 0.0, turn_rate), t_ns)
        if self.rerun:
            self.rerun.command(t_ns, speed, turn_rate)
        self._tick()

    @_locked
    @stamped
    def achieved(self, t_ns: int, speed: float, turn_rate: float) -> None:
        self.mcap.write_cdr("/achieved", self._twist(t_ns, speed, 0.0, 0.0, 0.0, 0.0, turn_rate), t_ns)
        if self.rerun:
            self.rerun.achieved(t_ns, speed, turn_rate)
        self._tick()

    @_locked
    @stamped
    def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None:
        self.mcap.write_cdr("/primitive/switch", string_msg(json_text({"from": from_id, "to": to_id, **info})),
                            t_ns)
        if self.rerun:
            self.rerun.switch(t_ns, from_id, to_id)
        self._tick()

    @_locked
    @stamped
    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        position = np.asarray(position, dtype=np.float64)
        self.mcap.write_cdr("/joint_setpoints", self._joints(t_ns, position), t_ns)
        if self.rerun:
            self.rerun.setpoints(t_ns, position)
            self.rerun.pump()  # once per control tick: the runtime sends setpoints every tick
        self._tick()

    @_locked
    @stamped
    def joint_state(self, t_ns: int, state: JointState) -> None:
        self.mcap.write_cdr("/joint_states", self._joints(t_ns, state.position, state.velocity, state.effort),
                            t_ns)
        if state.temperature is not None or state.fault_bits is not None:
            status = {"temperature": state.temperature, "fault_bits": state.fault_bits}
            self.mcap.write_cdr("/servo_status", string_msg(json_text(status)), t_ns)
        self.robot_topics.joints(t_ns, state.position)
        if self.rerun:
            self.rerun.joint_positions(t_ns, state.position)
            self.rerun.joint_series(t_ns, "velocity", state.velocity)
            self.rerun.joint_series(t_ns, "effort", state.effort)
        self._tick()

    @_locked
    @stamped
    def body(self, t_ns: int, body: BodyState) -> None:
        p, q = body.position, body.quaternion
        v, w = body.linear_velocity, body.angular_velocity
        self.mcap.write_cdr("/body/pose", self._pose(t_ns, p[0], p[1], p[2], q[1], q[2], q[3], q[0]), t_ns)
        self.mcap.write_cdr("/body/twist", self._world_twist(t_ns, v[0], v[1], v[2], w[0], w[1], w[2]), t_ns)
        self._tick()

    @_locked
    @stamped
    def odom(self, t_ns: int, position: np.ndarray, quaternion: np.ndarray, velocity: np.ndarray,
             angular_velocity: np.ndarray, pose_covariance: np.ndarray, twist_covariance: np.ndarray) -> None:
        self.mcap.write_cdr("/odom", self._odom(t_ns, odometry_values(position, quaternion, velocity,
                                                                       angular_velocity, pose_covariance,
                                                                       twist_covariance)), t_ns)
        self.robot_topics.base(t_ns, position, quaternion)
        if self.rerun:
            self.rerun.body(t_ns, position, quaternion)
        self._tick()

    @_locked
    @stamped
    def imu(self, t_ns: int, sample: ImuSample) -> None:
        self.mcap.write_cdr("/imu", self._imu(t_ns, sample), t_ns)
        self._tick()

    @_locked
    @stamped
    def mocap(self, t_ns: int, pose: PoseSample) -> None:
        p, q = pose.position, pose.orientation
        self.mcap.write_cdr("/mocap/pose", self._mocap(t_ns, p[0], p[1], p[2], q[1], q[2], q[3], q[0]), t_ns)
        self._tick()

    @_locked
    @stamped
    def ground_truth(self, t_ns: int, body: BodyState) -> None:
        q = body.quaternion
        rot = quat_matrix(q)  # body -> world: the twist goes into base_link (REP 105) by its transpose
        self.mcap.write_cdr("/ground_truth/odom", self._truth(t_ns, odometry_values(
            body.position, q, rot.T @ body.linear_velocity, rot.T @ body.angular_velocity, _NO_COVARIANCE,
            _NO_COVARIANCE)), t_ns)
        self._tick()

    @_locked
    @stamped
    def event(self, t_ns: int, kind: str, info: dict) -> None:
        self.mcap.write_cdr("/events", string_msg(json_text({"kind": kind, **info})), t_ns)
        self.robot_topics.diagnostics.event(kind, info)
        if self.rerun:
            self.rerun.event(t_ns, kind, info)
        self._tick()

    @_locked
    @stamped
    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        text = f'{{"period_ns":{int(period_ns)},"jitter_ns":{int(jitter_ns)},"overrun":{"true" if overrun else "false"}}}'
        self.mcap.write_cdr("/loop_timing", string_msg(text), t_ns)
        self.robot_topics.loop(t_ns, period_ns, jitter_ns, overrun)
        if self.rerun:
            self.rerun.loop_timing(t_ns, period_ns, jitter_ns, overrun)
        self._tick()

    @_locked
    @stamped
    def can_frame(self, t_ns: int, arbitration_id: int, data: bytes, is_rx: bool, is_fd: bool = False) -> None:
        self.mcap.write_cdr("/can/frames", self._can(t_ns, int(arbitration_id), bool(is_rx), bool(is_fd),
                                                     bytes(data)), t_ns)
        self.robot_topics.diagnostics.can["rx" if is_rx else "tx"] += 1
        self._tick()

    @_locked
    @stamped
    def adaptation(self, t_ns: int, summary: dict) -> None:
        """The adaptation's posterior after an update (dyretkit.runtime.adaptation.Adaptation.summary)."""
        self.mcap.write_cdr("/adaptation", string_msg(json_text(summary)), t_ns)
        if self.rerun:
            self.rerun.adaptation(t_ns, summary)
        self._tick()

    @_locked
    def bus_health(self, t_ns: int, health: Any) -> None:
        """The bus's `BusHealth` (ok, faults, counters); kept for the next /diagnostics, not logged alone."""
        self.robot_topics.diagnostics.health = health

    # -- flushing ------------------------------------------------------------------------------------
    def _tick(self) -> None:
        if self.rerun is not None and now_ns() >= self._rerun_next:
            self.rerun.flush()
            self._rerun_next = now_ns() + self._rerun_period
        if self.mcap.due():
            self.mcap.flush()

    @_locked
    def flush(self) -> None:
        """Close the MCAP chunk now and queue the buffered Rerun data (sent over the next ticks)."""
        if self.rerun is not None:
            self.rerun.flush()
        self.mcap.flush()

    def _fail(self, exc: Exception) -> None:
        """Abandon the log after a write failed: no footer is written over a chunk the disk refused (the
        stream reader reads a log cut there, as after a kill), the .rrd is closed as far as it goes, and
        the directory lock is released. Called with the lock held."""
        self.failed = f"{type(exc).__name__}: {exc}"
        self.mcap.abandon()
        with contextlib.suppress(Exception):
            self._stack.close()
        self.rerun = None

    def _remove_made(self) -> None:
        """After a start that failed: the log this recorder began and the directory it made go again."""
        if getattr(self, "mcap", None) is not None:
            with contextlib.suppress(OSError):
                (self.run_dir / RUN_LOG).unlink()
        if self._made_dir:
            with contextlib.suppress(OSError):  # not empty (someone else's file): it stays
                self.run_dir.rmdir()

    def discard(self) -> None:
        """Undo a recorder whose run never started (a later part of the start-up failed): nothing it began is
        left behind, no log, no lock, no directory it made, no .rrd."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.failed is None:
                self.mcap.abandon()
                with contextlib.suppress(Exception):
                    err = RuntimeError("the start failed")
                    self._stack.__exit__(RuntimeError, err, None)  # atomic_path drops the temp .rrd
            self.rerun = None
            self._remove_made()

    def close(self) -> None:
        """Idempotent; call it in `finally` (or use the recorder as a context manager). A failed recorder
        was closed when it failed: this does nothing more."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            if self.failed is not None:
                return
            try:
                self._stack.close()
            finally:
                self.rerun = None  # calls after close are ignored
