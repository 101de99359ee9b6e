"""A run log that viewers without dyretkit understand: `/robot_description` (URDF), `/tf_static`, `/tf` and
`/diagnostics`, read back by the `mcap` reader with mcap_ros2's decoder, by `rosbags`' own Humble types and by
Rerun's own MCAP loader (its URDF and TF decoders). The robot has extended legs, so a URDF of the default
model would fail the geometry checks."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter, defaultdict
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from dyretkit.bus.base import BusHealth
from dyretkit.gait import builtin_layout
from dyretkit.record import Recorder, simrun
from dyretkit.record.schemas import LATCHED_TOPICS
from dyretkit.robot import build_model, load_meta
from dyretkit.robot.physics import SimRobot
from dyretkit.robot.urdf import quat_to_rpy, robot_description

FEMUR_MM, TIBIA_MM = 20.0, 80.0
SECONDS = 2.5
TICKS = int(round(SECONDS / simrun.TICK_S))


def _sim() -> simrun.SimRun:
    return simrun.SimRun(SimRobot(femur_mm=FEMUR_MM, tibia_mm=TIBIA_MM), builtin_layout("simple").params(simrun.GENES))


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, simrun.SimRun]:
    run_dir = tmp_path_factory.mktemp("viewers")
    sim = _sim()
    with Recorder(run_dir, metadata={"bus": "loopback"}, model=sim.robot.model) as rec:
        for i in range(TICKS):
            sim.step(rec)
            if i == 150:  # the runtime hands the bus's health over every armed tick
                rec.bus_health(sim.robot.time_ns, BusHealth(ok=False, faults=["estop latched"],
                                                            counters={"tx_errors": 3}))
            if i == 160:
                rec.event(sim.robot.time_ns, "clamp", {"joints": [1]})
    return run_dir / "run.mcap", sim


def _messages(path: Path):
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        yield from ((ch.topic, m.log_time, msg, ch) for _, ch, m, msg in reader.iter_decoded_messages())


# -- a tiny independent forward kinematics over the URDF text, as a ROS tool would read it -------------------
def _rot_rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _rot_quat_xyzw(x, y, z, w) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _tf_matrix(t) -> np.ndarray:
    m = np.eye(4)
    r = t.transform.rotation
    m[:3, :3] = _rot_quat_xyzw(r.x, r.y, r.z, r.w)
    m[:3, 3] = [t.transform.translation.x, t.transform.translation.y, t.transform.translation.z]
    return m


def test_urdf_parses_with_the_robot_s_links_joints_limits_and_leg_lengths():
    model = build_model(FEMUR_MM, TIBIA_MM)
    root = ET.fromstring(robot_description(model).urdf)
    meta = load_meta()
    links = {link.get("name"): link for link in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    revolute = [n for n, j in joints.items() if j.get("type") == "revolute"]
    assert revolute == list(meta.joints)
    bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)}
    assert "base" in bodies and "base" not in links  # the chassis is REP 105's base_link in the URDF
    assert bodies - {"base"} <= set(links) and {"base_link", "imu", "fl_knee"} <= set(links)
    children = [j.find("child").get("link") for j in joints.values()]
    assert len(children) == len(set(children)) == len(links) - 1  # a tree: every link but the root has a parent
    assert set(links) - set(children) == {"base_link"}  # REP 105 (the MJCF body is `base`)
    for name in meta.joints:
        j = joints[name]
        lim = j.find("limit")
        assert float(lim.get("lower")) == pytest.approx(-1.57) and float(lim.get("upper")) == pytest.approx(1.57)
        assert float(lim.get("effort")) == meta.torque_limit[meta.joint_index(name)]
        assert j.find("parent").get("link") in links
    # the run's leg lengths: knee below hip by the extended femur, the foot sphere at the extended tibia
    knee = joints["fl_j2"].find("origin").get("xyz").split()
    assert float(knee[2]) == pytest.approx(-(0.177 + FEMUR_MM / 1000))
    foot = next(v for v in links["fl_tibia"].findall("visual") if v.get("name") == "fl_foot")
    assert float(foot.find("origin").get("xyz").split()[2]) == pytest.approx(-(0.225 + TIBIA_MM / 1000))
    assert foot.find("geometry/sphere") is not None
    assert links["fl_femur"].find("visual/geometry/cylinder") is not None  # capsule -> cylinder
    assert float(links["base_link"].find("inertial/mass").get("value")) == pytest.approx(0.68)


def test_rpy_round_trips_mujoco_quaternions():
    rng = np.random.default_rng(3)
    for q in rng.normal(size=(20, 4)):
        q /= np.linalg.norm(q)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, q)
        np.testing.assert_allclose(_rot_rpy(*quat_to_rpy(q)), mat.reshape(3, 3), atol=1e-12)


def test_latched_topics_come_first_with_the_urdf_and_static_frames(run):
    path, _ = run
    first = []
    for topic, t, msg, ch in _messages(path):
        first.append((topic, t, msg, ch))
        if len(first) == 3:
            break
    assert [f[0] for f in first[:2]] == list(LATCHED_TOPICS)
    assert first[0][1] == first[1][1] == first[2][1]  # stamped with the first message's time
    assert ET.fromstring(first[0][2].data).get("name") == "dyret"
    static = {t.child_frame_id: t.header.frame_id for t in first[1][2].transforms}
    assert static["imu"] == "base_link" and static["fl_knee"] == "fl_tibia"
    assert "durability: 1" in first[0][3].metadata["offered_qos_profiles"]  # transient local


def test_tf_chains_to_mujoco_s_foot_positions_and_moves(run):
    """Compose world -> base -> hip -> femur -> tibia from /tf alone and put the URDF's foot sphere at the
    end: it lands where MuJoCo put the foot in the same run, tick by tick, and it moves."""
    path, sim = run
    urdf = ET.fromstring(next(m.data for topic, _, m, _ in _messages(path) if topic == "/robot_description"))
    foot = next(v for v in urdf.iter("visual") if v.get("name") == "fl_foot").find("origin")
    foot_local = np.array([float(x) for x in foot.get("xyz").split()] + [1.0])
    latest: dict[str, tuple[str, np.ndarray]] = {}
    feet, per_tick = [], Counter()
    for topic, t, msg, _ in _messages(path):
        if topic != "/tf":
            continue
        for tr in msg.transforms:
            assert tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec == t
            latest[tr.child_frame_id] = (tr.header.frame_id, _tf_matrix(tr))
        per_tick[t] += len(msg.transforms)
        if len(msg.transforms) == 1:  # odom -> base comes after the joints of the same tick
            m, frame = np.eye(4), "fl_tibia"
            while frame != "odom":
                parent, local = latest[frame]
                m, frame = local @ m, parent
            feet.append((m @ foot_local)[:3])
    assert len(feet) == TICKS and set(per_tick.values()) == {13}  # 12 joints + the chassis each tick
    m, d = sim.robot.model, mujoco.MjData(sim.robot.model)
    d.qpos[:] = sim.robot.data.qpos  # the end state (mj_step's own geom_xpos is from before its last step)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_allclose(feet[-1], d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "fl_foot")],
                               atol=1e-9)
    feet = np.array(feet)
    assert np.ptp(feet[:, 0]) > 0.02 and np.ptp(feet[:, 2]) > 0.005  # the leg swings and lifts


def test_diagnostics_report_loop_bus_and_runtime_health(run):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path, _ = run
    store = get_typestore(Stores.ROS2_HUMBLE)
    arrays = []
    with Reader(path) as reader:
        for conn, _t, raw in reader.messages([c for c in reader.connections if c.topic == "/diagnostics"]):
            arrays.append(store.deserialize_cdr(raw, conn.msgtype))  # Humble's own definition, not ours
    assert len(arrays) == math.ceil(SECONDS)  # once a second, plus the last partial second at close
    by_name = defaultdict(list)
    for a in arrays:
        for s in a.status:
            by_name[s.name].append((s.level, s.message, {kv.key: kv.value for kv in s.values}))
    loop, bus, runtime = by_name["dyret/control_loop"], by_name["dyret/bus/loopback"], by_name["dyret/runtime"]
    assert sum(int(v["ticks"]) for _, _, v in loop) == TICKS
    assert all(level == 0 and v["overruns"] == "0" and float(v["period_mean_ms"]) == 10.0 for level, _, v in loop)
    assert bus[0][0] == 3 and bus[0][2]["can_tx_frames"] == loop[0][2]["ticks"]  # stale: no health report yet
    assert bus[1][0] == 2 and bus[1][1] == "estop latched" and bus[1][2]["tx_errors"] == "3"
    assert runtime[0][2]["state"] == "active" and runtime[0][0] == 0
    assert runtime[1][0] == 1 and "1 clamp" in runtime[1][1]


def test_rerun_s_own_mcap_loader_draws_the_robot_from_urdf_and_tf(run):
    """Rerun's decoders (urdf, ros2msg) alone: every URDF geometry hangs on a frame that /tf and /tf_static
    connect to `world`, and the joint links' transforms change over time."""
    from rerun.chunk import McapReader

    path, _ = run
    geometry_frames, edges, rotations = set(), {}, defaultdict(list)
    for ch in McapReader(path).stream().to_chunks():
        entity, rb = str(ch.entity_path), ch.to_record_batch()
        names = rb.schema.names
        if entity.startswith("/dyret/visual_geometries/") and "CoordinateFrame:frame" in names:
            geometry_frames.update(x for row in rb.column("CoordinateFrame:frame").to_pylist() for x in row)
        if entity in ("/tf", "/tf_static") and "Transform3D:child_frame" in names:
            for child, parent, quat in zip(rb.column("Transform3D:child_frame").to_pylist(),
                                           rb.column("Transform3D:parent_frame").to_pylist(),
                                           rb.column("Transform3D:quaternion").to_pylist(), strict=True):
                edges[child[0]] = parent[0]
                rotations[child[0]].append(quat[0])
    model = build_model(FEMUR_MM, TIBIA_MM)
    bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)}
    assert bodies - {"base"} | {"base_link"} <= geometry_frames  # the MJCF's `base` is REP 105's base_link
    for frame in geometry_frames:
        seen = 0
        while frame != "odom":
            frame = edges[frame]
            seen += 1
            assert seen < 10, "a cycle in the frames"
    for joint in robot_description(model).joints:
        q = np.array(rotations[joint.child])
        assert len(q) == TICKS and np.ptp(q, axis=0).max() > 0.05, joint.child


