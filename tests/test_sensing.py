"""Where the runtime's sensors come from (bus/sensing.py, remote/sensors.py, docs/sensing.md): the IMU chosen
by --imu, garbage from an external stream counted and logged (never raised), /imu logged for every sample
the runtime was handed, and the simulator's truth logged as /ground_truth/odom beside it, never in the
runtime's feedback. The MCAPs are read back by mcap_ros2's decoder; the external IMU comes from a zenoh
publisher in another process (127.0.0.1 only)."""

from __future__ import annotations

import json
import select
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from dyretkit.bus.base import ImuSample, JointCommand, PoseSample
from dyretkit.bus.loopback import LoopbackBus
from dyretkit.bus.sensing import ImuChoice, LatestSamples, SensedBus, parse_imu
from dyretkit.cli import main
from dyretkit.cliargs import truth_tap
from dyretkit.errors import UserError
from dyretkit.remote.messages import BadMessage
from dyretkit.remote.sensors import decode_imu, decode_pose

TS = get_typestore(Stores.ROS2_HUMBLE)  # an independent CDR encoder for what a ROS 2 driver publishes


def _imu_cdr(stamp_ns: int, q_xyzw=(0.0, 0.0, 0.0, 1.0), gyro=(0.1, 0.2, 0.3), acc=(0.0, 0.0, 9.81),
             frame: str = "imu_link") -> bytes:
    t = TS.types
    msg = t["sensor_msgs/msg/Imu"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                                               nanosec=stamp_ns % 10**9),
                                        frame_id=frame),
        orientation=t["geometry_msgs/msg/Quaternion"](x=q_xyzw[0], y=q_xyzw[1], z=q_xyzw[2], w=q_xyzw[3]),
        orientation_covariance=np.zeros(9), angular_velocity=t["geometry_msgs/msg/Vector3"](*gyro),
        angular_velocity_covariance=np.zeros(9), linear_acceleration=t["geometry_msgs/msg/Vector3"](*acc),
        linear_acceleration_covariance=np.zeros(9))
    return bytes(TS.serialize_cdr(msg, "sensor_msgs/msg/Imu"))


def _pose_cdr(stamp_ns: int, p=(1.0, 2.0, 0.45), q_xyzw=(0.0, 0.0, 0.0, 1.0)) -> bytes:
    t = TS.types
    msg = t["geometry_msgs/msg/PoseStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9,
                                                                               nanosec=stamp_ns % 10**9),
                                        frame_id="mocap"),
        pose=t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](*p),
                                         orientation=t["geometry_msgs/msg/Quaternion"](*q_xyzw)))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def _read(path: Path, *topics: str) -> dict[str, list]:
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _s, ch, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=list(topics)):
            out[ch.topic].append((msg.log_time, dec))
    return out


# -- the decoders -----------------------------------------------------------------------------------------
def test_a_ros2_imu_and_pose_decode_to_samples():
    stamp, s = decode_imu(_imu_cdr(1_700_000_000_123_456_789, (0.1, 0.2, 0.3, 0.9), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0)))
    assert stamp == 1_700_000_000_123_456_789
    assert np.array_equal(s.orientation, [0.9, 0.1, 0.2, 0.3])  # w x y z here
    assert np.array_equal(s.angular_velocity, [1, 2, 3]) and np.array_equal(s.linear_acceleration, [4, 5, 6])
    stamp, p = decode_pose(_pose_cdr(42, (1.0, 2.0, 3.0), (0.0, 0.0, 0.6, 0.8)))
    assert stamp == 42 and np.array_equal(p.position, [1, 2, 3]) and np.array_equal(p.orientation, [0.8, 0, 0, 0.6])


@pytest.mark.parametrize("mangle", [
    lambda b: b[:-1], lambda b: b + b"\0", lambda b: b"\x07\x07" + b[2:], lambda b: b[:10],
    lambda b: b[:12] + b"\xff\xff\x00\x00" + b[16:], lambda b: b"\0\x01\0\0" + b"\xab" * 5000,
])
def test_anything_that_is_not_exactly_an_imu_message_is_refused(mangle):
    with pytest.raises(BadMessage):
        decode_imu(mangle(_imu_cdr(1)))


def test_a_pose_is_not_an_imu():
    with pytest.raises(BadMessage, match="expected"):
        decode_imu(_pose_cdr(1))


