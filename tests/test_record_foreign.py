"""`dyret replay` of logs dyretkit did not write (a ROS 2 bag written by `rosbags`, with foreign topic names)
and of evolve logs: what is drawn, what is skipped and why, and a log with nothing to draw."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rrd_support import rrd_rows

from dyretkit.cli import main as dyret_main
from dyretkit.errors import UserError
from dyretkit.record import EvolveLogger
from dyretkit.record.evolve_log import heatmap_rgba
from dyretkit.record.replay import parse_topic_map, replay
from dyretkit.robot import load_meta

STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
N_JOINTS = 500  # 5 s at 100 Hz
T0 = 1_700_000_000 * 10**9  # a wall-clock start, as a robot's bag has
JOINTS = load_meta().joints


def _stamp(t: int):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
                                    frame_id="")


def _vec(x=0.0, y=0.0, z=0.0):
    return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _twist(vx: float, wz: float):
    return T["geometry_msgs/msg/Twist"](linear=_vec(vx), angular=_vec(z=wz))


def joint_angles(i: int) -> np.ndarray:
    return load_meta().rest_pose + 0.2 * np.sin(2 * np.pi * i / 100 + np.arange(12))


def write_bag(path: Path, *, drawable: bool = True) -> Path:
    """A ROS 2 bag (MCAP storage) as another stack would write it: foreign topic names, this robot's joints
    in a different order, a second robot's JointState, odometry, TF, IMU and an undrawable topic."""
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.open()

    def conn(topic, msgtype):
        return w.add_connection(topic, msgtype, typestore=STORE)

    chatter = conn("/chatter", "std_msgs/msg/String")
    if drawable:
        js = conn("/dyret/joint_states", "sensor_msgs/msg/JointState")
        other = conn("/arm/joint_states", "sensor_msgs/msg/JointState")
        cmd = conn("/cmd_vel", "geometry_msgs/msg/Twist")
        tf = conn("/tf", "tf2_msgs/msg/TFMessage")
        odom = conn("/odom", "nav_msgs/msg/Odometry")
        imu = conn("/imu/data", "sensor_msgs/msg/Imu")
        cmd_stamped = conn("/teleop/cmd_vel", "geometry_msgs/msg/TwistStamped")
    order = np.random.default_rng(1).permutation(12)
    empty = np.array([], dtype=np.float64)
    for i in range(N_JOINTS):
        t = T0 + i * 10_000_000
        if i % 10 == 0:
            w.write(chatter, t, STORE.serialize_cdr(T["std_msgs/msg/String"](data=f"hello {i}"), "std_msgs/msg/String"))
        if not drawable:
            continue
        q = joint_angles(i)
        msg = T["sensor_msgs/msg/JointState"](header=_stamp(t), name=[JOINTS[k] for k in order], position=q[order],
                                              velocity=empty, effort=empty)
        w.write(js, t, STORE.serialize_cdr(msg, msg.__msgtype__))
        if i % 5 == 0:
            arm = T["sensor_msgs/msg/JointState"](header=_stamp(t), name=["shoulder", "elbow"],
                                                  position=np.array([0.1, 0.2]), velocity=empty, effort=empty)
            w.write(other, t, STORE.serialize_cdr(arm, arm.__msgtype__))
        if i % 10 == 0:
            w.write(cmd, t, STORE.serialize_cdr(_twist(0.1, 0.05), "geometry_msgs/msg/Twist"))
            stamped = T["geometry_msgs/msg/TwistStamped"](header=_stamp(t), twist=_twist(0.3, 0.0))
            w.write(cmd_stamped, t, STORE.serialize_cdr(stamped, stamped.__msgtype__))
            x = 0.001 * i
            pose = T["geometry_msgs/msg/Transform"](
                translation=_vec(x, 0.0, 0.3), rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            tr = T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](stamp=_stamp(t).stamp, frame_id="odom"), child_frame_id="base_link",
                transform=pose)
            w.write(tf, t, STORE.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=[tr]), "tf2_msgs/msg/TFMessage"))
            p = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.3),
                                            orientation=pose.rotation)
            od = T["nav_msgs/msg/Odometry"](
                header=_stamp(t), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=_twist(0.1, 0.0), covariance=np.zeros(36)))
            w.write(odom, t, STORE.serialize_cdr(od, od.__msgtype__))
        if i % 2 == 0:
            m = T["sensor_msgs/msg/Imu"](
                header=_stamp(t), orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9), angular_velocity=_vec(0.0, 0.0, 0.01 * i),
                angular_velocity_covariance=np.zeros(9), linear_acceleration=_vec(0.0, 0.0, 9.81),
                linear_acceleration_covariance=np.zeros(9))
            w.write(imu, t, STORE.serialize_cdr(m, m.__msgtype__))
    w.close()
    return path / f"{path.name}.mcap"


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return write_bag(tmp_path_factory.mktemp("foreign") / "bag")


