"""ROS conventions in a run log (issue 26, docs/reference/logs.md): epoch stamps, REP 105 frames, a frame on
every stamped message, read back by readers that are not dyretkit (the `mcap` reader and rosbags' own type
store); run directories a user can reuse; a log written with the old conventions still replays."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from dyretkit.cli import main

STORE = get_typestore(Stores.ROS2_HUMBLE)
ROS_TYPES = {"geometry_msgs/msg/TwistStamped", "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped",
             "tf2_msgs/msg/TFMessage", "diagnostic_msgs/msg/DiagnosticArray", "std_msgs/msg/String",
             "nav_msgs/msg/Odometry", "sensor_msgs/msg/Imu"}


def _messages(path: Path):
    """(topic, schema name, log time, message decoded by rosbags' Humble types) for every standard message."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            if schema is not None and schema.name in ROS_TYPES:
                yield channel.topic, schema.name, message.log_time, STORE.deserialize_cdr(message.data, schema.name)


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as fh:
        return {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}


def _one_run(root: Path) -> Path:
    runs = sorted(root.iterdir())
    assert len(runs) == 1 and runs[0].name.startswith("run-")
    return runs[0] / "run.mcap"


def test_a_run_log_has_epoch_stamps_base_link_and_a_frame_on_every_stamped_message(tmp_path):
    before = time.time()
    assert main(["run", "--speed", "0.1", "--duration", "2", "--log", str(tmp_path), "--quiet"]) == 0
    log = _one_run(tmp_path)
    stamps, frames, tf_children, stamped = [], set(), set(), 0
    for topic, _schema, log_time, msg in _messages(log):
        header = getattr(msg, "header", None)
        if header is not None:
            stamped += 1
            assert header.frame_id, f"{topic}: an empty frame_id"
            frames.add((topic, header.frame_id))
            stamps.append(header.stamp.sec + header.stamp.nanosec * 1e-9)
            assert header.stamp.sec * 10**9 + header.stamp.nanosec == log_time  # one clock
        if topic == "/tf":
            for tr in msg.transforms:
                assert tr.header.frame_id and tr.child_frame_id
                tf_children.add(tr.child_frame_id)
                stamps.append(tr.header.stamp.sec + tr.header.stamp.nanosec * 1e-9)
    assert stamped > 1000
    assert before - 60 < min(stamps) and max(stamps) < time.time() + 60  # wall-clock epoch, not since boot
    assert "base_link" in tf_children and "base" not in tf_children
    assert {("/joint_states", "base_link"), ("/achieved", "base_link"), ("/command", "base_link"),
            ("/odom", "odom"), ("/ground_truth/odom", "world"), ("/imu", "base_link")} <= frames
    clock = _metadata(log)["dyret_clock"]
    assert clock["stamps"] == "epoch" and int(clock["offset_ns"]) > 1_600_000_000 * 10**9


def test_lockstep_runs_compute_the_same_whatever_their_stamps(tmp_path):
    """Same command twice: every message's content and its time on the run's own clock (stamp − offset)
    are bit-identical; only the offset differs."""
    logs = []
    for name in ("a", "b"):
        assert main(["run", "--speed", "0.1", "--duration", "1.5", "--log-dir", str(tmp_path / name), "--quiet"]) == 0
        logs.append(tmp_path / name / "run.mcap")
    seen = []
    for log in logs:
        offset = int(_metadata(log)["dyret_clock"]["offset_ns"])
        rows = [(topic, t - offset, np.asarray(msg.position).tobytes())
                for topic, _s, t, msg in _messages(log) if topic in ("/joint_states", "/joint_setpoints")]
        seen.append(rows)
    assert len(seen[0]) > 200 and seen[0] == seen[1]


def test_dyret_run_twice_with_one_log_root_gives_two_runs_and_no_locks(tmp_path):
    for _ in range(2):
        assert main(["run", "--speed", "0.05", "--duration", "1", "--log", str(tmp_path / "D"), "--quiet"]) == 0
    runs = sorted((tmp_path / "D").iterdir())
    assert len(runs) == 2 and all((r / "run.mcap").is_file() for r in runs)
    assert not list((tmp_path / "D").rglob(".lock"))  # released and removed on a clean end
    assert _metadata(runs[1] / "run.mcap")["dyret_run"]["run_id"] == runs[1].name


def test_replay_of_a_log_root_plays_its_newest_run(tmp_path, capsys):
    for _ in range(2):
        assert main(["run", "--speed", "0.05", "--duration", "1", "--log", str(tmp_path), "--quiet"]) == 0
    newest = sorted(tmp_path.iterdir())[-1]
    capsys.readouterr()
    assert main(["replay", str(tmp_path)]) == 0
    assert (newest / "run.replay.rrd").is_file()
    assert f"the newest run under {tmp_path}: {newest.name}" in capsys.readouterr().err


def test_log_dir_takes_the_directory_as_given_and_refuses_a_second_run(tmp_path, capsys):
    d = tmp_path / "exact"
    assert main(["run", "--speed", "0.05", "--duration", "1", "--log-dir", str(d), "--quiet"]) == 0
    assert (d / "run.mcap").is_file() and not (d / ".lock").exists()
    assert main(["run", "--speed", "0.05", "--duration", "1", "--log-dir", str(d), "--quiet"]) == 2
    assert "already holds a run log" in capsys.readouterr().err


def test_a_serve_that_cannot_bind_its_port_writes_nothing(tmp_path):
    """The port is taken: the start fails in one line, exit 2, and the log root holds no run, no lock."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "dyretkit.cli", "serve", "--no-zenoh", "--foxglove-port", str(port),
                            "--log", str(tmp_path / "root")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("dyret: error:") and len(r.stderr.strip().splitlines()) == 1
    root = tmp_path / "root"
    assert not root.exists() or not any(root.rglob("*")), sorted(root.rglob("*"))


def _old_style_log(path: Path) -> None:
    """A run log as dyretkit wrote it before issue 26: stamps from the monotonic clock (seconds since
    boot), the chassis frame `base`, JointState and the achieved twist with an empty frame_id."""
    from mcap_ros2.writer import Writer

    from dyretkit.record.schemas import MSGDEFS
    from dyretkit.robot import load_meta

    meta = load_meta()
    with open(path, "wb") as fh:
        w = Writer(fh)
        schemas = {t: w.register_msgdef(t, MSGDEFS[t]) for t in
                   ("sensor_msgs/msg/JointState", "geometry_msgs/msg/TwistStamped", "tf2_msgs/msg/TFMessage")}
        w.add_metadata("dyret_run", {"toolkit_version": "0.1.0", "bus": "loopback"})
        t0 = 12_345 * 10**9  # since boot
        for i in range(300):
            t = t0 + i * 10**7
            header = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": ""}
            q = (meta.rest_pose + 0.1 * np.sin(i / 20 + np.arange(12))).tolist()
            w.write_message("/joint_states", schemas["sensor_msgs/msg/JointState"],
                            {"header": header, "name": list(meta.joints), "position": q, "velocity": [0.0] * 12,
                             "effort": [0.0] * 12}, log_time=t, publish_time=t)
            w.write_message("/achieved", schemas["geometry_msgs/msg/TwistStamped"],
                            {"header": header, "twist": {"linear": {"x": 0.05, "y": 0.0, "z": 0.0},
                                                         "angular": {"x": 0.0, "y": 0.0, "z": 0.1}}},
                            log_time=t, publish_time=t)
            tf = {"header": {**header, "frame_id": "world"}, "child_frame_id": "base",
                  "transform": {"translation": {"x": 0.001 * i, "y": 0.0, "z": 0.4},
                                "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}
            w.write_message("/tf", schemas["tf2_msgs/msg/TFMessage"], {"transforms": [tf]}, log_time=t,
                            publish_time=t)
        w.finish()


def test_a_log_with_the_old_conventions_still_replays(tmp_path, capsys):
    log = tmp_path / "old.mcap"
    _old_style_log(log)
    assert main(["replay", str(log), "--rrd", str(tmp_path / "old.rrd")]) == 0
    out = capsys.readouterr().out
    assert "/joint_states 300 (joint_states)" in out and "/achieved 300 (achieved)" in out
    assert (tmp_path / "old.rrd").stat().st_size > 0


@pytest.mark.parametrize("argv", [["--log", "ROOT", "--log-dir", "DIR"]])
def test_log_and_log_dir_exclude_each_other(argv, capsys):
    assert main(["run", "--speed", "0", "--quiet", *argv]) == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_epoch_stamps_keep_the_callers_intervals_and_fix_one_offset_at_the_first_stamp():
    from dyretkit.clock import EpochStamps

    seen = []
    stamps = EpochStamps()
    stamps.on_first = lambda offset, first: seen.append((offset, first))
    before = time.time_ns()
    a = stamps(0)  # a lockstep simulator's clock starts at zero
    b = stamps(10_000_000)
    assert before <= a <= time.time_ns() and b - a == 10_000_000
    assert seen == [(stamps.offset_ns, 0)]  # told once
    stamps(20_000_000)
    assert len(seen) == 1