# -- the checks on what an external source sends -------------------------------------------------------------
def _sample(q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.1)) -> ImuSample:
    return ImuSample(0, np.array(q), np.array(w), np.array([0.0, 0.0, 9.81]))


def test_garbage_is_counted_and_queued_for_the_log_and_the_last_good_sample_stands():
    clock = iter(range(1000, 10**6, 1000))
    s = LatestSamples(clock=lambda: next(clock))
    s.imu(_sample(), 10)
    good = s.latest_imu
    s.imu(_sample(w=(np.nan, 0.0, 0.0)), 20)
    s.imu(_sample(q=(0.9, 0.0, 0.0, 0.0)), 30)
    s.imu(_sample(), 5)  # its stamp goes backwards
    s.reject("imu", "malformed", "not CDR")
    s.mocap(PoseSample(0, np.array([np.inf, 0, 0]), np.array([1.0, 0, 0, 0])), 1)
    imu, mocap, counters, events = s.take()
    assert imu is good and imu is not None and imu.t_ns == 1000 and mocap is None
    assert counters == {"imu_samples": 1, "imu_non_finite": 1, "imu_non_unit_quaternion": 1,
                        "imu_stamp_backwards": 1, "imu_malformed": 1, "mocap_non_finite": 1}
    assert [e[2]["reason"] for e in events] == ["non_finite", "non_unit_quaternion", "stamp_backwards",
                                               "malformed", "non_finite"]
    assert s.take()[3] == []  # each event is handed over once
    s.imu(_sample(q=(0.0, 0.6, 0.0, 0.8)), 40)
    assert s.latest_imu is not good and s.latest_imu.t_ns > 1000


@pytest.mark.parametrize("text, bus, want", [
    (None, "loopback", ImuChoice("bus")), ("none", "can", ImuChoice("none")), ("can", "can", ImuChoice("can")),
    ("zenoh", "loopback", ImuChoice("zenoh", "dyret/sensor/imu")),
    ("zenoh:lab/xsens/imu", "can", ImuChoice("zenoh", "lab/xsens/imu")),
])
def test_imu_choices(text, bus, want):
    assert parse_imu(text, bus) == want


@pytest.mark.parametrize("text", ["can", "zenoh:**", "zenoh:a/*/b", "serial", "none:x"])
def test_imu_choices_that_cannot_be_given_are_refused(text):
    with pytest.raises(UserError, match="--imu"):
        parse_imu(text, "loopback")


