"""The recorder against a real simulated run: MCAP read back by the `mcap` reader and by `rosbags`, the .rrd
read back by `rerun.chunk.RrdReader`, replay of a simulator log and of a log without body pose."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rerun.chunk import RrdReader
from rrd_support import rrd_rows

from dyretkit.bus.base import JointState
from dyretkit.cli import main as dyret_main
from dyretkit.errors import UserError
from dyretkit.record import NullRecorder, Recorder, simrun
from dyretkit.record.replay import replay
from dyretkit.record.schemas import CLOCK_METADATA, LATCHED_TOPICS, MODEL_ATTACHMENT, RUN_METADATA, RUN_TOPICS
from dyretkit.robot import build_model, load_meta
from dyretkit.robot.physics import SimRobot

SECONDS = 2.0
TICKS = int(SECONDS / simrun.TICK_S)
PER_TICK = ["/command", "/achieved", "/joint_setpoints", "/joint_states", "/body/pose", "/body/twist",
            "/odom", "/loop_timing", "/can/frames"]
METADATA = {"library": "default", "library_version": "1", "library_hash": "abc", "model_hash": "m0",
            "command_line": "dyret run --log x", "toolkit_version": "0.1.0"}


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("run")
    model = SimRobot().model
    with Recorder(run_dir, metadata=METADATA, rrd=run_dir / "run.rrd", model=model) as rec:
        simrun.run(rec, SECONDS)
    return run_dir


def column(chunks, name: str, index: str = "time") -> tuple[np.ndarray, list]:
    """A component column over all non-static chunks of one entity, sorted by time."""
    ts, vs = [], []
    for ch in chunks:
        rb = ch.to_record_batch()
        if index not in rb.schema.names or name not in rb.schema.names:
            continue
        ts += [int(x) for x in rb.column(index).cast("int64").to_pylist()]
        vs += rb.column(name).to_pylist()
    order = np.argsort(ts, kind="stable")
    return np.asarray(ts)[order], [vs[i] for i in order]


def test_mcap_reader_reads_every_channel_with_expected_counts(sim_log):
    with open(sim_log / "run.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes, "a chunked file with a summary"
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert reader.get_header().profile == "ros2"
        types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        counts: Counter = Counter()
        joints = []
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            stamp = getattr(decoded, "header", None)
            if stamp is not None:  # one clock: header stamp == log time
                assert stamp.stamp.sec * 10**9 + stamp.stamp.nanosec == message.log_time
            if channel.topic == "/joint_states":
                joints.append((message.log_time, np.array(decoded.position), list(decoded.name)))
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        attachments = [a.name for a in reader.iter_attachments()]
    for topic in PER_TICK:
        assert counts[topic] == TICKS, topic
    assert counts["/primitive/switch"] == 2 and counts["/events"] == 1
    assert "/servo_status" not in counts  # SimRobot reports no temperature or fault bits
    assert types == {t: RUN_TOPICS[t] for t in types} and set(types) == set(counts)
    assert meta[RUN_METADATA] == METADATA
    assert attachments == [MODEL_ATTACHMENT]
    # content: the same simulation without a recorder ends at the same joint positions
    sim = simrun.run(NullRecorder(), SECONDS)
    offset = int(meta[CLOCK_METADATA]["offset_ns"])  # stamps are epoch: the simulated time plus one offset
    assert joints[-1][0] - offset == sim.robot.time_ns
    np.testing.assert_allclose(joints[-1][1], sim.robot.joint_state().position, rtol=0, atol=1e-12)
    assert joints[0][2] == list(load_meta().joints)


def test_rosbags_reads_the_log_with_standard_types(sim_log):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    from rosbags.typesys.msg import get_types_from_msg

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(sim_log / "run.mcap") as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {c.msgcount for t, c in conns.items() if t in PER_TICK} == {TICKS}
        can = conns["/can/frames"]
        store.register(get_types_from_msg(can.msgdef.data.split("=" * 80)[0], can.msgtype))
        seen: Counter = Counter()
        for conn, _t, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)  # standard types from the store, not from our file
            seen[conn.topic] += 1
            if conn.topic == "/body/pose":
                q = msg.pose.orientation
                assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) < 1e-9
                last_pose = msg.pose.position
            elif conn.topic == "/command":
                assert (msg.twist.linear.x, msg.twist.angular.z) == (0.2, 0.0)
            elif conn.topic == "/can/frames":
                assert msg.arbitration_id == 0x100 and len(msg.data) == 8 and not msg.is_rx
            elif conn.topic == "/primitive/switch":
                assert json.loads(msg.data)["to"].startswith("simple-")
    assert seen["/joint_states"] == TICKS
    sim = simrun.run(NullRecorder(), SECONDS)
    np.testing.assert_allclose([last_pose.x, last_pose.y, last_pose.z], sim.robot.body_state().position, atol=1e-12)


def test_rrd_holds_robot_plots_primitive_and_events(sim_log):
    rows, chunks = rrd_rows(sim_log / "run.rrd")
    model = SimRobot().model
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    for b in bodies:
        assert rows[f"/world/robot/{b}"] == TICKS, b
    geoms = [e for e in rows if e.startswith("/world/robot/") and e.count("/") == 4]
    assert len(geoms) == model.ngeom - 1  # every geom but the floor, which is under /world
    assert rows["/world/floor"] == 1
    for j in load_meta().joints:  # +1: the static SeriesLines style row
        assert rows[f"/joints/{j}/setpoint"] == TICKS + 1 and rows[f"/joints/{j}/measured"] == TICKS + 1
    for q in ("speed", "turn_rate"):
        assert rows[f"/{q}/commanded"] == TICKS + 1 and rows[f"/{q}/achieved"] == TICKS + 1
    assert rows["/loop/period_ms"] == TICKS
    _, states = column(chunks["/primitive"], "StateChange:state")
    assert states == [["simple-0"], ["simple-1"]]
    _, text = column(chunks["/events"], "TextLog:text")
    assert text[0][0].startswith("state:")
    # the base transform is the body pose of the run, on the time of the run (t0 = first message, sim t = 0)
    t, tr = column(chunks["/world/robot/base"], "Transform3D:translation")
    sim = simrun.run(NullRecorder(), SECONDS)
    assert t[-1] == sim.robot.time_ns
    np.testing.assert_allclose(tr[-1][0], sim.robot.body_state().position, atol=1e-6)
    assert len(RrdReader(sim_log / "run.rrd").blueprints()) == 1


def _world_capsule_ends(chunks, body: str, geom: str, k: int) -> np.ndarray:
    """Both cap centres of a capsule in the world, composed from the rrd's static geom and body transform."""
    from scipy.spatial.transform import Rotation

    static = next(c for c in chunks[f"/world/robot/{body}/{geom}"] if c.is_static).to_record_batch()
    start = np.array(static.column("Capsules3D:translations").to_pylist()[0][0])
    length = static.column("Capsules3D:lengths").to_pylist()[0][0]
    gq = Rotation.from_quat(static.column("Capsules3D:quaternions").to_pylist()[0][0])
    _, tr = column(chunks[f"/world/robot/{body}"], "Transform3D:translation")
    _, qu = column(chunks[f"/world/robot/{body}"], "Transform3D:quaternion")
    bq = Rotation.from_quat(qu[k][0])
    ends = [start, start + gq.apply([0.0, 0.0, length])]
    return np.array([np.asarray(tr[k][0]) + bq.apply(e) for e in ends])


