"""The gate's rules on a scripted clock (arbitration, e-stop, re-arm, rejects), the live stream beside the
recorder, and the shipped Foxglove layout."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from dyretkit.remote import topics
from dyretkit.remote.gate import BURST, EVENT_LIMIT_PER_KIND, MAX_RATE_HZ, CommandGate
from dyretkit.remote.live import LIVE_TOPICS, STATUS_TOPICS, LiveStream, Tee
from dyretkit.remote.messages import BadMessage, Velocity


class FakeRuntime:
    def __init__(self):
        self.cfg = SimpleNamespace(stop_epsilon=1e-3)
        self.commands: list[tuple[float, float, str]] = []
        self.state = SimpleNamespace(value="standing")
        self.estops = 0
        self.rearms = 0
        self.events: list[tuple[str, dict]] = []
        self.recorder = SimpleNamespace(event=lambda t, kind, info: self.events.append((kind, info)))

    def command(self, speed, turn_rate, label=""):
        self.commands.append((speed, turn_rate, label))
        return True

    def estop(self):
        self.estops += 1

    def rearm(self):
        self.rearms += 1

    def stop(self):
        return self.command(0.0, 0.0, "stop")


class Clock:
    def __init__(self):
        self.t = 0

    def __call__(self):
        return self.t

    def advance(self, s: float):
        self.t += int(s * 1e9)


def v(speed, turn=0.0):
    return lambda: Velocity(speed, turn)


@pytest.fixture
def gate():
    clock = Clock()
    g = CommandGate(None, deadman_s=0.5, clock=clock)
    rt = FakeRuntime()
    g.attach(rt)
    return g, rt, clock


def test_one_source_owns_until_silent_for_the_deadman(gate):
    g, rt, clock = gate
    assert g.velocity("a", v(0.1))
    clock.advance(0.4)
    assert not g.velocity("b", v(-0.1))  # a is still fresh
    assert g.counters()["rejected"] == {"busy": 1}
    assert g.velocity("a", v(0.2))
    clock.advance(0.6)
    assert g.velocity("b", v(-0.1))  # a went silent: b takes over
    assert [c[:2] for c in rt.commands] == [(0.1, 0.0), (0.2, 0.0), (-0.1, 0.0)]
    assert g.counters()["owner"] == "b"


def test_release_on_disconnect_hands_over_at_once(gate):
    g, rt, _ = gate
    g.velocity("a", v(0.1))
    g.release("a")
    assert g.velocity("b", v(0.1))


def test_estop_from_anyone_and_zero_before_driving_again(gate):
    g, rt, clock = gate
    g.velocity("a", v(0.1))
    g.estop("b")  # not the owner: honoured anyway
    assert rt.estops == 1
    g.rearm("b")
    assert rt.rearms == 1
    assert not g.velocity("a", v(0.1))  # held forward through the re-arm: ignored
    assert g.counters()["rejected"] == {"awaiting_zero": 1}
    assert g.velocity("a", v(0.0))
    assert g.velocity("a", v(0.1))
    # the re-arm itself replaced the runtime's last command by a stop
    assert [c[:2] for c in rt.commands] == [(0.1, 0.0), (0.0, 0.0), (0.0, 0.0), (0.1, 0.0)]


def test_bad_messages_counted_logged_and_capped(gate):
    g, rt, clock = gate

    def bad():
        raise BadMessage("malformed", "nope")

    def bug():
        raise ZeroDivisionError("decoder bug")

    for _ in range(EVENT_LIMIT_PER_KIND + 50):
        clock.advance(0.01)
        assert not g.velocity("a", bad)
    assert not g.velocity("a", bug)
    assert rt.commands == []  # nothing reached the runtime, and no ownership was taken
    assert g.counters()["owner"] is None
    assert g.counters()["rejected"] == {"malformed": EVENT_LIMIT_PER_KIND + 51}
    logged = [e for e in rt.events if e[0] == "remote_rejected"]
    assert len(logged) == EVENT_LIMIT_PER_KIND  # the flood stops at the log, the counter goes on


def test_a_flood_is_dropped_before_decoding(gate):
    g, rt, clock = gate
    decoded = []

    def dec():
        decoded.append(1)
        return Velocity(0.1, 0.0)

    sent = 10 * BURST
    for _ in range(sent):  # all at once
        g.velocity("a", dec)
    assert len(decoded) == BURST and g.counters()["rejected"] == {"rate_limited": sent - BURST}
    clock.advance(1.0)  # a second later the bucket is full again; a steady sender below the rate passes
    n = len(decoded)
    for _ in range(100):
        clock.advance(1.0 / (MAX_RATE_HZ / 2))
        g.velocity("a", dec)
    assert len(decoded) == n + 100
    assert g.counters()["rejected"].get("rate_limited") == sent - BURST


def test_a_rearm_the_bus_refuses_is_counted(gate):
    g, rt, _ = gate

    def refuse():
        raise OSError("bus off")

    rt.rearm = refuse
    g.rearm("a")
    assert g.counters()["rejected"] == {"rearm_failed": 1}


def test_closed_gate_honours_only_estops(gate):
    g, rt, _ = gate
    g.close()
    assert not g.velocity("a", v(0.1))
    g.rearm("a")
    g.estop("a")
    assert rt.commands == [] and rt.rearms == 0 and rt.estops == 1


def test_estop_before_the_runtime_exists_applies_on_attach():
    g = CommandGate(None, deadman_s=0.5, clock=Clock())
    g.estop("early")
    assert not g.velocity("a", v(0.1))
    rt = FakeRuntime()
    g.attach(rt)
    assert rt.estops == 1
    assert g.counters()["rejected"] == {"not_ready": 1, "estop_before_ready": 1}


# -- the live stream -----------------------------------------------------------------------------------
class ListSink:
    def __init__(self):
        self.declared: dict[str, str] = {}
        self.sent: list[tuple[str, bytes]] = []

    def declare(self, topic, datatype, msgdef, latched=False):
        self.declared[topic] = datatype
        return lambda data, t: self.sent.append((topic, data))


def test_live_stream_sends_the_logs_bytes_and_never_raises_into_the_loop():
    from rosbags.typesys import Stores, get_typestore

    from dyretkit.record.schemas import RUN_TOPICS

    ts = get_typestore(Stores.ROS2_HUMBLE)
    sink = ListSink()
    live = LiveStream([sink])
    assert sink.declared == {**{t: RUN_TOPICS[t] for t in LIVE_TOPICS}, **STATUS_TOPICS}
    calls = []

    class Rec:
        def achieved(self, *a):
            calls.append(("achieved", a))

        def setpoints(self, *a):
            calls.append(("setpoints", a))

        def diagnostics(self, *a):  # a channel the stream does not know
            calls.append(("diagnostics", a))

        command = switch = joint_state = odom = event = achieved

    tee = Tee(Rec(), live)
    # the estimate goes live as the log has it: nav_msgs/Odometry, odom -> the chassis link (REP 105)
    tee.odom(7_000_000_000, np.array([1.0, 2.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.0]),
             np.zeros(3), np.eye(6) * 1e-4, np.eye(6) * 4e-4)
    topic, raw = next((t, d) for t, d, *_ in reversed(sink.sent) if t == "/odom")
    odom = ts.deserialize_cdr(raw, "nav_msgs/msg/Odometry")
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base")
    assert (odom.pose.pose.position.x, odom.twist.twist.linear.x, odom.pose.covariance[0]) == (1.0, 0.1, 1e-4)
    tee.achieved(5_000_000_001, 0.2, -0.1)
    msg = ts.deserialize_cdr(sink.sent[-1][1], "geometry_msgs/msg/TwistStamped")
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 1)
    assert (msg.twist.linear.x, msg.twist.angular.z) == (0.2, -0.1)
    tee.diagnostics(1, "x")
    assert calls[-1] == ("diagnostics", (1, "x"))

    def broken(*a):
        raise OSError("viewer gone")

    live._pub["/joint_setpoints"] = [broken]
    tee.setpoints(1, np.zeros(12))  # the recorder still gets it; the error is counted
    assert calls[-1][0] == "setpoints" and tee.live_errors == 1


def test_live_tf_is_computed_only_while_someone_subscribes_and_latched_topics_go_first():
    from rosbags.typesys import Stores, get_typestore

    from dyretkit.bus.base import JointState

    ts = get_typestore(Stores.ROS2_HUMBLE)
    watching = [False]

    class Sink(ListSink):
        def declare(self, topic, datatype, msgdef, latched=False):
            publish = super().declare(topic, datatype, msgdef, latched)
            self.declared[topic] = (datatype, latched)
            publish.wanted = lambda: watching[0]
            return publish

    sink = Sink()
    live = LiveStream([sink])
    assert {t for t, (_, latched) in sink.declared.items() if latched} == {"/robot_description", "/tf_static"}
    q = np.linspace(-0.3, 0.3, 12)
    state = JointState(0, q, np.zeros(12), np.zeros(12))
    live.joint_state(7, state)
    # the latched topics go out just before the first message, stamped with its time; no /tf unwatched
    assert [t for t, _ in sink.sent] == ["/robot_description", "/tf_static", "/joint_states"]
    watching[0] = True
    live.joint_state(8, state)
    assert [t for t, _ in sink.sent][3:] == ["/joint_states", "/tf"]
    tf = ts.deserialize_cdr(sink.sent[-1][1], "tf2_msgs/msg/TFMessage").transforms
    assert len(tf) == 12 and {t.header.stamp.nanosec for t in tf} == {8}


# -- the shipped layout --------------------------------------------------------------------------------
def test_shipped_layout_is_current_and_fits_the_deadman():
    pytest.importorskip("foxglove")
    from dyretkit.remote.cli import DEADMAN_S
    from dyretkit.remote.layout import LAYOUT_FILE, layout_json

    assert LAYOUT_FILE.read_text() == layout_json(), "run: python -m dyretkit.remote.layout"
    doc = json.loads(LAYOUT_FILE.read_text())

    def panels(node):
        if node.get("type") == "panel":
            yield node
        for item in node.get("items", []):
            yield from panels(item["content"])

    by_type = {}
    for p in panels(doc["content"]):
        by_type.setdefault(p["panelType"], []).append(p["config"])
    teleop = by_type["Teleop"][0]
    assert teleop["topic"] == topics.CMD_VEL
    # at least three messages per dead-man window: one lost message does not stop the robot
    assert teleop["publishRate"] * DEADMAN_S >= 3
    assert teleop["autoSendStopOnRelease"] is True
    assert {c["topicName"] for c in by_type["Publish"]} == {topics.ESTOP, topics.REARM}
    assert by_type["Indicator"][0]["path"] == "/dyret/state.data"
    # the 3D panel draws the robot from what the live stream (and run.mcap) carries: the URDF, posed by /tf,
    # following the URDF's root link (there on the robot, which has no world frame, and on the simulator)
    three_d = by_type["ThreeDee"][0]
    urdf = three_d["topics"]["/robot_description"]
    assert urdf["visible"] is True and urdf["controlMode"] == "transforms"
    assert {"/robot_description", "/tf", "/tf_static"} <= set(LIVE_TOPICS)
    from dyretkit.robot import build_model
    from dyretkit.robot.urdf import robot_description

    assert three_d["followTf"] == robot_description(build_model()).root