def scalars(chunks) -> np.ndarray:
    values = []
    for ch in chunks:
        rb = ch.to_record_batch()
        if "Scalars:scalars" in rb.schema.names and "time" in rb.schema.names:
            values += [v[0] for v in rb.column("Scalars:scalars").to_pylist()]
    return np.array(values)


def test_a_foreign_bag_is_drawn_by_message_type(bag, tmp_path, capsys):
    out = tmp_path / "foreign.rrd"
    assert dyret_main(["replay", str(bag), "--rrd", str(out)]) == 0
    text = capsys.readouterr().out
    drawn = next(line for line in text.splitlines() if "drawn:" in line)
    skipped = next(line for line in text.splitlines() if "skipped:" in line)
    assert "/dyret/joint_states 500 (joint_states)" in drawn and "/cmd_vel 50 (command)" in drawn
    assert "/tf 50 (body_pose)" in drawn and "/imu/data 250 (imu)" in drawn
    assert "/chatter 50 (no role for std_msgs/msg/String" in skipped
    assert "/arm/joint_states 100 (joint names are not this robot's)" in skipped
    # /odom would draw the body pose and the achieved speed too: /tf came first for the pose
    assert "/odom 50 (body_pose is drawn from /tf" in skipped
    assert "/teleop/cmd_vel 50 (command is drawn from /cmd_vel" in skipped
    rows, chunks = rrd_rows(out)
    assert rows["/world/robot/fl_tibia"] == N_JOINTS  # the 3D robot moves with the foreign joint states
    for k, j in enumerate(JOINTS):  # in this robot's order, whatever the bag's order was
        np.testing.assert_allclose(scalars(chunks[f"/joints/{j}/measured"]),
                                   [joint_angles(i)[k] for i in range(N_JOINTS)], atol=1e-12)
    np.testing.assert_allclose(scalars(chunks["/speed/commanded"]), 0.1)
    assert rows["/imu/angular_velocity/z"] == 250 and rows["/imu/linear_acceleration/z"] == 250
    base_x = []
    for ch in chunks["/world/robot/base"]:
        rb = ch.to_record_batch()
        if "Transform3D:translation" in rb.schema.names:
            base_x += [v[0][0] for v in rb.column("Transform3D:translation").to_pylist()]
    assert base_x[0] == pytest.approx(0.0, abs=1e-6) and base_x[-1] == pytest.approx(0.49, abs=1e-6)


def test_topic_map_redirects_and_skips(bag, tmp_path):
    tm = parse_topic_map(["/odom=odometry", "/tf=skip", "/teleop/cmd_vel=command", "/cmd_vel=skip"])
    result = replay(bag, rrd=tmp_path / "mapped.rrd", progress=False, topic_map=tm)
    topics = result.topics
    assert topics["/odom"].drawn == 50 and topics["/odom"].role == "odometry"
    assert topics["/tf"].drawn == 0 and topics["/tf"].reason == "--topic-map skip"
    assert topics["/teleop/cmd_vel"].drawn == 50 and topics["/cmd_vel"].drawn == 0
    rows, chunks = rrd_rows(tmp_path / "mapped.rrd")
    np.testing.assert_allclose(scalars(chunks["/speed/commanded"]), np.full(50, 0.3))
    np.testing.assert_allclose(scalars(chunks["/speed/achieved"]), np.full(50, 0.1))
    assert rows["/world/robot/base"] == N_JOINTS  # posed with the odometry's base pose


