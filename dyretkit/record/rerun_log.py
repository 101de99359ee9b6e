"""The Rerun side of a log: buffered per channel and sent as columns, one `send_columns` per entity per batch.

`rr.log` costs about 50 µs a call (design.md), which at 100 Hz with a dozen joints would eat the control
tick; appending to a list costs well under a microsecond, and a batch goes out once per flush period (a live
viewer gets a shorter period). The same class serves a live run and `dyret replay`, so a replayed log and the
live recording are the same entities, rows and blueprint.
"""

from __future__ import annotations

import json
import os
import socket
import sys
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from functools import partial
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from dyretkit.errors import UserError
from dyretkit.record.robot3d import ROBOT, RobotPoser

CLOSE_TIMEOUT_S = 5.0
TIMELINE = "time"  # duration since the first message of the run
SETPOINT_COLOR = [230, 120, 20]
MEASURED_COLOR = [40, 110, 220]
TRUTH_COLOR = [150, 150, 150]  # the simulator's truth, drawn grey beside what the robot estimated
TRAIL_POINTS = 5000
EVENT_LEVEL = {"clamp": "WARN", "watchdog": "ERROR", "fault": "ERROR", "estop": "ERROR", "servo_status": "WARN"}
# per-joint quantities beside the position plots, where a log has them (entity `joint_<quantity>`, a line per
# joint: one send per batch for all twelve)
JOINT_QUANTITIES = {"velocity": "velocity (rad/s)", "effort": "effort (N·m)", "current": "current (A)",
                    "temperature": "temperature (°C)", "extension": "leg extension (mm)"}


DEFAULT_QUANTITIES = ("velocity", "effort")  # every run log of ours has them: in the first blueprint


def blueprint(joints: tuple[str, ...], imu: bool = False,
              quantities: Sequence[str] = DEFAULT_QUANTITIES) -> rrb.Blueprint:
    """`imu`: a log with an IMU topic (a foreign log, dyret replay) gets its plots in the middle column;
    `quantities` (of JOINT_QUANTITIES) that a log has get a tab each beside the joint positions."""
    imu_views = [rrb.TimeSeriesView(origin="imu", name="IMU: angular velocity (rad/s), acceleration (m/s²)")]
    joint_views = [rrb.TimeSeriesView(origin=f"joints/{j}", name=j) for j in joints]
    positions = rrb.Grid(*joint_views, grid_columns=3, name="joints: setpoint vs measured (rad)")
    tabs = [rrb.TimeSeriesView(origin=f"joint_{q}", name=JOINT_QUANTITIES[q]) for q in quantities]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="robot"),
                rrb.StateTimelineView(origin="primitive", name="active primitive"),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[6, 1, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="speed", name="speed (m/s): commanded vs achieved"),
                rrb.TimeSeriesView(origin="turn_rate", name="turn rate (rad/s): commanded vs achieved"),
                rrb.TimeSeriesView(origin="loop", name="loop timing (ms)"),
                *(imu_views if imu else []),
            ),
            rrb.Tabs(positions, *tabs) if tabs else positions,
            column_shares=[3, 2, 4],
        ),
        collapse_panels=False,
    )


def viewer_url(address: str) -> str:
    """`host:port` or a `rerun+http://host:port/proxy` URL -> the URL, after checking that something listens
    there: the gRPC sink would otherwise retry for seconds at start and at close, and drop the data."""
    url = address if "://" in address else f"rerun+http://{address}/proxy"
    parsed = urlparse(url.replace("rerun+", "", 1))
    try:
        host, port = parsed.hostname, parsed.port or 9876
    except ValueError:
        host = port = None
    if not host:
        raise UserError(f"--rerun-connect {address}: expected HOST:PORT or rerun+http://HOST:PORT/proxy")
    try:
        socket.create_connection((host, port), timeout=1.0).close()
    except OSError:
        raise UserError(f"--rerun-connect {address}: no Rerun viewer listening at {host}:{port} "
                        "(start one with `rerun`, or leave the flag out)") from None
    return url