def test_rrd_capsules_sit_where_mujoco_puts_them(sim_log):
    _, chunks = rrd_rows(sim_log / "run.rrd")
    sim = simrun.SimRun.start()
    k = 57
    for _ in range(k + 1):
        sim.step(NullRecorder())
    m, d = sim.robot.model, sim.robot.data
    mujoco.mj_kinematics(m, d)  # after mj_step, xpos still belongs to the state before the last step
    for body, geom in (("fl_femur", "fl_femur_link"), ("br_tibia", "br_tibia_link")):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, geom)
        axis = d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g][1]
        expected = np.array([d.geom_xpos[g] - axis, d.geom_xpos[g] + axis])
        np.testing.assert_allclose(_world_capsule_ends(chunks, body, geom, k), expected, atol=2e-5)


def test_replay_of_the_sim_log_matches_the_live_recording(sim_log, tmp_path):
    out = tmp_path / "replay.rrd"
    result = replay(sim_log / "run.mcap", rrd=out, progress=False)
    assert not result.truncated and result.model_source == "attachment"
    assert result.counts["/joint_states"] == TICKS
    live, _ = rrd_rows(sim_log / "run.rrd")
    replayed, _ = rrd_rows(out)
    assert replayed == live


def test_log_without_body_pose_shows_the_model_posed_from_measured_joints(tmp_path):
    """The real robot's log: joints only. The replay poses the model with the base at the rest height."""
    model = build_model()
    joints = load_meta().joints
    rng = np.random.default_rng(3)
    qs = load_meta().rest_pose + 0.3 * rng.standard_normal((20, 12))
    with Recorder(tmp_path, metadata={"source": "robot"}) as rec:  # no model, no rrd: like a robot-side log
        for i, q in enumerate(qs):
            t = 5_000_000_000 + i * 10_000_000
            rec.setpoints(t, q)
            rec.joint_state(t, JointState(t, q, np.zeros(12), np.zeros(12), temperature=np.full(12, 40.0),
                                          fault_bits=np.zeros(12, int)))
    out = tmp_path / "robot.rrd"
    result = replay(tmp_path / "run.mcap", rrd=out, progress=False)
    assert result.model_source.startswith("build_model") and result.counts["/servo_status"] == 20
    _, chunks = rrd_rows(out)
    t, base = column(chunks["/world/robot/base"], "Transform3D:translation")
    assert len(t) == 20 and t[0] == 0  # the time line starts at the log's first message
    np.testing.assert_allclose([b[0] for b in base], np.tile(model.key_qpos[0][:3], (20, 1)), atol=1e-6)
    d = mujoco.MjData(model)
    _, tib = column(chunks["/world/robot/fr_tibia"], "Transform3D:translation")
    for i in (0, 19):
        d.qpos[:] = model.key_qpos[0]
        d.qpos[7:19] = qs[i]
        mujoco.mj_kinematics(model, d)
        np.testing.assert_allclose(tib[i][0], d.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "fr_tibia")],
                                   atol=1e-6)
    assert joints[0] == "fl_j0"