@pytest.mark.parametrize("item, message", [
    ("/chatter=command", "--topic-map /chatter=command: /chatter holds std_msgs/msg/String; command takes"),
    ("/nowhere=imu", "--topic-map: /nowhere not in"),
])
def test_topic_map_errors_are_one_line(bag, tmp_path, capsys, item, message):
    assert dyret_main(["replay", str(bag), "--rrd", str(tmp_path / "x.rrd"), "--topic-map", item]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.rrd").exists()


def test_bad_topic_map_syntax_and_roles():
    with pytest.raises(UserError, match="expected TOPIC=ROLE"):
        parse_topic_map(["/x"])
    with pytest.raises(UserError, match="unknown role 'legs'.*joint_states"):
        parse_topic_map(["/x=legs"])


def test_a_log_with_nothing_drawable_fails_with_the_reason(tmp_path, capsys):
    bag = write_bag(tmp_path / "chatter", drawable=False)
    assert dyret_main(["replay", str(bag), "--rrd", str(tmp_path / "c.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nothing to draw" in err
    assert "/chatter: 50 x std_msgs/msg/String (no role for std_msgs/msg/String" in err
    assert not (tmp_path / "c.rrd").exists()


def test_an_evolve_log_replays_as_archive_heatmaps_and_metric_curves(tmp_path, capsys):
    rng = np.random.default_rng(0)
    grids = []
    for resume in range(2):  # a run resumed once: evolve.mcap and evolve.1.mcap
        with EvolveLogger(tmp_path, rrd=tmp_path / f"live{resume}.rrd", metadata={"config": "quick"}) as log:
            for gen in range(3 * resume, 3 * resume + 3):
                g = np.where(rng.random((5, 7)) < 0.5, rng.random((5, 7)), np.nan)
                grids.append(g)
                log.generation(gen, evals=(gen + 1) * 40, stage="simple",
                               metrics={"coverage": float(np.mean(~np.isnan(g)))}, fitness_grid=g,
                               extent=(-0.5, 0.5, 0.0, 0.3))
    assert dyret_main(["replay", str(tmp_path / "evolve.mcap"), "--rrd", str(tmp_path / "one.rrd")]) == 0
    assert "evolve log" in capsys.readouterr().out
    assert rrd_rows(tmp_path / "one.rrd")[0]["/archive/heatmap"] == 3
    assert dyret_main(["replay", str(tmp_path)]) == 0  # the directory: every segment, in order
    out = capsys.readouterr().out
    assert "replayed 12 messages" in out and "/evolve/archive 6 (archive heatmap)" in out
    rows, chunks = rrd_rows(tmp_path / "evolve.replay.rrd")
    assert rows["/archive/heatmap"] == 6 and rows["/metrics/coverage"] == 6 and rows["/world/robot/base"] == 0
    images = []
    for ch in chunks["/archive/heatmap"]:
        rb = ch.to_record_batch()
        if "Image:buffer" in rb.schema.names:
            images += [np.array(b[0], dtype=np.uint8) for b in rb.column("Image:buffer").to_pylist()]
    assert len(images) == 6
    for img, g in zip(images, grids, strict=True):
        np.testing.assert_array_equal(img, heatmap_rgba(g.astype(np.float32)).ravel())


def test_undecodable_and_non_ros_messages_are_skipped_not_fatal(tmp_path):
    """A foreign writer's bad bytes and a JSON channel: counted and skipped with the reason, the rest drawn."""
    from mcap.writer import Writer as McapWriter

    from dyretkit.record.cdr import JointStateEncoder
    from dyretkit.record.schemas import MSGDEFS

    path = tmp_path / "mixed.mcap"
    with open(path, "wb") as fh:
        w = McapWriter(fh)
        w.start(profile="ros2")
        schema = w.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                                   MSGDEFS["sensor_msgs/msg/JointState"].encode())
        js = w.register_channel("/robot/joints", "cdr", schema)
        js_schema = w.register_schema("status", "jsonschema", b"{}")
        status = w.register_channel("/status", "json", js_schema)
        enc = JointStateEncoder(JOINTS)
        for i in range(100):
            t = T0 + i * 10_000_000
            data = enc(t, joint_angles(i)) if i % 10 else b"\x00\x01\x00\x00\xff\xff\xff\x7f"
            w.add_message(js, log_time=t, data=data, publish_time=t)
            w.add_message(status, log_time=t, data=b'{"ok": true}', publish_time=t)
        w.finish()
    result = replay(path, rrd=tmp_path / "mixed.rrd", progress=False)
    assert result.topics["/robot/joints"].drawn == 90 and result.topics["/robot/joints"].messages == 100
    assert "do not decode" in result.topics["/robot/joints"].reason
    assert result.topics["/status"].drawn == 0 and "json encoding" in result.topics["/status"].reason
    assert result.counts == {"/robot/joints": 100, "/status": 100}
