"""`dyret serve` driven by real clients in other processes: a Foxglove WebSocket client (websockets, the
`foxglove.sdk.v1` subprotocol) and a zenoh publisher subprocess. The robot is the loopback simulator in
real time; what the tests see is what a viewer sees (the live stream), and the JSON report and run.mcap
written after SIGTERM."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("zenoh")
pytest.importorskip("websockets")
pytestmark = pytest.mark.realtime  # wall-clock loops: one real-time test at a time (tests/conftest.py)

from rosbags.typesys import Stores, get_typestore  # noqa: E402

from dyretkit.remote.gate import NOTICE_LIMIT_PER_KIND  # noqa: E402
from dyretkit.remote.wsclient import FoxgloveClient  # noqa: E402
from dyretkit.robot import load_meta  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TS = get_typestore(Stores.ROS2_HUMBLE)  # an independent CDR reader for what the server streams
STARTUP_S = 60.0  # a loaded CI machine imports MuJoCo, pyribs-free, in a few seconds; be generous


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env() -> dict:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    return e


class Serve:
    """One `dyret serve` process; waits for its 'ready' line."""

    def __init__(self, tmp: Path, *extra: str):
        self.log_dir = tmp / "log"
        self.stderr_path = tmp / "serve.stderr"
        self.err = open(self.stderr_path, "w")  # noqa: SIM115 - closed in stop()
        cmd = [sys.executable, "-m", "dyretkit.cli", "serve", "--log-dir", str(self.log_dir), "--json", *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self.err, env=env(), text=True)
        deadline = time.monotonic() + STARTUP_S
        while "ready" not in self.stderr():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.proc.kill()
                raise AssertionError(f"dyret serve did not start:\n{self.stderr()}")
            time.sleep(0.1)

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def stop(self, sig: int = signal.SIGTERM) -> tuple[int, dict]:
        self.proc.send_signal(sig)
        out, _ = self.proc.communicate(timeout=60)
        self.err.close()
        return self.proc.returncode, json.loads(out)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.err.close()


def events(client: FoxgloveClient) -> list[dict]:
    return [json.loads(TS.deserialize_cdr(p, "std_msgs/msg/String").data) for _, p, _ in client.messages("/events")]


def states(client: FoxgloveClient) -> list[str]:
    return [e["to"] for e in events(client) if e["kind"] == "state"]


def last_achieved(client: FoxgloveClient) -> float | None:
    msgs = client.messages("/achieved")
    if not msgs:
        return None
    return float(TS.deserialize_cdr(msgs[-1][1], "geometry_msgs/msg/TwistStamped").twist.linear.x)


def last_setpoint(client: FoxgloveClient) -> np.ndarray:
    msg = TS.deserialize_cdr(client.messages("/joint_setpoints")[-1][1], "sensor_msgs/msg/JointState")
    return np.asarray(msg.position)


def drive(client: FoxgloveClient, cid: int, speed: float, seconds: float, hz: float = 20.0,
          turn_rate: float = 0.0) -> None:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        client.publish_twist(cid, speed, turn_rate)
        time.sleep(1.0 / hz)


def wait_state(client: FoxgloveClient, state: str, timeout_s: float = 20.0, after: int = 0) -> bool:
    return client.wait_for(lambda: state in [e["to"] for e in _events_locked(client) if e["kind"] == "state"][after:],
                           timeout_s)


def _events_locked(client: FoxgloveClient) -> list[dict]:  # called with the client's lock held
    return [json.loads(TS.deserialize_cdr(p, "std_msgs/msg/String").data) for _, p, _ in client.received["/events"]]


@pytest.fixture
def served(tmp_path):
    port = free_port()
    s = Serve(tmp_path, "--foxglove-port", str(port), "--no-zenoh")
    s.port = port
    client = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        client.subscribe("/events", "/achieved", "/joint_setpoints", "/joint_states", "/command")
        yield s, client
    finally:
        client.close()
        s.kill()


def test_foxglove_teleop_drives_deadman_estop_rearm_garbage(served):
    s, c = served
    rest = load_meta().rest_pose
    assert wait_state(c, "standing"), s.stderr()  # armed and ramped to rest on start-up
    cmd = c.advertise("/cmd_vel", "json", "geometry_msgs/msg/Twist")

    # Teleop at 20 Hz: the robot walks and the achieved speed follows the command
    drive(c, cmd, 0.2, 4.0)
    assert "walking" in states(c)
    achieved = last_achieved(c)
    assert achieved is not None and achieved > 0.1, achieved

    # garbage on the command channel while walking: counted, ignored, the server lives on
    c.publish(cmd, b"{not json")
    c.publish(cmd, json.dumps({"linear": {"x": "fast"}}).encode())
    c.publish(cmd, b'{"linear": {"x": NaN}, "angular": {"z": 0}}')
    c.publish(cmd, json.dumps({"linear": {"x": 50.0}, "angular": {"z": 0.0}}).encode())  # a unit error
    c.publish(cmd, b"{" + b" " * (1 << 20) + b"}")  # 1 MiB
    c.publish(999, b"unadvertised channel")
    c.send_raw(b"\x07\x00")  # unknown opcode
    for _ in range(3 * NOTICE_LIMIT_PER_KIND):  # the SDK refuses these itself: a line each on stderr before
        c.send_raw("not json at all")

    # dead-man: the sender stops (garbage above refreshes nothing) -> ramp to rest, standing, rest pose
    n = len(states(c))
    assert wait_state(c, "standing", timeout_s=20.0, after=n), states(c)
    time.sleep(0.3)
    np.testing.assert_allclose(last_setpoint(c), rest, atol=1e-6)
    assert any(e["kind"] == "command_timeout" for e in events(c))

    # remote e-stop latches: commands do not move the robot until a re-arm
    estop = c.advertise("/dyret/estop", "json", "std_msgs/msg/Empty")
    for _ in range(20):  # a repeat while latched is counted only: one event, one line (decision 0036)
        c.publish(estop, b"{}")
    assert wait_state(c, "estop", timeout_s=10.0)
    held = last_setpoint(c)
    drive(c, cmd, 0.2, 1.5)
    assert states(c)[-1] == "estop"
    np.testing.assert_array_equal(last_setpoint(c), held)

    # re-arm: arming -> standing; a command held through the re-arm is ignored until a zero one
    rearm = c.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty")
    n = len(states(c))
    c.publish(rearm, b"{}")
    assert wait_state(c, "standing", timeout_s=20.0, after=n), states(c)
    n = len(states(c))
    drive(c, cmd, 0.2, 1.0)
    assert "starting" not in states(c)[n:]
    drive(c, cmd, 0.0, 0.3)
    drive(c, cmd, 0.2, 1.5)
    assert "starting" in states(c)[n:]

    # a ROS 2 style client: CDR TwistStamped (rosbags' encoder) on its own /cmd_vel channel
    stamped = c.advertise("/cmd_vel", "cdr", "geometry_msgs/msg/TwistStamped")
    T = TS.types
    msg = T["geometry_msgs/msg/TwistStamped"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](1, 2), "base_link"),
        T["geometry_msgs/msg/Twist"](T["geometry_msgs/msg/Vector3"](0.1, 0.0, 0.0),
                                     T["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.3)))
    data = bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/TwistStamped"))
    for _ in range(5):
        c.publish(stamped, data)
        time.sleep(0.05)
    assert c.wait_for(lambda: any(
        TS.deserialize_cdr(p, "geometry_msgs/msg/TwistStamped").twist.angular.z == 0.3
        for _, p, _ in c.received["/command"]), 5.0)

    # the live-only status: the state name and the gate's counters, for a viewer that connects late
    c2 = FoxgloveClient(f"ws://127.0.0.1:{s.port}")
    try:
        c2.subscribe("/dyret/state", "/dyret/remote")
        assert c2.wait_for(lambda: c2.received["/dyret/state"] and c2.received["/dyret/remote"], 5.0)
        state = TS.deserialize_cdr(c2.messages("/dyret/state")[-1][1], "std_msgs/msg/String").data
        remote = json.loads(TS.deserialize_cdr(c2.messages("/dyret/remote")[-1][1], "std_msgs/msg/String").data)
    finally:
        c2.close()
    assert state in ("walking", "starting", "stopping", "standing")
    assert remote["owner"].startswith("foxglove:") and remote["rejected"]["oversized"] >= 1

    # SIGTERM while walking: ramp to rest, then disarm, then exit 0
    drive(c, cmd, 0.2, 1.5)
    assert states(c)[-1] in ("starting", "walking")
    rc, report = s.stop()
    assert rc == 0, s.stderr()
    assert report["final_state"] == "disarmed"
    rejected = report["remote"]["rejected"]
    for kind in ("malformed", "non_finite", "out_of_range", "oversized", "awaiting_zero"):
        assert rejected.get(kind, 0) >= 1, (kind, rejected)
    # decision 0036: what the SDK refused is counted and said a bounded number of times, then dropped
    assert rejected["sdk_refused"] == NOTICE_LIMIT_PER_KIND, rejected
    assert s.stderr().count("dyret serve: foxglove SDK: ") == NOTICE_LIMIT_PER_KIND, s.stderr()
    assert s.stderr().count("Invalid message") < NOTICE_LIMIT_PER_KIND, s.stderr()
    assert "dropped unread" in s.stderr()
    assert report["remote"]["estops"] == 20 and report["remote"]["rearms"] == 1
    assert report["falls"] == 0
    assert s.stderr().count("e-stop from") == 1, s.stderr()

    # the log closed cleanly (a summary section) and holds the rejects as events
    from mcap.reader import make_reader

    with open(s.log_dir / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_summary() is not None
        logged = [json.loads(TS.deserialize_cdr(m.data, "std_msgs/msg/String").data)
                  for _, _, m in reader.iter_messages(topics=["/events"])]
    kinds = [e["kind"] for e in logged]
    assert "remote_rejected" in kinds and kinds.count("remote_estop") == 1 and "remote_rearm" in kinds
    assert [e["to"] for e in logged if e["kind"] == "state"][-3:] == ["stopping", "standing", "disarmed"]


ZENOH_PUBLISHER = textwrap.dedent("""
    # A ROS 2-like publisher: pycdr2 encodes the Twist (not dyretkit), zenoh carries it as the bridge would.
    import json, sys, time
    from dataclasses import dataclass
    import zenoh
    from pycdr2 import IdlStruct
    from pycdr2.types import float64

    @dataclass
    class Vector3(IdlStruct, typename="geometry_msgs/msg/Vector3"):
        x: float64
        y: float64
        z: float64

    @dataclass
    class Twist(IdlStruct, typename="geometry_msgs/msg/Twist"):
        linear: Vector3
        angular: Vector3

    endpoint, plan = sys.argv[1], json.loads(sys.argv[2])
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("listen/endpoints", "[]")
    c.insert_json5("connect/endpoints", json.dumps([endpoint]))
    s = zenoh.open(c)
    time.sleep(1.0)  # the session connects
    pubs = {}
    for step in plan:
        key = step["key"]
        pub = pubs.setdefault(key, s.declare_publisher(key))
        if "raw" in step:
            pub.put(bytes.fromhex(step["raw"]) * step.get("repeat", 1))
        elif "speed" in step:
            t_end = time.monotonic() + step["seconds"]
            while time.monotonic() < t_end:
                pub.put(Twist(Vector3(step["speed"], 0.0, 0.0), Vector3(0.0, 0.0, 0.0)).serialize())
                time.sleep(0.05)
        else:
            pub.put(b"")
        time.sleep(step.get("pause", 0.0))
    s.close()