def test_replay_rejects_what_is_not_a_log(tmp_path, capsys):
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log")
    with pytest.raises(UserError, match="not an MCAP file, nor a ROS 1 bag"):  # replay reads both
        replay(bad, rrd=tmp_path / "x.rrd", progress=False)
    assert dyret_main(["replay", str(tmp_path / "missing.mcap")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "log not found" in err[0]
    assert not (tmp_path / "x.rrd").exists()


def test_spawn_without_a_display_is_one_line_not_a_hang(sim_log, tmp_path, capsys, monkeypatch):
    """Headless (this machine, CI, ssh without X): the viewer would start, fail to open a window and
    leave replay blocked on its socket. --spawn refuses up front; --rrd is the way there."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert dyret_main(["replay", str(sim_log / "run.mcap"), "--spawn"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--spawn: no display" in err[0] and "--rrd" in err[0]


def test_cli_replay_writes_the_default_rrd_beside_the_log(sim_log, tmp_path, capsys):
    log = tmp_path / "copy.mcap"
    log.write_bytes((sim_log / "run.mcap").read_bytes())
    assert dyret_main(["replay", str(log)]) == 0
    assert (tmp_path / "copy.replay.rrd").is_file()
    assert "replayed" in capsys.readouterr().out
    rows, _ = rrd_rows(tmp_path / "copy.replay.rrd")
    assert rows["/world/robot/base"] == TICKS
    assert dyret_main(["replay", str(sim_log), "--rrd", str(tmp_path / "dir.rrd")]) == 0  # a run directory
    assert rrd_rows(tmp_path / "dir.rrd")[0] == rows


def test_null_recorder_offers_every_recorder_method():
    public = {n for n in dir(Recorder) if not n.startswith("_")}
    assert public <= set(dir(NullRecorder))
    rec = NullRecorder()
    assert rec.setpoints(0, np.zeros(12)) is None  # and does nothing: no file, no error


def test_rerun_reads_the_mcap_itself(sim_log):
    """Rerun's own MCAP importer (ros2msg decoder) understands the file: standard types decode per field."""
    from rerun.chunk import McapReader

    reader = McapReader(sim_log / "run.mcap")
    assert reader.info().profile == "ros2"
    rows: Counter = Counter()
    for ch in reader.stream().to_chunks():
        rows[str(ch.entity_path)] += ch.num_rows
    assert rows["/joint_states/position"] == TICKS and rows["/joint_setpoints/position"] == TICKS
    for topic in PER_TICK:
        assert rows[topic] >= TICKS, topic


def test_recorder_refuses_a_directory_for_rrd_and_ignores_calls_after_close(tmp_path):
    with pytest.raises(UserError, match="is a directory"):
        Recorder(tmp_path / "run", metadata={}, rrd=tmp_path)
    assert not (tmp_path / "run" / "run.mcap").exists()
    assert list(tmp_path.glob(".*")) == []  # no temp file left behind
    rec = Recorder(tmp_path / "run", metadata={}, rrd=tmp_path / "run.rrd")
    rec.setpoints(1, np.zeros(12))
    rec.close()
    rec.setpoints(2, np.zeros(12))  # a late call from a shutting-down loop: ignored, not an error
    rec.close()
    with open(tmp_path / "run" / "run.mcap", "rb") as fh:
        topics = [ch.topic for _, ch, _ in make_reader(fh).iter_messages()]
    assert topics == [*LATCHED_TOPICS, "/joint_setpoints"]  # the latched ones precede the first message
    assert (tmp_path / "run.rrd").stat().st_mode & 0o777 == 0o644


def test_a_second_run_into_the_same_directory_is_refused(sim_log):
    before = (sim_log / "run.mcap").stat().st_size
    with pytest.raises(UserError, match="already holds a run log"):
        Recorder(sim_log, metadata={})
    assert (sim_log / "run.mcap").stat().st_size == before


def test_frames_from_another_thread_interleave_safely(tmp_path):
    """A CAN receive thread and the control loop log at once: every message of both reads back."""
    import threading

    n = 2000
    with Recorder(tmp_path, metadata={}, flush_period_s=0.01) as rec:
        def rx() -> None:
            for i in range(n):
                rec.can_frame(i, 0x200 + i % 16, bytes([i % 256] * 8), is_rx=True)

        th = threading.Thread(target=rx)
        th.start()
        for i in range(n):
            rec.setpoints(i, np.full(12, i * 1e-4))
        th.join()
    counts: Counter = Counter()
    with open(tmp_path / "run.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        offset = int({m.name: m.metadata for m in reader.iter_metadata()}[CLOCK_METADATA]["offset_ns"])
        for _, channel, _, msg in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == "/can/frames":  # the frame sent at caller time i carries i's bytes
                i = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec - offset
                assert bytes(msg.data) == bytes([i % 256] * 8)
    assert counts == {"/can/frames": n, "/joint_setpoints": n, **dict.fromkeys(LATCHED_TOPICS, 1)}