# -- the bus decorator ------------------------------------------------------------------------------------
class Kept:
    """A recorder that keeps what it is handed (the decorator only calls it)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __getattr__(self, name: str):
        return lambda *args: self.calls.append((name, *args))


def _cycle(bus: SensedBus, ticks: int):
    out = []
    with bus:
        rest = bus.inner.robot.joint_state().position  # type: ignore[attr-defined]
        for k in range(ticks):
            out.append(bus.cycle(JointCommand(k * 10_000_000, rest)))
    return out


def test_imu_none_hands_the_runtime_no_imu_and_says_so_in_the_log():
    inner = LoopbackBus()
    bus = SensedBus(inner, ImuChoice("none"), truth=truth_tap(inner))
    rec = Kept()
    bus.record_to(rec)
    fbs = _cycle(bus, 5)
    assert all(fb.imu is None for fb in fbs) and all(fb.joints is not None for fb in fbs)
    assert ("event", 0, "sensors", {"imu": "none", "mocap": False}) in rec.calls
    assert not [c for c in rec.calls if c[0] == "imu"]
    assert len([c for c in rec.calls if c[0] == "ground_truth"]) == 4  # each tick's, logged at the next


def test_an_external_imu_replaces_the_bus_s_and_its_garbage_reaches_the_health_counters_and_the_log():
    samples = LatestSamples()
    bus = SensedBus(LoopbackBus(), ImuChoice("zenoh", "k"), samples, mocap=True)
    rec = Kept()
    bus.record_to(rec)
    with bus:
        rest = bus.inner.robot.joint_state().position  # type: ignore[attr-defined]
        fb = bus.cycle(JointCommand(0, rest))
        assert fb.imu is None and fb.mocap is None  # nothing received yet: no IMU, not the simulator's
        samples.imu(_sample(w=(0.0, 0.0, 0.7)), 1)
        samples.imu(_sample(q=(2.0, 0, 0, 0)), 2)
        samples.mocap(PoseSample(0, np.array([1.0, 2.0, 0.4]), np.array([1.0, 0, 0, 0])), 1)
        fb = bus.cycle(JointCommand(10_000_000, rest))
    assert fb.imu is not None and fb.imu.angular_velocity[2] == 0.7
    assert fb.mocap is not None and np.array_equal(fb.mocap.position, [1.0, 2.0, 0.4])
    assert fb.health.counters["imu_non_unit_quaternion"] == 1 and fb.health.counters["imu_samples"] == 1
    events = [c for c in rec.calls if c[0] == "event" and c[2] == "sensor_rejected"]
    assert len(events) == 1 and events[0][3]["reason"] == "non_unit_quaternion"


def test_an_imu_that_goes_quiet_is_counted_once_and_logged_with_its_return():
    samples = LatestSamples()
    bus = SensedBus(LoopbackBus(), ImuChoice("zenoh", "k"), samples)
    rec = Kept()
    bus.record_to(rec)
    with bus:
        rest = bus.inner.robot.joint_state().position  # type: ignore[attr-defined]
        samples.imu(_sample(), 1)
        for k in range(40):  # 0.4 s without a new sample
            fb = bus.cycle(JointCommand(k * 10_000_000, rest))
        samples.imu(_sample(), 2)
        bus.cycle(JointCommand(40 * 10_000_000, rest))
    assert fb.health.counters["imu_stale"] == 1
    kinds = [c[2] for c in rec.calls if c[0] == "event"]
    assert kinds.count("imu_stale") == 1 and kinds.count("imu_resumed") == 1


def test_a_failing_recorder_stops_the_sensor_log_not_the_bus():
    class Broken:
        def __getattr__(self, name: str):
            def fail(*args):
                raise OSError(28, "No space left on device")
            return fail

    bus = SensedBus(LoopbackBus(), ImuChoice("bus"))
    bus.record_to(Broken())
    fbs = _cycle(bus, 3)
    assert all(fb.imu is not None for fb in fbs)
    assert bus.recorder is None and "No space left" in (bus.log_error or "")


# -- dyret run, read back ------------------------------------------------------------------------------------
def _run(tmp: Path, *extra: str) -> tuple[int, dict]:
    args = ["run", "--speed", "0.1", "--duration", "1.5", "--quiet", "--json", "--log-dir", str(tmp), *extra]
    return main(args), _read(tmp / "run.mcap", "/imu", "/ground_truth/odom", "/body/twist", "/joint_states",
                             "/events")


def _quat_matrix(q_xyzw) -> np.ndarray:
    x, y, z, w = q_xyzw
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_a_loopback_run_logs_every_tick_s_imu_and_the_truth_in_ros_conventions(tmp_path, capsys):
    rc, logs = _run(tmp_path / "a", "--turn-rate", "0.4", "--duration", "4")
    assert rc == 0, capsys.readouterr().err
    imu, truth = logs["/imu"], logs["/ground_truth/odom"]
    ticks = len(logs["/joint_states"])
    assert len(imu) == ticks and len(truth) == ticks  # one IMU sample (100 Hz) and one truth per tick
    for t, m in imu:
        assert m.header.frame_id == "base_link" and m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
        assert m.orientation_covariance[8] == pytest.approx(0.15708) and m.angular_velocity_covariance[0] == 4e-4
    # the twist is in base_link (REP 105): turned back into the world it is the truth's own path's rate of
    # change (central differences of its positions), while turning, where world and body frames differ
    ts = np.array([t for t, _m in truth], dtype=np.float64) * 1e-9
    pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for _t, m in truth])
    frames = {(m.header.frame_id, m.child_frame_id) for _t, m in truth}
    assert frames == {("world", "base_link")}
    errs, yaws = [], []
    for k in range(1, len(truth) - 1):
        m = truth[k][1]
        o, lin = m.pose.pose.orientation, m.twist.twist.linear
        rot = _quat_matrix((o.x, o.y, o.z, o.w))
        v_world = (rot @ [lin.x, lin.y, lin.z])[:2]
        fd = (pos[k + 1] - pos[k - 1]) / (ts[k + 1] - ts[k - 1])
        errs.append(np.abs(v_world - fd).max())
        yaws.append(np.arctan2(rot[1, 0], rot[0, 0]))
    assert np.ptp(yaws) > 0.3  # it turned: a twist left in the world frame would not match
    assert float(np.median(errs)) < 0.01
    kinds = [json.loads(m.data)["kind"] for _t, m in logs["/events"]]
    assert "sensors" in kinds


def test_the_same_seed_logs_the_same_imu_and_another_seed_another(tmp_path):
    def payloads(name: str, *extra: str) -> list[tuple]:
        rc, logs = _run(tmp_path / name, *extra)
        assert rc == 0
        return [(m.angular_velocity.x, m.orientation.z) for _t, m in logs["/imu"]]

    a, b, c = payloads("a", "--seed", "5"), payloads("b", "--seed", "5"), payloads("c", "--seed", "6")
    assert a == b and a != c


def test_an_emulated_can_run_logs_the_imu_it_got_over_the_wire_and_the_truth_beside_it(tmp_path, capsys):
    rc, logs = _run(tmp_path / "can", "--bus", "can", "--emulate", "-c", f"t-{tmp_path.name}")
    assert rc == 0, capsys.readouterr().err
    ticks = len(logs["/joint_states"])
    assert ticks > 100 and len(logs["/imu"]) == ticks and len(logs["/ground_truth/odom"]) == ticks
    assert logs["/body/twist"] == []  # the CAN bus hands the runtime no truth
    z = [m.linear_acceleration.z for _t, m in logs["/imu"][50:]]
    assert 9.0 < float(np.median(z)) < 10.5  # standing: gravity, through the DBC's 5 mm/s^2 steps


def test_imu_none_is_said_at_start(tmp_path, capsys):
    rc = main(["run", "--speed", "0", "--duration", "0.2", "--quiet", "--json", "--imu", "none"])
    assert rc == 0
    assert "no IMU (--imu none)" in capsys.readouterr().err


@pytest.mark.parametrize("flags, match", [(["--imu", "can"], "--bus can"), (["--imu", "zenoh:a/**"], "wildcards"),
                                          (["--mocap", "*"], "--mocap")])
def test_sensor_flags_that_cannot_work_are_one_line_errors(flags, match, capsys):
    assert main(["run", "--speed", "0", "--duration", "2", "--quiet", *flags]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- from another process, over zenoh ---------------------------------------------------------------------
PUBLISHER = textwrap.dedent("""
    import json, sys, time
    import numpy as np
    import zenoh
    from rosbags.typesys import Stores, get_typestore

    TS = get_typestore(Stores.ROS2_HUMBLE)
    T = TS.types
    endpoint, key, seconds, mocap_key = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]

    def imu(stamp, q=(0.0, 0.0, 0.0, 1.0), gz=0.25):
        m = T["sensor_msgs/msg/Imu"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                            nanosec=stamp % 10**9), frame_id="imu_link"),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=np.zeros(9), angular_velocity=T["geometry_msgs/msg/Vector3"](0.0, 0.0, gz),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=T["geometry_msgs/msg/Vector3"](0.0, 0.0, 9.81),
            linear_acceleration_covariance=np.zeros(9))
        return bytes(TS.serialize_cdr(m, "sensor_msgs/msg/Imu"))

    def pose(stamp, x):
        m = T["geometry_msgs/msg/PoseStamped"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                            nanosec=stamp % 10**9), frame_id="qualisys"),
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x, 2.0, 0.45),
                                             orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)))
        return bytes(TS.serialize_cdr(m, "geometry_msgs/msg/PoseStamped"))

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", json.dumps([endpoint]))
    c.insert_json5("connect/endpoints", "[]")
    s = zenoh.open(c)
    pub = s.declare_publisher(key)
    mocap = s.declare_publisher(mocap_key)
    print("listening", flush=True)  # the run may connect now (the test waits for this line)
    deadline = time.monotonic() + 60
    while not pub.matching_status.matching and time.monotonic() < deadline:
        time.sleep(0.02)
    print("matched", flush=True)
    t0 = time.time_ns()
    end = time.monotonic() + seconds
    k = 0
    while time.monotonic() < end:
        stamp = t0 + k * 10_000_000
        if k == 50:
            pub.put(b"not cdr at all")
        elif k == 60:
            pub.put(imu(stamp, gz=float("nan")))
        elif k == 70:
            pub.put(imu(stamp, q=(0.0, 0.0, 0.0, 0.5)))
        elif k == 80:
            pub.put(imu(stamp - 10**9))  # a stamp going backwards
        else:
            pub.put(imu(stamp, gz=0.25 + k * 1e-6))
        if k % 2 == 0:
            mocap.put(pose(stamp, 1.0 + k * 1e-4))  # a 50 Hz capture system
        k += 1
        time.sleep(0.01)
    s.close()