""")


def zenoh_publish(endpoint: str, plan: list[dict]) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", ZENOH_PUBLISHER, endpoint, json.dumps(plan)], env=env())


def test_zenoh_publisher_drives_and_foxglove_is_refused_while_it_owns(tmp_path):
    fport, zport = free_port(), free_port()
    ep = f"tcp/127.0.0.1:{zport}"
    s = Serve(tmp_path, "--foxglove-port", str(fport), "--zenoh-listen", ep)
    c = FoxgloveClient(f"ws://127.0.0.1:{fport}")
    pub = None
    try:
        c.subscribe("/events", "/achieved", "/joint_setpoints")
        assert wait_state(c, "standing"), s.stderr()
        # zenoh first: garbage (random bytes, an oversized payload, a short one), then a Twist stream
        plan = [{"key": "cmd_vel", "raw": "deadbeef", "pause": 0.1},
                {"key": "cmd_vel", "raw": "00010000", "repeat": 10000, "pause": 0.1},
                {"key": "cmd_vel", "raw": "0001000000", "pause": 0.1},
                {"key": "cmd_vel", "speed": 0.2, "seconds": 5.0},
                {"key": "dyret/estop", "pause": 1.0},
                {"key": "dyret/rearm"}]
        pub = zenoh_publish(ep, plan)
        assert wait_state(c, "walking", timeout_s=20.0), s.stderr()
        # a Foxglove teleop while zenoh owns the robot: refused ("busy"), the zenoh command stands
        cmd = c.advertise("/cmd_vel")
        drive(c, cmd, -0.2, 1.0)
        time.sleep(1.5)
        achieved = last_achieved(c)
        assert achieved is not None and achieved > 0.1, achieved
        assert pub.wait(timeout=60) == 0
        assert c.wait_for(lambda: "estop" in [e["to"] for e in _events_locked(c) if e["kind"] == "state"], 10)
        n = states(c).index("estop")
        assert wait_state(c, "standing", timeout_s=20.0, after=n), states(c)
        rc, report = s.stop(signal.SIGINT)  # Ctrl-C: the same clean stop as SIGTERM
    finally:
        if pub is not None and pub.poll() is None:
            pub.kill()
        c.close()
        s.kill()
    assert rc == 0, s.stderr()
    rejected = report["remote"]["rejected"]
    assert rejected.get("busy", 0) >= 5, rejected
    assert rejected.get("malformed", 0) >= 2 and rejected.get("oversized", 0) >= 1, rejected
    assert report["remote"]["estops"] == 1 and report["remote"]["rearms"] == 1
    assert report["remote"]["live_errors"] == 0


def _tf(payload: bytes):
    return TS.deserialize_cdr(payload, "tf2_msgs/msg/TFMessage").transforms


def test_live_robot_description_and_tf_reach_late_subscribers_and_move_while_walking(tmp_path):
    """What Foxglove's 3D panel needs to draw the served robot: the URDF of the run's model (extended
    femurs here) and /tf_static, both latched (each client below subscribes after they were first sent),
    and /tf whose joint transforms change while the robot walks."""
    import xml.etree.ElementTree as ET

    from dyretkit.robot import build_model
    from dyretkit.robot.urdf import robot_description

    port = free_port()
    url = f"ws://127.0.0.1:{port}"
    s = Serve(tmp_path, "--foxglove-port", str(port), "--no-zenoh", "--femur-mm", "20")
    early = FoxgloveClient(url)
    late = None
    try:
        early.subscribe("/events", "/tf", "/robot_description")
        assert wait_state(early, "standing"), s.stderr()
        cmd = early.advertise("/cmd_vel", "json", "geometry_msgs/msg/Twist")
        drive(early, cmd, 0.15, 4.0)
        late = FoxgloveClient(url)  # connects while the robot walks, long after the first description
        late.subscribe("/robot_description", "/tf_static")
        assert late.wait_for(lambda: late.received["/robot_description"] and late.received["/tf_static"], 10)
        assert early.messages("/robot_description"), "the first client got the description on subscribing"
        urdf = TS.deserialize_cdr(late.messages("/robot_description")[0][1], "std_msgs/msg/String").data
        assert urdf == robot_description(build_model(20.0, 0.0)).urdf  # the run's leg lengths
        robot = ET.fromstring(urdf)
        revolute = {j.get("name"): (j.find("parent").get("link"), j.find("child").get("link"))
                    for j in robot.iter("joint") if j.get("type") == "revolute"}
        assert sorted(revolute) == sorted(load_meta().joints)
        links = {link.get("name") for link in robot.iter("link")}
        static = _tf(late.messages("/tf_static")[0][1])
        assert "imu" in {t.child_frame_id for t in static} and {t.child_frame_id for t in static} <= links

        tfs = [_tf(p) for _, p, _ in early.messages("/tf")]
        joint_msgs = [m for m in tfs if len(m) == len(revolute)]
        assert len(joint_msgs) > 100
        assert {(t.header.frame_id, t.child_frame_id) for t in joint_msgs[0]} == set(revolute.values())
        rot = np.array([[[t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                          t.transform.rotation.w] for t in m] for m in joint_msgs])
        assert np.allclose(np.linalg.norm(rot, axis=2), 1.0)
        assert np.ptp(rot, axis=0).max() > 0.05  # the joints move: the 3D robot walks
        base = [m[0] for m in tfs if len(m) == 1 and m[0].header.frame_id == "odom"]
        x = [t.transform.translation.x for t in base]
        assert len(base) > 100 and max(x) - x[0] > 0.05  # and the chassis goes forward (the estimate, odom)
    finally:
        early.close()
        if late is not None:
            late.close()
        rc, rep = s.stop()
    assert rc == 0 and rep["remote"]["live_errors"] == 0
    assert rep["remote"]["live_messages"]["/robot_description"] == 1  # sent once, re-sent to subscribers


def test_serve_with_adaptation_loads_learns_and_saves_its_file(tmp_path):
    """`dyret serve --adapt --adaptation FILE` took the options and ignored them: the file was neither
    loaded nor saved (nor its place checked)."""
    from dyretkit.library.loader import load_library
    from dyretkit.runtime.adaptation import Adaptation
    from dyretkit.runtime.selection import Selector

    f = tmp_path / "robot.json"
    port = free_port()
    s = Serve(tmp_path, "--foxglove-port", str(port), "--no-zenoh", "--adapt", "--adaptation", str(f))
    c = FoxgloveClient(f"ws://127.0.0.1:{port}")
    try:
        c.subscribe("/events", "/adaptation")
        assert wait_state(c, "standing"), s.stderr()
        cmd = c.advertise("/cmd_vel", "json", "geometry_msgs/msg/Twist")
        drive(c, cmd, 0.05, 8.0)  # a start, a fade, and settled cycles to learn from
        rc, report = s.stop()
        live = [json.loads(TS.deserialize_cdr(p, "std_msgs/msg/String").data) for _, p, _ in c.messages("/adaptation")]
    finally:
        c.close()
        s.kill()
    assert rc == 0, s.stderr()
    assert report["adaptation"]["file"] == str(f) and report["adaptation"]["samples"] >= 1
    # what was learned goes live, with the prior it adapts on (the shipped library has no condition table:
    # its own labels, all the weight; issue 27)
    assert live and live[-1]["samples"] == report["adaptation"]["samples"]
    assert live[-1]["priors"]["condition"] is None and live[-1]["priors"]["labels_weight"] == 1.0
    a = Adaptation.for_selector(Selector(load_library(ROOT / "primitives" / "dyret-default")))
    a.load(f)
    assert a.gp.count.sum() == report["adaptation"]["samples"]
    # the file is read at start-up: a foreign one is refused before the server is ready
    f.write_text("not json")
    bad = subprocess.run([sys.executable, "-m", "dyretkit.cli", "serve", "--foxglove-port", "-1", "--no-zenoh",
                          "--adapt", "--adaptation", str(f)], capture_output=True, text=True, env=env(), timeout=60)
    assert bad.returncode == 2 and "not an adaptation file" in bad.stderr and f.read_text() == "not json"


def test_serve_refuses_an_output_it_could_not_write_before_it_is_ready(tmp_path):
    """The same output checks as `dyret run`, before the bus opens and before any link listens."""
    log = tmp_path / "log"
    bad = subprocess.run([sys.executable, "-m", "dyretkit.cli", "serve", "--foxglove-port", "-1", "--no-zenoh",
                          "--log-dir", str(log), "--rrd", "/proc/x.rrd"], capture_output=True, text=True, env=env(),
                         timeout=60)
    assert bad.returncode == 2 and "/proc/x.rrd: cannot write the Rerun recording there" in bad.stderr
    assert "ready" not in bad.stderr and not log.exists()