def test_a_runtime_run_reports_the_bus_counters_and_its_state(tmp_path):
    """Through `dyret run --log`: the runtime hands the bus's health to the recorder while armed."""
    from dyretkit.cli import main as dyret_main

    assert dyret_main(["run", "--speed", "0.1", "--duration", "2", "--log-dir", str(tmp_path), "--quiet"]) == 0
    last: dict[str, tuple] = {}
    for topic, _, msg, _ in _messages(tmp_path / "run.mcap"):
        if topic == "/diagnostics":
            for s in msg.status:
                last[s.name] = (s.level, {kv.key: kv.value for kv in s.values})
    level, bus = last["dyret/bus/loopback"]
    assert level == 0 and int(bus["sends"]) > 100 and "can_tx_frames" not in bus
    assert last["dyret/runtime"][1]["state"] in {"standing", "stopping", "walking"}


def test_a_body_without_a_joint_is_a_fixed_link_and_a_ball_joint_is_refused():
    from dyretkit.errors import UserError

    spec = mujoco.MjSpec.from_file(str(load_meta().mjcf))
    camera = spec.body("base").add_body(name="camera", pos=[0.2, 0.0, 0.05])
    camera.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.02, 0.01], mass=0.05)
    d = robot_description(spec.compile())
    assert [(f.parent, f.child) for f in d.fixed if f.child == "camera"] == [("base_link", "camera")]
    joint = next(j for j in ET.fromstring(d.urdf).findall("joint") if j.find("child").get("link") == "camera")
    assert joint.get("type") == "fixed" and joint.find("origin").get("xyz") == "0.2 0 0.05"
    camera.add_joint(type=mujoco.mjtJoint.mjJNT_BALL, range=[0.0, 1.0])
    with pytest.raises(UserError, match="body 'camera' needs at most one hinge"):
        robot_description(spec.compile())
