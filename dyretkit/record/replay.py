"""`dyret replay`: a run log (ours, from the simulator or the robot, a ROS 2 log another tool wrote, or a ROS 1
bag of the DyRET lab's) or an evolve log -> a Rerun recording.

A run log drives the same `RerunLog` as a live run, so a replayed log and a live `.rrd` have the same entities,
blueprint and application id (open a simulator replay and a robot replay together and Rerun lists both under
one blueprint, side by side). Topics are matched to what the recording draws (a *role*) by our topic names,
then, in a log dyretkit did not write, by message type; `--topic-map TOPIC=ROLE` decides the rest. The result
says per topic what was drawn and what was skipped and why; a log with nothing to draw is an error. A ROS 1
bag is read by `ros1.Ros1Reader` into the same entries; DyRET's own messages (dyret_msgs) get roles of their
own, and its IMU and motion capture are turned into our frames (docs/replay-ros1.md).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
from tqdm import tqdm

from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path
from dyretkit.record import dyret_msgs as dm
from dyretkit.record.reader import LogEntry, LogReader
from dyretkit.record.recorder import model_from_bytes
from dyretkit.record.rerun_log import RerunLog, open_stream
from dyretkit.record.robot3d import RobotPoser
from dyretkit.record.ros1 import Ros1Reader, header_stamp_ns, is_ros1_bag
from dyretkit.record.schemas import EVOLVE_TOPICS, MODEL_ATTACHMENT, RUN_METADATA, RUN_TOPICS
from dyretkit.record.sensorlog import GAIT_PERIOD_S, MocapRates
from dyretkit.robot import build_model, load_meta, model_hash

BATCH_NS = 1_000_000_000  # send a Rerun batch per second of log time

JOINT_STATE = "sensor_msgs/msg/JointState"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
TF = "tf2_msgs/msg/TFMessage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
STRING = "std_msgs/msg/String"
SKIP = "skip"

# role -> the message types it can draw (a --topic-map entry is checked against this)
ROLE_TYPES: dict[str, frozenset[str]] = {
    "joint_states": frozenset({JOINT_STATE}),       # measured joints: plots and the 3D robot
    "joint_setpoints": frozenset({JOINT_STATE}),    # setpoint plots
    "command": frozenset({TWIST, TWIST_STAMPED, ODOMETRY}),  # linear.x = speed, angular.z = turn rate
    "achieved": frozenset({TWIST, TWIST_STAMPED, ODOMETRY}),
    "body_pose": frozenset({POSE_STAMPED, ODOMETRY, TF}),     # TF: the transform whose child is the chassis
    "odometry": frozenset({ODOMETRY}),              # achieved speed and turn rate + body pose
    "imu": frozenset({IMU}),                        # angular velocity and linear acceleration plots
    "primitive_switch": frozenset({STRING}),        # our JSON payloads
    "events": frozenset({STRING}),
    "loop_timing": frozenset({STRING}),
    "adaptation": frozenset({STRING}),              # the runtime's posterior per update (runtime/adaptation.py)
    "dyret_state": frozenset({dm.STATE}),           # DyRET's joints: positions, velocities, currents, ...
    "dyret_command": frozenset({dm.POSE}),          # DyRET's joint setpoints
    "mocap": frozenset({POSE_STAMPED}),             # a body pose, and the speed and turn rate it implies
    "ground_truth": frozenset({ODOMETRY}),          # the simulator's truth, drawn grey beside the estimate
}
ROLES = (*ROLE_TYPES, SKIP)
# what each role draws: one topic per quantity (the first whose message is drawn), except that several TF
# topics (/tf and /tf_static) may share the body pose
DRAWS = {role: (role,) for role in ROLE_TYPES} | {"odometry": ("achieved", "body_pose"),
                                                  "mocap": ("achieved", "body_pose"),
                                                  "dyret_state": ("joint_states",),  # set points: state_setpoints
                                                  "dyret_command": ("joint_setpoints",)}
# our topic names (with their type from RUN_TOPICS), in any log
OUR_ROLES = {"/command": "command", "/achieved": "achieved", "/joint_setpoints": "joint_setpoints",
             "/joint_states": "joint_states", "/body/pose": "body_pose", "/odom": "body_pose",
             "/primitive/switch": "primitive_switch",
             "/events": "events", "/loop_timing": "loop_timing", "/adaptation": "adaptation",
             "/ground_truth/odom": "ground_truth", "/imu": "imu"}
# topics another robot's log names the same but means more by: its /odom draws the achieved speed too
THEIR_ODOM = frozenset({"/odom"})
# a log dyretkit did not write: by message type
TYPE_ROLES = {JOINT_STATE: "joint_states", TWIST: "command", TWIST_STAMPED: "command", ODOMETRY: "odometry",
              IMU: "imu", TF: "body_pose", POSE_STAMPED: "body_pose", dm.STATE: "dyret_state",
              dm.POSE: "dyret_command"}
# a DyRET bag: its motion capture is the reference pose, and implies the achieved speed and turn rate
DYRET_TYPE_ROLES = TYPE_ROLES | {POSE_STAMPED: "mocap"}
CHASSIS_FRAMES = ("base", "base_link")  # TF child frames taken as the chassis (ours, then ROS's convention)


@dataclass
class TopicSummary:
    """What replay did with one topic: the role it was given, messages read and drawn, and the first reason
    any were skipped (printed, so a foreign log that draws nothing says why)."""

    datatype: str
    role: str | None = None
    messages: int = 0
    drawn: int = 0
    reason: str = ""  # why messages were skipped (the first reason met)


@dataclass
class ReplayResult:
    """What a replay read: messages per topic, whether the log was cut short, and where the model came from."""

    counts: dict[str, int] = field(default_factory=dict)
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    truncated: bool = False
    model_source: str = ""
    last_t_ns: int | None = None
    kind: str = "run"  # or "evolve"
    missing: list[str] = field(default_factory=list)  # DyRET's topics a DyRET bag does not have

    @property
    def drawn(self) -> int:
        """Messages drawn over all topics: zero means the replay produced an empty recording."""
        return sum(t.drawn for t in self.topics.values())

    def summary(self) -> list[str]:
        """`drawn: /a 500 (joint_states)` and `skipped: /b 20 (why)`: what the recording holds, per topic."""
        drawn = [f"{k} {t.drawn} ({t.role})" for k, t in self.topics.items() if t.drawn]
        skipped = [f"{k} {t.messages - t.drawn} ({t.reason})" for k, t in self.topics.items()
                   if t.messages > t.drawn]
        missing = [f"missing: {', '.join(self.missing)} (DyRET's topics this bag does not have)"] if self.missing else []
        return [f"drawn: {', '.join(drawn) or 'nothing'}", *([f"skipped: {', '.join(skipped)}"] if skipped else []),
                *missing]


def parse_topic_map(items: list[str] | None) -> dict[str, str]:
    """`TOPIC=ROLE` items (the --topic-map option) -> {topic: role}; one-line errors."""
    out: dict[str, str] = {}
    for item in items or []:
        topic, sep, role = item.partition("=")
        topic, role = topic.strip(), role.strip()
        if not sep or not topic or not role:
            raise UserError(f"--topic-map {item}: expected TOPIC=ROLE (e.g. /dyret/joint_states=joint_states)")
        if role not in ROLES:
            raise UserError(f"--topic-map {item}: unknown role '{role}' (roles: {', '.join(ROLES)})")
        if topic in out:
            raise UserError(f"--topic-map {item}: {topic} is mapped twice")
        out[topic] = role
    return out


def _leg_lengths(reader: Ros1Reader) -> tuple[float, float, str]:
    """A DyRET bag's leg extensions (mm) from its first State: the mean femur and tibia extension over the four
    legs (as DyRET's own controller averages them), clamped to what the model can be built with."""
    topics = {k for k, v in reader.topics.items() if v == dm.STATE}
    first = None
    if topics:
        states = reader.entries(topics=topics)
        first = next(states, None)
        states.close()  # the bag is closed now, not when the generator is collected
    if first is None:
        return 0.0, 0.0, " (no State in the bag: leg extensions 0 mm)"
    ext = np.array([p.position for p in first.msg.prismatic], dtype=np.float64)
    if len(ext) != 8 or not np.all(np.isfinite(ext)):
        return 0.0, 0.0, " (State.prismatic is not 8 finite lengths: leg extensions 0 mm)"
    limits = load_meta().extension_limits
    out = []
    for key, value in (("femur_mm", float(ext[0::2].mean())), ("tibia_mm", float(ext[1::2].mean()))):
        lo, hi = limits.get(key, (0.0, 0.0))
        out.append(min(max(value, lo), hi))
    note = "" if np.allclose(out, [ext[0::2].mean(), ext[1::2].mean()]) else " (clamped to the model's range)"
    return out[0], out[1], f" from the bag's first State{note}"


def _model_for(reader: LogReader | Ros1Reader, femur_mm: float | None,
               tibia_mm: float | None) -> tuple[mujoco.MjModel, str]:
    if isinstance(reader, Ros1Reader):
        f, t, note = _leg_lengths(reader)
        f, t = (femur_mm if femur_mm is not None else f), (tibia_mm if tibia_mm is not None else t)
        note = "" if femur_mm is not None or tibia_mm is not None else note
        return build_model(f, t), f"build_model(femur_mm={f:g}, tibia_mm={t:g}){note}"
    if femur_mm is None and tibia_mm is None and MODEL_ATTACHMENT in reader.attachments:
        try:
            return model_from_bytes(reader.attachments[MODEL_ATTACHMENT]), "attachment"
        except Exception:  # an MJB from another MuJoCo version: fall back to building the model
            pass
    meta = reader.metadata.get(RUN_METADATA, {})
    logged = meta.get("model_hash")
    if logged and logged != model_hash():
        source_note = f" (the log's model_hash {logged[:12]} is not this checkout's model: the 3D robot may differ)"
    else:
        source_note = ""
    try:
        f = float(femur_mm if femur_mm is not None else meta.get("femur_mm", 0.0))
        t = float(tibia_mm if tibia_mm is not None else meta.get("tibia_mm", 0.0))
    except ValueError:
        raise UserError(f"{reader.path}: metadata femur_mm/tibia_mm are not numbers") from None
    return build_model(f, t), f"build_model(femur_mm={f:g}, tibia_mm={t:g}){source_note}"




def _twist(msg: SimpleNamespace, datatype: str) -> tuple[float, float]:
    t = msg if datatype == TWIST else msg.twist.twist if datatype == ODOMETRY else msg.twist
    return float(t.linear.x), float(t.angular.z)


def _pose(msg: SimpleNamespace, datatype: str) -> tuple[np.ndarray, np.ndarray]:
    p = msg.pose.pose if datatype == ODOMETRY else msg.pose
    o = p.orientation
    return np.array([p.position.x, p.position.y, p.position.z]), np.array([o.w, o.x, o.y, o.z])


class _Dispatch:
    """Decoded messages (ROS 2, or ROS 1 from a bag) -> RerunLog calls. Each topic gets a role at its first
    message; a handler returns None when it drew the message, else why not."""

    def __init__(self, rlog: RerunLog, joints: tuple[str, ...], topic_map: Mapping[str, str], ours: bool,
                 dyret: bool = False, state_setpoints: bool = False, gait_period_s: float = GAIT_PERIOD_S):
        self.rlog = rlog
        self.joints = joints
        self.topic_map = topic_map
        self.ours = ours  # a dyretkit run log: its /tf, /diagnostics, ... repeat what is drawn from our topics
        self.dyret = dyret  # a DyRET bag: its IMU and motion capture are in DyRET's frames
        self.state_setpoints = state_setpoints  # no command topic: State.set_point draws the setpoint plots
        self._mocap_rates = MocapRates(gait_period_s)
        self._servo = dm.servo_to_canonical()
        self._status = np.zeros(len(joints), dtype=np.int64)
        rlog.extension_names = tuple(f"{leg}_{seg}" for leg in dm.PRISMATIC_LEGS for seg in ("femur", "tibia"))
        self.topics: dict[str, TopicSummary] = {}
        self.owner: dict[str, str] = {}  # role -> the topic drawing it
        self._order: dict[tuple[str, ...], np.ndarray | None] = {}
        self._handlers: dict[str, Callable[[int, SimpleNamespace, str], str | None]] = {
            "joint_states": self._joint_states, "joint_setpoints": self._joint_setpoints,
            "command": self._command, "achieved": self._achieved, "body_pose": self._body_pose,
            "odometry": self._odometry, "imu": self._imu, "primitive_switch": self._switch,
            "events": self._events, "loop_timing": self._loop_timing, "adaptation": self._adaptation,
            "dyret_state": self._dyret_state, "dyret_command": self._dyret_command, "mocap": self._mocap,
            "ground_truth": self._ground_truth}

    def _canonical(self, names: Sequence[str], values: Sequence[float]) -> np.ndarray | None:
        key = tuple(names)
        if key not in self._order:
            try:
                self._order[key] = np.array([key.index(j) for j in self.joints]) if key else None
            except ValueError:
                self._order[key] = None  # a joint set that is not this robot's
        idx = self._order[key]
        if idx is None or len(values) != len(key):
            return None
        return np.asarray(values, dtype=np.float64)[idx]

    def _assign(self, topic: str, datatype: str) -> TopicSummary:
        s = self.topics[topic] = TopicSummary(datatype)
        if topic in self.topic_map:
            role = self.topic_map[topic]
            if role == SKIP:
                s.reason = "--topic-map skip"
                return s
            if datatype not in ROLE_TYPES[role]:
                raise UserError(f"--topic-map {topic}={role}: {topic} holds {datatype}; {role} takes "
                                f"{', '.join(sorted(ROLE_TYPES[role]))}")
        elif RUN_TOPICS.get(topic) == datatype and topic in OUR_ROLES and (self.ours or topic not in THEIR_ODOM):
            role = OUR_ROLES[topic]
        elif self.ours:
            s.reason = "kept in the log, not drawn" if topic in RUN_TOPICS else f"no role for {datatype}"
            return s
        elif datatype in (roles := DYRET_TYPE_ROLES if self.dyret else TYPE_ROLES):
            role = roles[datatype]
        else:
            s.reason = f"no role for {datatype}; draw it with --topic-map {topic}=ROLE"
            return s
        s.role = role
        return s

    def _not_ours(self, s: TopicSummary, msg: SimpleNamespace) -> str | None:
        """Another robot's JointState: said before any conflict (mapping it elsewhere would not help)."""
        if s.datatype == JOINT_STATE and self._joints(msg) is None:
            return "joint names are not this robot's"
        return None

    def _taken_by(self, topic: str, s: TopicSummary, role: str) -> str | None:
        for quantity in DRAWS[role]:
            other = self.owner.get(quantity)
            if other is not None and other != topic and not (s.datatype == TF == self.topics[other].datatype):
                return f"{quantity} is drawn from {other}; choose with --topic-map {topic}=ROLE"
        return None

    def __call__(self, topic: str, datatype: str, t: int, msg: SimpleNamespace) -> None:
        s = self.topics.get(topic) or self._assign(topic, datatype)
        s.messages += 1
        role = s.role
        if role is None:
            return
        why = self._not_ours(s, msg) or self._taken_by(topic, s, role) or self._handlers[role](t, msg, datatype)
        if why is None:
            s.drawn += 1
            if s.drawn == 1:  # a topic claims what it draws with its first drawn message
                for quantity in DRAWS[role]:
                    self.owner.setdefault(quantity, topic)
        elif not s.reason:
            s.reason = why

    # -- handlers: None = drawn, else why not ---------------------------------------------------------
    def _joints(self, msg: SimpleNamespace) -> np.ndarray | None:
        return self._canonical(msg.name, msg.position)

    def _joint_states(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        q = self._joints(msg)
        if q is None:
            return "joint names are not this robot's"
        self.rlog.joint_positions(t, q)
        for quantity in ("velocity", "effort"):  # where the message has them for every joint
            values = self._canonical(msg.name, getattr(msg, quantity))
            if values is not None:
                self.rlog.joint_series(t, quantity, values)
        return None

    def _joint_setpoints(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        q = self._joints(msg)
        if q is None:
            return "joint names are not this robot's"
        self.rlog.setpoints(t, q)
        return None

    def _command(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        self.rlog.command(t, *_twist(msg, datatype))
        return None

    def _achieved(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        self.rlog.achieved(t, *_twist(msg, datatype))
        return None

    def _body_pose(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        if datatype == TF:
            chassis = [tr for tr in msg.transforms if tr.child_frame_id in CHASSIS_FRAMES]
            if not chassis:
                return f"no transform to the chassis ({' or '.join(CHASSIS_FRAMES)})"
            tr = chassis[0].transform
            p, o = tr.translation, tr.rotation
            self.rlog.body(t, np.array([p.x, p.y, p.z]), np.array([o.w, o.x, o.y, o.z]))
            return None
        self.rlog.body(t, *self._pose(msg, datatype))
        return None

    def _pose(self, msg: SimpleNamespace, datatype: str) -> tuple[np.ndarray, np.ndarray]:
        p, q = _pose(msg, datatype)
        if self.dyret and datatype == POSE_STAMPED:
            return dm.vector_to_ours(p), dm.body_quat_to_ours(q, world_too=True)[0]
        return p, q

    def _odometry(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        self.rlog.achieved(t, *_twist(msg, datatype))
        self.rlog.body(t, *_pose(msg, datatype))
        return None

    def _ground_truth(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        p, _ = _pose(msg, datatype)
        self.rlog.truth(t, p, *_twist(msg, datatype))
        return None

    def _imu(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        w, a = msg.angular_velocity, msg.linear_acceleration
        wv, av = np.array([w.x, w.y, w.z]), np.array([a.x, a.y, a.z])
        if self.dyret:
            wv, av = dm.vector_to_ours(wv), dm.vector_to_ours(av)
        self.rlog.imu(t, tuple(wv), tuple(av))
        return None

    def _mocap(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        p, q = self._pose(msg, datatype)
        self.rlog.body(t, p, q)
        rates = self._mocap_rates.update(header_stamp_ns(msg) or t, p, q)
        if rates is not None:
            self.rlog.achieved(t, *rates)
        return None

    def _dyret_state(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        rev = msg.revolute
        if len(rev) != len(self.joints):
            return f"{len(rev)} revolute joints, not {len(self.joints)}"
        a = np.array([[r.position, r.velocity, r.current, r.temperature, r.set_point, r.status] for r in rev],
                     dtype=np.float64)[self._servo]
        self.rlog.joint_positions(t, a[:, 0])
        if self.state_setpoints:
            self.rlog.setpoints(t, a[:, 4])
        for k, quantity in ((1, "velocity"), (2, "current"), (3, "temperature")):
            self.rlog.joint_series(t, quantity, a[:, k])
        ext = np.array([p.position for p in msg.prismatic], dtype=np.float64)
        if len(ext) == len(self.rlog.extension_names):
            self.rlog.joint_series(t, "extension", ext)
        status = a[:, 5].astype(np.int64)
        for j in np.flatnonzero(status != self._status):  # each change of a servo's status, once
            code = int(status[j])
            self.rlog.event(t, "servo_status", {"joint": self.joints[j], "status": code,
                                                "meaning": dm.STATUS_NAMES.get(code, "unknown code")
                                                if code else "cleared"})
        self._status = status
        return None

    def _dyret_command(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        q = np.asarray(msg.revolute, dtype=np.float64)
        if len(q) != len(self.joints):
            return f"{len(q)} revolute setpoints (a prismatic-only command)"
        self.rlog.setpoints(t, q[self._servo])
        return None

    @staticmethod
    def _json(msg: SimpleNamespace) -> dict | None:
        try:
            doc = json.loads(msg.data)
        except (ValueError, RecursionError):  # a message of a stranger's log: not ours, not drawn
            return None
        return doc if isinstance(doc, dict) else None

    def _switch(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        doc = self._json(msg)
        if doc is None or "to" not in doc:
            return "not a JSON {from, to} switch"
        self.rlog.switch(t, doc.get("from"), str(doc["to"]))
        return None

    def _events(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        doc = self._json(msg)
        if doc is None:
            return "not a JSON event"
        self.rlog.event(t, str(doc.pop("kind", "event")), doc)
        return None

    def _adaptation(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        doc = self._json(msg)
        if doc is None or "prior" not in doc or "learned" not in doc:
            return "not a JSON adaptation summary {prior, learned, ...}"
        self.rlog.adaptation(t, doc)
        return None

    def _loop_timing(self, t: int, msg: SimpleNamespace, datatype: str) -> str | None:
        doc = self._json(msg)
        bad = "not a JSON {period_ns, jitter_ns, overrun}"
        if doc is None:
            return bad
        try:
            self.rlog.loop_timing(t, int(doc["period_ns"]), int(doc["jitter_ns"]), bool(doc["overrun"]))
        except (TypeError, KeyError, ValueError):
            return bad
        return None


def _nothing_drawn(log: Path, result: ReplayResult, bag: bool = False) -> UserError:
    expected = f" (none of DyRET's topics {', '.join(dm.TOPICS)})" if bag else ""
    if not result.topics:
        return UserError(f"{log}: nothing to draw: the log holds no "
                         f"{'message' if bag else 'ROS 2 (cdr) message'}{expected}")
    skipped = "; ".join(f"{k}: {t.messages} x {t.datatype} ({t.reason})" for k, t in result.topics.items())
    return UserError(f"{log}: nothing to draw{expected}: {skipped}; map a topic with --topic-map TOPIC=ROLE "
                     f"(roles: {', '.join(ROLE_TYPES)})")


def _is_evolve(reader: LogReader, first: LogEntry | None) -> bool:
    from dyretkit.record.evolve_log import EVOLVE_METADATA  # matplotlib: only when an evolve log is replayed

    return EVOLVE_METADATA in reader.metadata or (first is not None and first.topic in EVOLVE_TOPICS)


def replay(log: Path, *, rrd: Path | None = None, spawn: bool = False, connect: str | None = None,
           femur_mm: float | None = None, tibia_mm: float | None = None, progress: bool = True,
           topic_map: Mapping[str, str] | None = None, gait_period_s: float = GAIT_PERIOD_S) -> ReplayResult:
    """Turn a run or evolve log (ours, another ROS 2 MCAP, or a ROS 1 bag) into a Rerun recording: to an .rrd,
    a spawned viewer or a running one. Foreign topics are matched to roles by type, or by `topic_map`;
    `gait_period_s` is the window of the speed and turn rate a motion-capture topic implies."""
    log = Path(log)
    if rrd is None and not spawn and not connect:
        raise UserError("replay needs an output: --rrd OUT, --spawn or --connect ADDRESS")
    if not gait_period_s > 0:
        raise UserError(f"--gait-period {gait_period_s}: must be positive")
    if log.is_file() and is_ros1_bag(log):
        bag = Ros1Reader(log)
        with tqdm(total=log.stat().st_size, unit="B", unit_scale=True, desc=f"replay {log.name}",
                  disable=not progress or None) as bag_bar:
            return _replay_run(bag, bag.entries(progress=bag_bar), rrd=rrd, spawn=spawn, connect=connect,
                               femur_mm=femur_mm, tibia_mm=tibia_mm, topic_map=dict(topic_map or {}),
                               gait_period_s=gait_period_s)
    reader = LogReader(log)
    bar = tqdm(total=log.stat().st_size, unit="B", unit_scale=True, desc=f"replay {log.name}",
               disable=not progress or None)
    entries = reader.entries(progress=bar)
    first = next(entries, None)  # metadata and the model attachment precede the first message
    try:
        if _is_evolve(reader, first):
            if topic_map:
                raise UserError("--topic-map is for run logs; an evolve log has its own two topics")
            return _replay_evolve([(reader, _chain(first, entries))], rrd=rrd, spawn=spawn, connect=connect)
        return _replay_run(reader, _chain(first, entries), rrd=rrd, spawn=spawn, connect=connect,
                           femur_mm=femur_mm, tibia_mm=tibia_mm, topic_map=dict(topic_map or {}),
                           gait_period_s=gait_period_s)
    finally:
        bar.close()


def _replay_run(reader: LogReader | Ros1Reader, entries: Iterable[LogEntry], *, rrd: Path | None, spawn: bool,
                connect: str | None, femur_mm: float | None, tibia_mm: float | None, topic_map: dict[str, str],
                gait_period_s: float = GAIT_PERIOD_S) -> ReplayResult:
    joints = load_meta().joints
    result = ReplayResult()
    model, result.model_source = _model_for(reader, femur_mm, tibia_mm)
    with atomic_path(rrd, follow_links=True) if rrd is not None else contextlib.nullcontext() as tmp:
        stream = open_stream(rrd=tmp, connect=connect, spawn=spawn, joints=joints, application_id="dyret_run")
        meta = reader.description() if isinstance(reader, Ros1Reader) else reader.metadata.get(RUN_METADATA)
        rlog = RerunLog(stream, RobotPoser(model, joints), joints, meta)
        dyret = isinstance(reader, Ros1Reader) and reader.is_dyret
        commands = isinstance(reader, Ros1Reader) and dm.POSE in reader.topics.values()
        dispatch = _Dispatch(rlog, joints, topic_map, ours=RUN_METADATA in reader.metadata, dyret=dyret,
                             state_setpoints=dyret and not commands, gait_period_s=gait_period_s)
        batch_end = None
        try:
            for entry in entries:
                if batch_end is None:
                    batch_end = entry.log_time + BATCH_NS
                elif entry.log_time >= batch_end:
                    rlog.flush()
                    rlog.drain()
                    batch_end = entry.log_time + BATCH_NS
                dispatch(entry.topic, entry.datatype, entry.log_time, entry.msg)
                result.counts[entry.topic] = result.counts.get(entry.topic, 0) + 1
                result.last_t_ns = entry.log_time
            result.topics = dispatch.topics
            for topic, (why, n) in reader.skipped.items():  # never decoded: not ROS 2, or bad bytes
                t = result.topics.setdefault(topic, TopicSummary("(not decoded)", reason=why))
                t.messages += n
                t.reason = t.reason or why
                result.counts[topic] = result.counts.get(topic, 0) + n
            missing = sorted(set(topic_map) - set(dispatch.topics))
            if missing:
                raise UserError(f"--topic-map: {', '.join(missing)} not in {reader.path} "
                                f"(its topics: {', '.join(dispatch.topics) or 'none'})")
            if not result.drawn:
                raise _nothing_drawn(reader.path, result, bag=isinstance(reader, Ros1Reader))
        finally:
            rlog.close()
    result.truncated = reader.truncated
    if isinstance(reader, Ros1Reader) and reader.is_dyret:
        result.missing = [t for t in dm.TOPICS if t not in reader.topics]
    return result


def _archive_grid(msg: SimpleNamespace) -> np.ndarray:
    shape = [int(d.size) for d in msg.layout.dim]
    return np.asarray(msg.data, dtype=np.float64).reshape(shape)


def _replay_evolve(segments: Sequence[tuple[LogReader, Iterable[LogEntry]]], *, rrd: Path | None, spawn: bool,
                   connect: str | None) -> ReplayResult:
    """evolve.mcap (and a resumed run's later segments) -> the archive heatmap per generation and the metric
    curves, the same calls as the live evolve `.rrd`."""
    from dyretkit.record.evolve_log import evolve_blueprint, log_archive, log_generation

    result = ReplayResult(kind="evolve", model_source="none (an evolve log)")
    with atomic_path(rrd, follow_links=True) if rrd is not None else contextlib.nullcontext() as tmp:
        rec = open_stream(rrd=tmp, connect=connect, spawn=spawn, joints=(), application_id="dyret_evolve",
                          bp=evolve_blueprint())
        try:
            for reader, entries in segments:
                for entry in entries:
                    s = result.topics.setdefault(entry.topic, TopicSummary(entry.datatype))
                    s.messages += 1
                    result.counts[entry.topic] = result.counts.get(entry.topic, 0) + 1
                    result.last_t_ns = entry.log_time
                    if entry.topic == "/evolve/generation":
                        try:
                            doc = json.loads(entry.msg.data)
                            log_generation(rec, doc["gen"], doc["evals"], doc.get("stage", ""),
                                           doc.get("metrics", {}))
                        except (ValueError, RecursionError, KeyError, TypeError, AttributeError):
                            s.reason = "not a generation record of ours (bad JSON or fields)"
                            continue
                        s.role = "archive metrics"
                    elif entry.topic == "/evolve/archive":
                        log_archive(rec, _archive_grid(entry.msg))
                        s.role = "archive heatmap"
                    else:
                        s.reason = "not an evolve topic"
                        continue
                    s.drawn += 1
                result.truncated = result.truncated or reader.truncated
            if not result.drawn:
                raise UserError(f"{segments[0][0].path}: an evolve log with no generation in it")
        finally:
            rec.flush()
            rec.disconnect()
    return result


def replay_evolve_dir(run_dir: Path, *, rrd: Path | None = None, spawn: bool = False,
                      connect: str | None = None) -> ReplayResult:
    """All evolve log segments of a run directory (evolve.mcap, evolve.1.mcap, ...) into one recording."""
    from dyretkit.record.evolve_log import EVOLVE_LOG

    paths, k = [], 0
    path = Path(run_dir) / EVOLVE_LOG
    while path.is_file():
        paths.append(path)
        k += 1
        path = Path(run_dir) / f"evolve.{k}.mcap"
    if not paths:
        raise UserError(f"{run_dir}: no {EVOLVE_LOG} in this directory")
    readers = [LogReader(p) for p in paths]
    return _replay_evolve([(r, r.entries()) for r in readers], rrd=rrd, spawn=spawn, connect=connect)


def _chain(first: LogEntry | None, rest: Iterable[LogEntry]) -> Iterator[LogEntry]:
    if first is not None:
        yield first
        yield from rest