def spawn_viewer(rec: rr.RecordingStream, bp: rrb.Blueprint) -> None:
    """Start a Rerun viewer and stream to it. The viewer executable comes with rerun-sdk into this
    environment's bin/; a `dyret` run without that folder on PATH must still find it."""
    from rerun.sinks import spawn as rr_spawn

    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        # the viewer would start, fail to open a window, and leave this process blocked on a dead socket
        raise UserError("--spawn: no display (DISPLAY and WAYLAND_DISPLAY are unset); write --rrd FILE and "
                        "open it where there is one, or --connect to a viewer running elsewhere")
    here = Path(sys.executable).parent / "rerun"
    try:
        rr_spawn(recording=rec, default_blueprint=bp, executable_path=str(here) if here.is_file() else None)
    except (RuntimeError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
        raise UserError(f"--spawn: cannot start the Rerun viewer ({first.rstrip('.')}); write --rrd FILE "
                        "and open it with `rerun FILE`") from None


def open_stream(*, rrd: Path | None, connect: str | None, spawn: bool, joints: tuple[str, ...],
                application_id: str, bp: rrb.Blueprint | None = None) -> rr.RecordingStream:
    """A Rerun recording stream to any mix of an .rrd file, a viewer at an address and a spawned viewer, all
    with the same blueprint."""
    rec = rr.RecordingStream(application_id)
    sinks: list = []
    if rrd is not None:
        sinks.append(rr.FileSink(str(rrd)))
    if connect:
        sinks.append(rr.GrpcSink(viewer_url(connect)))
    bp = bp if bp is not None else blueprint(joints)
    if spawn:
        spawn_viewer(rec, bp)
        if sinks:
            rec.set_sinks(*sinks, rr.GrpcSink(), default_blueprint=bp)
    elif sinks:
        rec.set_sinks(*sinks, default_blueprint=bp)
    rec.set_log_tick_enabled(False)
    rec.set_log_time_enabled(False)
    return rec


class _Series:
    """Parallel lists for one channel: times and values, drained by each batch."""

    __slots__ = ("t", "v")

    def __init__(self) -> None:
        self.t: list[int] = []
        self.v: list = []

    def add(self, t: int, v: object) -> None:
        self.t.append(t)
        self.v.append(v)

    def take(self) -> tuple[np.ndarray, list]:
        t, v = np.asarray(self.t, dtype=np.int64), self.v
        self.t, self.v = [], []
        return t, v


class _Trail:
    """A path over a whole log in bounded memory: every `stride`-th position, the stride doubled (and every
    other point kept) whenever 2 * TRAIL_POINTS are held, so any length of run draws as one line."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self._seen, self._stride = 0, 1

    def add(self, position: np.ndarray) -> None:
        self._seen += 1
        if self._seen % self._stride == 0:
            self.points.append(np.asarray(position, dtype=np.float64))
            if len(self.points) >= 2 * TRAIL_POINTS:
                self.points = self.points[::2]
                self._stride *= 2


class RerunLog:
    """The run's Rerun side: joint plots and the posed 3-D robot, sent in columns (much cheaper per value
    than `rr.log`), fed by the recorder and by replay alike."""

    def __init__(self, rec: rr.RecordingStream, poser: RobotPoser | None, joints: tuple[str, ...],
                 metadata: dict[str, str] | None = None):
        self.rec = rec
        self.poser = poser
        self.joints = joints
        self.t0: int | None = None
        self.rows = 0
        self.extension_names: tuple[str, ...] = ()  # names of the `extension` joint_series values
        self._s = {k: _Series() for k in ("command", "achieved", "truth", "setpoints", "joints", "body", "loop",
                                          "events", "switch", "imu")}
        self._last_body: tuple[int, np.ndarray, np.ndarray] | None = None
        self._imu_seen = False
        self._sent_views: tuple[bool, tuple[str, ...]] = (False, DEFAULT_QUANTITIES)  # the stream's blueprint
        self._quantities: dict[str, _Series] = {}  # joint_series, in the order first seen
        self._styled: set[str] = set()  # quantities whose line names are logged
        self._trail = _Trail()  # body positions, drawn once as the trajectory at close
        self._truth_trail = _Trail()  # the simulator's true path (/ground_truth/odom), beside it
        self._jobs: deque = deque()
        for j in joints:
            rec.log(f"joints/{j}/setpoint", rr.SeriesLines(names="setpoint", colors=SETPOINT_COLOR), static=True)
            rec.log(f"joints/{j}/measured", rr.SeriesLines(names="measured", colors=MEASURED_COLOR), static=True)
        for q in ("speed", "turn_rate"):
            rec.log(f"{q}/commanded", rr.SeriesLines(names="commanded", colors=SETPOINT_COLOR), static=True)
            rec.log(f"{q}/achieved", rr.SeriesLines(names="achieved", colors=MEASURED_COLOR), static=True)
            rec.log(f"{q}/truth", rr.SeriesLines(names="truth (simulator)", colors=TRUTH_COLOR), static=True)
        rec.log("loop/overrun", rr.SeriesPoints(names="overrun", colors=[220, 30, 30]), static=True)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if poser is not None:
            poser.log_geometry(rec)
        if metadata:
            table = "\n".join(f"| {k} | `{v}` |" for k, v in sorted(metadata.items()))
            rec.log("run/metadata", rr.TextDocument(f"| key | value |\n|---|---|\n{table}\n",
                                                    media_type="text/markdown"), static=True)

    def _time(self, t_ns: int) -> int:
        if self.t0 is None:
            self.t0 = t_ns
        return t_ns

    def command(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """Queue a commanded-velocity sample (sent in batches, not per tick)."""
        self._s["command"].add(self._time(t_ns), (speed, turn_rate))

    def achieved(self, t_ns: int, speed: float, turn_rate: float) -> None:
        """Queue a delivered-velocity sample (sent in batches, not per tick)."""
        self._s["achieved"].add(self._time(t_ns), (speed, turn_rate))

    def truth(self, t_ns: int, position: np.ndarray, speed: float, turn_rate: float) -> None:
        """Queue the simulator's truth (a run log's /ground_truth/odom): its speed and turn rate beside the
        estimate's `achieved`, and its path beside the estimate's trajectory, so a replay shows how far the
        robot's own estimate is from what happened."""
        self._s["truth"].add(self._time(t_ns), (speed, turn_rate))
        self._truth_trail.add(position)

    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        """Queue joint setpoints for the plots beside the measured positions."""
        self._s["setpoints"].add(self._time(t_ns), position)

    def joint_positions(self, t_ns: int, position: np.ndarray) -> None:
        """Queue measured joint positions (the plots and the 3D pose)."""
        self._s["joints"].add(self._time(t_ns), position)

    def body(self, t_ns: int, position: np.ndarray, quaternion_wxyz: np.ndarray) -> None:
        """Queue a chassis pose sample; the 3D robot is posed from it and the joint samples."""
        self._s["body"].add(self._time(t_ns), (position, quaternion_wxyz))
        self._trail.add(position)

    def joint_series(self, t_ns: int, quantity: str, values: np.ndarray) -> None:
        """Queue one per-joint quantity (of JOINT_QUANTITIES: values in canonical order; `extension` per
        extension name of `extension_names`); a quantity's first sample adds its tab to the blueprint."""
        if quantity not in self._quantities:
            self._quantities[quantity] = _Series()
        self._quantities[quantity].add(self._time(t_ns), np.asarray(values, dtype=np.float64))

    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        """Queue a control-loop timing sample (period, jitter, overrun)."""
        self._s["loop"].add(self._time(t_ns), (period_ns, jitter_ns, overrun))

    def event(self, t_ns: int, kind: str, info: dict) -> None:
        """Queue an event for the text log."""
        self._s["events"].add(self._time(t_ns), (kind, info))

    def switch(self, t_ns: int, from_id: str | None, to_id: str) -> None:
        """Queue a primitive switch (the id now running)."""
        self._s["switch"].add(self._time(t_ns), to_id)

    def adaptation(self, t_ns: int, summary: dict) -> None:
        """Per primitive, in descriptor space (x turn rate, y speed): the label (prior, grey) and what the
        runtime learned it does on this robot (orange), with a line from one to the other where it moved."""
        self._jobs.append(partial(self._adaptation_job, self._time(t_ns), summary))

    def _adaptation_job(self, t_ns: int, summary: dict) -> None:
        prior = np.asarray(summary.get("prior") or [], dtype=np.float64).reshape(-1, 2)
        learned = np.asarray(summary.get("learned") or [], dtype=np.float64).reshape(-1, 2)
        if not len(prior) or prior.shape != learned.shape:
            return
        t0 = self.t0 if self.t0 is not None else t_ns  # set by _time, which gave us t_ns
        self.rec.set_time(TIMELINE, duration=np.timedelta64(t_ns - t0, "ns"))
        ids = summary.get("ids")
        self.rec.log("adaptation/prior", rr.Points2D(prior, colors=[150, 150, 150], radii=0.004, labels=ids))
        self.rec.log("adaptation/learned", rr.Points2D(learned, colors=[240, 140, 30], radii=0.004, labels=ids))
        moved = np.flatnonzero(np.hypot(*(learned - prior).T) > 1e-4)
        self.rec.log("adaptation/shift", rr.LineStrips2D(np.stack([prior[moved], learned[moved]], axis=1),
                                                          colors=[240, 140, 30]))
        stance = summary.get("stance_mm")  # the levelled leg heights (runtime/stance.py), mm per leg
        if isinstance(stance, list) and stance and all(isinstance(h, int | float) for h in stance):
            self.rec.log("adaptation/stance_mm", rr.BarChart(np.asarray(stance, dtype=np.float64)))
        self.rec.reset_time()
        self.rows += 1

    def imu(self, t_ns: int, angular_velocity: Sequence[float], linear_acceleration: Sequence[float]) -> None:
        """An IMU sample (foreign logs; the DyRET runtime logs none yet): 6 plots, and the view for them."""
        self._imu_seen = True
        self._s["imu"].add(self._time(t_ns), (*angular_velocity, *linear_acceleration))

    # -- batches -------------------------------------------------------------------------------------
    # `flush` only drains the buffers into a queue of sends (cheap); `pump` does a few sends per control
    # tick. One batch is ~45 `send_columns` of about 0.2-1 ms each on this machine: all at once they stalled
    # a tick for 20-30 ms (dyret bench record), spread one or two per tick they stay under a millisecond.
    def _index(self, t: np.ndarray) -> list[rr.TimeColumn]:
        return [rr.TimeColumn(TIMELINE, duration=(t - self.t0).astype("timedelta64[ns]"))]

    def _send(self, path: str, t: np.ndarray, columns: Iterable[rr.ComponentColumn]) -> None:
        self.rec.send_columns(path, indexes=self._index(t), columns=columns)
        self.rows += len(t)

    def _send_built(self, path: str, t: np.ndarray, build: Callable[..., Iterable[rr.ComponentColumn]],
                    kwargs: dict) -> None:
        self._send(path, t, build(**kwargs))  # the columns are built in the job: that is part of its cost

    def _scalars(self, path: str, t: np.ndarray, values: np.ndarray) -> None:
        self._jobs.append(partial(self._send_built, path, t, rr.Scalars.columns, {"scalars": values}))

    def _views(self) -> tuple[bool, tuple[str, ...]]:
        """What the blueprint shows beyond the default: the IMU, and the joint quantities in order."""
        extra = tuple(q for q in self._quantities if q not in DEFAULT_QUANTITIES)
        return self._imu_seen, (*DEFAULT_QUANTITIES, *extra)

    def flush(self) -> None:
        """Take everything buffered into the send queue (the sends happen in `pump` or `drain`)."""
        s = self._s
        views = self._views()
        if views != self._sent_views:  # a log with an IMU or more joint quantities: one new blueprint
            self._sent_views = views
            self.rec.send_blueprint(blueprint(self.joints, imu=views[0], quantities=views[1]))
        for key in ("command", "achieved", "truth"):
            t, v = s[key].take()
            if len(t):
                a = np.asarray(v, dtype=np.float64)
                label = {"command": "commanded"}.get(key, key)
                self._scalars(f"speed/{label}", t, a[:, 0])
                self._scalars(f"turn_rate/{label}", t, a[:, 1])
        tb, vb = s["body"].take()
        for key, label in (("setpoints", "setpoint"), ("joints", "measured")):
            t, v = s[key].take()
            if len(t):
                a = np.asarray(v, dtype=np.float64)
                for j, name in enumerate(self.joints):
                    self._scalars(f"joints/{name}/{label}", t, a[:, j])
                if key == "joints" and self.poser is not None:
                    self._jobs.append(self._pose_job(self.poser, t, a, tb, vb, self._last_body))
        if len(tb):  # the newest base pose carries over to the joint samples of the next batch
            self._last_body = (int(tb[-1]), np.asarray(vb[-1][0]), np.asarray(vb[-1][1]))
        t, v = s["loop"].take()
        if len(t):
            a = np.asarray(v, dtype=np.float64)
            self._scalars("loop/period_ms", t, a[:, 0] / 1e6)
            self._scalars("loop/jitter_ms", t, a[:, 1] / 1e6)
            over = a[:, 2] > 0
            if over.any():
                self._scalars("loop/overrun", t[over], a[over, 0] / 1e6)
        t, v = s["imu"].take()
        if len(t):
            a = np.asarray(v, dtype=np.float64)
            for k, name in enumerate(("angular_velocity/x", "angular_velocity/y", "angular_velocity/z",
                                      "linear_acceleration/x", "linear_acceleration/y", "linear_acceleration/z")):
                self._scalars(f"imu/{name}", t, a[:, k])
        for quantity, series in self._quantities.items():
            t, v = series.take()
            a = np.asarray(v, dtype=np.float64)
            if len(t) and np.isfinite(a).any():  # a quantity the log does not know (all NaN) draws nothing
                if quantity not in self._styled:  # one entity, a named line per joint: one send per batch
                    self._styled.add(quantity)
                    names = self.extension_names if quantity == "extension" else self.joints
                    self.rec.log(f"joint_{quantity}", rr.SeriesLines(names=list(names)), static=True)
                self._scalars(f"joint_{quantity}", t, a)
        t, v = s["switch"].take()
        if len(t):
            self._jobs.append(partial(self._send_built, "primitive", t, rr.StateChange.columns, {"state": v}))
        t, v = s["events"].take()
        if len(t):
            text = [f"{kind}: {json.dumps(info, default=str, separators=(',', ':'))}" for kind, info in v]
            level = [EVENT_LEVEL.get(kind, "INFO") for kind, _ in v]
            self._jobs.append(partial(self._send_built, "events", t, rr.TextLog.columns,
                                      {"text": text, "level": level}))

    def pump(self) -> None:
        """A control tick's share of the queue: one send, more when a backlog builds up."""
        for _ in range(min(len(self._jobs), 1 + len(self._jobs) // 64)):
            self._jobs.popleft()()

    def drain(self) -> None:
        """Send every queued job now (at close: nothing is left behind)."""
        while self._jobs:
            self._jobs.popleft()()

    def _pose_job(self, poser: RobotPoser, t: np.ndarray, joints: np.ndarray, tb: np.ndarray, vb: list,
                  before: tuple[int, np.ndarray, np.ndarray] | None) -> Callable[[], None]:
        def job() -> None:
            times, poses = list(tb), list(vb)
            if before is not None:  # the newest base pose of the previous batch
                times.insert(0, before[0])
                poses.insert(0, (before[1], before[2]))
            base_pos = base_quat = None
            if times:
                # The newest base pose at or before each joint sample (the earliest one for samples before it).
                k = np.clip(np.searchsorted(np.asarray(times), t, side="right") - 1, 0, len(times) - 1)
                base_pos = np.array([poses[i][0] for i in k])
                base_quat = np.array([poses[i][1] for i in k])
            pos, quat = poser.pose(joints, base_pos, base_quat)
            for i, (_, name) in enumerate(poser.bodies):
                p, q = pos[:, i], quat[:, i]
                self._jobs.appendleft(partial(self._send_built, f"{ROBOT}/{name}", t, rr.Transform3D.columns,
                                              {"translation": p, "quaternion": q}))
        return job

    def close(self) -> None:
        """Send what is queued and disconnect; the final flush is bounded, as a viewer that went away would
        otherwise hold the run's exit forever."""
        self.flush()
        self.drain()
        if len(self._trail.points) > 1:  # the body's path over the whole log, as one line
            self.rec.log("world/trajectory", rr.LineStrips3D([np.asarray(self._trail.points)], colors=[[40, 160, 80]], radii=0.003),
                         static=True)
        if len(self._truth_trail.points) > 1:
            self.rec.log("world/truth_trajectory", rr.LineStrips3D([np.asarray(self._truth_trail.points)],
                                                                   colors=[TRUTH_COLOR], radii=0.003), static=True)
        # Bounded: with a live viewer that is gone (or never came) an unbounded flush waits forever.
        try:
            self.rec.flush(timeout_sec=CLOSE_TIMEOUT_S)
        except RuntimeError as exc:  # rerun: "Flush timed out - not all log messages were sent"
            sys.stderr.write(f"dyret: warning: Rerun viewer did not take the whole recording ({exc})\n")
        self.rec.disconnect()