""")


def _await_line(proc: subprocess.Popen, word: str, deadline_s: float = 120.0) -> None:
    """Wait until `proc` prints the line `word` (a generous deadline: a loaded host starts a Python with
    numpy, zenoh and rosbags in seconds, not milliseconds); fail if it exits or never says it."""
    end = time.monotonic() + deadline_s
    while (left := end - time.monotonic()) > 0:
        if not select.select([proc.stdout], [], [], left)[0]:
            break
        line = proc.stdout.readline()  # type: ignore[union-attr]
        if not line:
            break
        if line.strip() == word:
            return
    raise AssertionError(f"the publisher never said {word!r} (exit status {proc.poll()})")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.realtime
def test_a_run_takes_its_imu_from_a_zenoh_publisher_in_another_process(tmp_path, capsys):
    pytest.importorskip("zenoh")
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    key = f"test{tmp_path.name.replace('-', '_')}/dyret/sensor/imu"
    mocap_key = key.replace("dyret/sensor/imu", "qualisys/dyret/pose")
    pub = subprocess.Popen([sys.executable, "-c", PUBLISHER, endpoint, key, "60", mocap_key],
                           stdout=subprocess.PIPE, text=True)
    try:
        # The run connects to the publisher's endpoint. Started before the publisher listened (its
        # imports take seconds on a loaded host), the run's first connect failed and zenoh retried 1, 3
        # and 7 s later: a publisher up after 3 s met the 4 s run at its end or never (0 samples, the
        # flake). The run starts once the publisher listens; from then on it connects at once.
        _await_line(pub, "listening")
        rc = main(["run", "--realtime", "--speed", "0", "--duration", "4", "--quiet", "--json",
                   "--log-dir", str(tmp_path / "z"), "--imu", f"zenoh:{key}", "--mocap", mocap_key,
                   "--sensor-connect", endpoint])
        err = capsys.readouterr().err
    finally:
        pub.kill()
        pub.wait(10)
    logs = _read(tmp_path / "z" / "run.mcap", "/imu", "/events", "/mocap/pose")
    events = [json.loads(m.data) for _t, m in logs["/events"]]
    assert rc == 0, (err, events[-5:])
    assert f"IMU from zenoh key {key}" in err
    gz = [m.angular_velocity.z for _t, m in logs["/imu"]]
    assert len(gz) > 50, (len(gz), events[-5:])
    # the publisher's samples, each once and in order: 0.25 + k * 1e-6 (not the simulator's IMU)
    assert all(0.25 <= g < 0.2520 for g in gz) and gz == sorted(gz) and len(set(gz)) == len(gz)
    reasons = sorted(e.get("reason", "") for e in events if e["kind"] == "sensor_rejected")
    assert reasons == ["malformed", "non_finite", "non_unit_quaternion", "stamp_backwards"], reasons
    # the capture system's poses too, each once, in its own frame
    xs = [m.pose.position.x for _t, m in logs["/mocap/pose"]]
    assert len(xs) > 25 and xs == sorted(xs) and len(set(xs)) == len(xs) and all(1.0 <= x < 1.1 for x in xs)
    assert {m.header.frame_id for _t, m in logs["/mocap/pose"]} == {"mocap"}


def test_a_log_that_fails_under_the_sensors_is_reported_as_a_stopped_log(tmp_path):
    """The sensors log /imu straight into the run's recorder; when that write is the one that fails (a full
    disk), the recorder latches and ignores the runtime's later records without raising. The run still
    learns that its log stopped, and the robot keeps walking."""
    from dyretkit.library import load_library
    from dyretkit.record.recorder import Recorder, base_metadata
    from dyretkit.runtime import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime

    lib = load_library(Path(__file__).resolve().parents[1] / "primitives" / "dyret-default")
    inner = LoopbackBus()
    bus = SensedBus(inner, ImuChoice("bus"), truth=truth_tap(inner))
    rec = Recorder(tmp_path / "log", metadata=base_metadata())
    write = rec.mcap.write_cdr
    ticks = [0]

    def full_disk(topic, data, t_ns):
        if topic == "/imu":
            ticks[0] += 1
            if ticks[0] == 50:
                raise OSError(28, "No space left on device")
        return write(topic, data, t_ns)

    rec.mcap.write_cdr = full_disk  # type: ignore[method-assign]
    bus.record_to(rec)
    notices: list[str] = []
    try:
        with Runtime(lib, bus, RuntimeConfig(), recorder=rec, on_notice=notices.append) as rt:
            rt.command(0.05, 0.0)
            rt.spin(2.0)
            status = rt.logging_status()
            state = rt.state.value
    finally:
        rec.close()
    assert status["ok"] is False and "No space left" in status["error"], status
    assert any("logging stopped" in n for n in notices), notices
    assert state in ("starting", "walking") and bus.recorder is None


def test_sensor_garbage_and_a_quiet_imu_are_warnings_in_diagnostics(tmp_path):
    from dyretkit.record.recorder import Recorder, base_metadata

    with Recorder(tmp_path / "d", metadata=base_metadata()) as rec:
        for i in range(250):
            t = i * 10_000_000
            if i == 30:
                rec.event(t, "sensor_rejected", {"stream": "imu", "reason": "non_finite", "detail": ""})
            if i == 130:
                rec.event(t, "imu_stale", {"source": "zenoh:k", "silent_s": 0.11})
            rec.loop_timing(t, 10_000_000, 0, False)
    statuses = [[s for s in m.status if s.name == "dyret/runtime"][0]
                for _t, m in _read(tmp_path / "d" / "run.mcap", "/diagnostics")["/diagnostics"]]
    assert [int.from_bytes(s.level) if isinstance(s.level, bytes) else s.level for s in statuses] == [1, 1, 0]  # WARN
    assert "1 sensor_rejected" in statuses[0].message and "1 imu_stale" in statuses[1].message


def test_the_live_stream_publishes_each_imu_sample_as_the_log_writes_it(tmp_path):
    """`dyret serve` hands the sensors' records to the log and the live stream together (`Tee`): the live
    /imu is the log's bytes, which ROS 2's own type decodes."""
    from dyretkit.record.recorder import Recorder, base_metadata
    from dyretkit.remote.live import LiveStream, Tee

    class ListSink:
        def __init__(self) -> None:
            self.sent: list[tuple[str, bytes]] = []

        def declare(self, topic, datatype, msgdef, latched=False):
            return lambda data, t: self.sent.append((topic, data))

    sink = ListSink()
    sample = ImuSample(0, np.array([0.8, 0.0, 0.0, 0.6]), np.array([0.1, -0.2, 0.3]), np.array([0.0, 0.5, 9.8]))
    with Recorder(tmp_path / "t", metadata=base_metadata()) as rec:
        Tee(rec, LiveStream([sink], stamps=rec.stamps)).imu(1_500_000_000, sample)  # as dyret serve shares them
    live = [d for topic, d in sink.sent if topic == "/imu"]
    logged = _read(tmp_path / "t" / "run.mcap", "/imu")["/imu"]
    assert len(live) == 1 and len(logged) == 1
    msg = TS.deserialize_cdr(live[0], "sensor_msgs/msg/Imu")
    assert msg.header.frame_id == "base_link" and (msg.orientation.w, msg.orientation.z) == (0.8, 0.6)
    assert (msg.angular_velocity.y, msg.linear_acceleration.z) == (-0.2, 9.8)
    # one stamp on both, the run's time turned into epoch time (docs/reference/logs.md)
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert logged[0][1].orientation.z == 0.6 and logged[0][0] == stamp > 1_600_000_000 * 10**9


def test_replay_draws_the_estimate_against_the_simulators_truth(tmp_path):
    """Issue 25, "The log": `dyret replay` of a loopback run draws the robot's own estimate (/odom) and,
    beside it in grey, the simulator's truth (/ground_truth/odom): speed, turn rate and path, close to each
    other on a walk."""
    from rrd_support import rrd_rows
    from test_record import column

    log = tmp_path / "walk"
    assert main(["run", "--speed", "0.1", "--duration", "6", "--quiet", "--json", "--log-dir", str(log)]) == 0
    rrd = tmp_path / "walk.rrd"
    assert main(["replay", str(log), "--rrd", str(rrd)]) == 0
    rows, chunks = rrd_rows(rrd)
    assert rows["/speed/truth"] > 100 and rows["/speed/achieved"] > 100
    assert "/world/truth_trajectory" in rows and "/world/trajectory" in rows
    t_true, v_true = column(chunks["/speed/truth"], "Scalars:scalars")
    t_est, v_est = column(chunks["/speed/achieved"], "Scalars:scalars")
    true = np.array([v[0] for v in v_true])
    est = np.array([v[0] for v in v_est])
    late = t_true > t_true[0] + 3e9  # walking by then
    assert 0.05 < np.mean(true[late]) < 0.15
    assert abs(np.mean(est[t_est > t_est[0] + 3e9]) - np.mean(true[late])) < 0.03


def test_a_sender_whose_clock_stepped_back_is_followed_after_ten_samples_in_order():
    """Decision 0032: one sample stamped far ahead (a glitch, or a clock later stepped back by NTP, or a bag
    played in a loop starting over) made every later sample `stamp_backwards`: the IMU was lost for good and
    the robot ramped to rest. Ten samples in a row behind it, in order among themselves, are the sender's new
    timeline; a lone late one is still refused."""
    clock = iter(range(10**7, 10**12, 10**7))  # 10 ms a reading: the live timeline is quiet by the tenth
    s = LatestSamples(clock=lambda: next(clock))
    s.imu(_sample(), 100)
    s.imu(_sample(), 10**18)  # far ahead: kept, as the newest
    for k in range(9):
        s.imu(_sample(), 101 + k)
        assert s.counters["imu_samples"] == 2
    s.imu(_sample(), 50)  # out of order with the run behind (a late one): the count starts again
    for k in range(9):
        s.imu(_sample(), 41 + k)  # ... and again at 41, then nine in order
    assert s.counters["imu_samples"] == 2 and s.counters["imu_stamp_backwards"] == 19
    s.imu(_sample(), 60)  # the tenth in order: the sender's timeline now
    s.imu(_sample(), 61)
    _imu, _mocap, counters, events = s.take()
    assert counters["imu_samples"] == 4 and counters["imu_stamp_resync"] == 1
    assert [e[1] for e in events].count("sensor_stamp_resync") == 1
    s.imu(_sample(), 55)  # a lone late sample after it: refused
    assert s.counters["imu_samples"] == 4 and s.counters["imu_stamp_backwards"] == 20


def test_a_second_publisher_of_old_stamps_never_takes_over_a_live_imu():
    """Second review of decision 0032: ten samples in a row behind the last kept one were taken as the
    sender's new timeline even while the live sender kept publishing, so an old bag played fast on the live
    key (ten stale samples between two live ones) had every burst's tenth kept and handed to the estimator
    as the newest IMU sample. The new timeline is taken only once the live one has gone quiet."""
    t = [0]
    s = LatestSamples(clock=lambda: t[0])
    live, stale = _sample(w=(0.0, 0.0, 0.1)), _sample(w=(0.0, 0.0, -3.0))
    for k in range(50):  # 0.5 s of a live 100 Hz IMU, a burst of ten old samples after each of its own
        t[0] += 10_000_000
        s.imu(live, 10**12 + k * 10_000_000)
        for j in range(10):
            t[0] += 100_000
            s.imu(stale, 10**9 + (k * 10 + j) * 1_000_000)
            assert s.latest_imu is not None and s.latest_imu.angular_velocity[2] == 0.1, (k, j)
    assert s.counters.get("imu_stamp_resync", 0) == 0 and s.counters["imu_samples"] == 50
    for j in range(10):  # the live sender's clock stepped back (NTP): its samples, 100 Hz, all behind
        t[0] += 10_000_000
        s.imu(stale, 10**10 + j * 10_000_000)
    assert s.counters["imu_stamp_resync"] == 1 and s.latest_imu.angular_velocity[2] == -3.0
