"""The gate's rules on a scripted clock (arbitration, e-stop, re-arm, rejects), the live stream beside the
recorder, and the shipped Foxglove layout."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from dyretkit.remote import topics
from dyretkit.remote.gate import EVENT_LIMIT_PER_KIND, MAX_RATE_HZ, OPERATOR, VIEWER, CommandGate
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
        self.state.value = "estop"

    @property
    def estop_count(self):
        return self.estops

    def rearm(self, estops_seen=None):
        self.rearms += 1
        self.state.value = "standing"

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
    clock.advance(0.6)  # the robot held still long enough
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

    sent = 200
    for _ in range(sent):  # all at once: the burst passes (docs/remote.md: 20), the rest is dropped
        g.velocity("a", dec)
    assert len(decoded) == 20 and g.counters()["rejected"] == {"rate_limited": sent - 20}
    clock.advance(1.0)  # a second later the bucket is full again; a steady sender below the rate passes
    n = len(decoded)
    for _ in range(100):
        clock.advance(1.0 / (MAX_RATE_HZ / 2))
        g.velocity("a", dec)
    assert len(decoded) == n + 100
    assert g.counters()["rejected"].get("rate_limited") == sent - 20


def test_a_rearm_the_bus_refuses_is_counted(gate):
    g, rt, clock = gate

    def refuse(estops_seen=None):
        raise OSError("bus off")

    rt.rearm = refuse
    g.estop("a")
    clock.advance(1.0)
    g.rearm("a")
    assert g.counters()["rejected"] == {"rearm_failed": 1}


def test_a_non_owners_release_frees_nobody(gate):
    """Mutant (issue 24): a release from a source that does not own the robot freed the owner."""
    g, rt, clock = gate
    assert g.velocity("a", v(0.1))
    g.release("b")
    assert g.counters()["owner"] == "a"
    assert not g.velocity("b", v(0.1))
    assert g.counters()["rejected"] == {"busy": 1}


def test_rearm_only_from_a_settled_latch_and_not_too_often(gate):
    g, rt, clock = gate
    assert not g.rearm("a")  # standing: nothing to re-arm (a re-arm used to re-ramp a walking robot)
    assert rt.rearms == 0
    g.estop("a")
    clock.advance(0.4)
    assert not g.rearm("a")  # the e-stop is too recent: the held pose may still be settling
    clock.advance(0.2)
    assert g.rearm("a") and rt.rearms == 1
    g.estop("a")
    clock.advance(0.6)
    assert not g.rearm("a")  # settled again, but a re-arm 0.6 s ago
    clock.advance(0.5)
    assert g.rearm("a") and rt.rearms == 2
    assert g.counters()["rejected"] == {"rearm_not_latched": 1, "rearm_unsettled": 1, "rearm_rate_limited": 1}


def test_an_estop_rearm_flood_ends_latched(gate):
    """Pairs at 2 kHz (issue 24: 3 falls in 7 trials) re-arm nothing: every e-stop restarts the wait."""
    g, rt, clock = gate
    for _ in range(4000):  # two seconds
        g.estop("a")
        clock.advance(0.00025)
        g.rearm("a")
        clock.advance(0.00025)
    assert rt.state.value == "estop" and rt.rearms == 0 and rt.estops == 4000
    assert g.counters()["rejected"] == {"rearm_unsettled": 4000}


def test_roles_with_credentials(gate):
    events = []
    clock = Clock()
    g = CommandGate(None, deadman_s=0.5, clock=clock, open_access=False, on_notice=events.append)
    rt = FakeRuntime()
    g.attach(rt)
    g.grant("op", OPERATOR)
    g.grant("eye", VIEWER)
    assert g.role("op") == OPERATOR and g.role("eye") == VIEWER and g.role("stranger") is None
    for who in ("eye", "stranger"):
        assert not g.velocity(who, v(0.1))
        g.estop(who)
        clock.advance(1.0)
        assert not g.rearm(who)
    assert rt.commands == [] and rt.estops == 0
    assert g.counters()["rejected"] == {"forbidden": 3, "unauthenticated": 3}
    assert len(events) == 6 and all(e.startswith("refused (") for e in events)  # one line each
    assert g.velocity("op", v(0.1))
    g.estop("op")
    assert rt.estops == 1
    g.release("op", forget=True)
    assert g.role("op") is None
    with pytest.raises(ValueError):
        g.grant("x", "admin")


def test_closed_gate_honours_only_estops(gate):
    g, rt, clock = gate
    rt.state.value = "estop"
    clock.advance(2.0)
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
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert (odom.pose.pose.position.x, odom.twist.twist.linear.x, odom.pose.covariance[0]) == (1.0, 0.1, 1e-4)
    tee.achieved(5_000_000_001, 0.2, -0.1)
    msg = ts.deserialize_cdr(sink.sent[-1][1], "geometry_msgs/msg/TwistStamped")
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert stamp - live.stamps.offset_ns == 5_000_000_001  # epoch: the caller's time plus the stream's offset
    assert msg.header.frame_id == "base_link"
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
    epoch = {t.header.stamp.sec * 10**9 + t.header.stamp.nanosec - live.stamps.offset_ns for t in tf}
    assert len(tf) == 12 and epoch == {8}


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


# -- every event, notice and counter of a scripted session (mutation testing, docs/testing.md) -----------
def test_a_scripted_session_logs_exactly_what_happened():
    clock = Clock()
    notices: list[str] = []
    g = CommandGate(None, deadman_s=0.5, clock=clock, on_notice=notices.append, open_access=False,
                    limits=(0.5, 1.0))
    assert g.limits == (0.5, 1.0) and g.deadman_ns == 500_000_000
    g.grant("op", OPERATOR)  # before the runtime: no event, but the role holds
    g.estop("op")  # before the runtime: applied on attach
    assert not g.velocity("op", v(0.1))
    rt = FakeRuntime()
    rt.state.value = "disarmed"
    g.attach(rt)
    assert rt.estops == 1
    g.grant("eye", VIEWER)
    clock.advance(1.0)
    assert not g.velocity("eye", v(0.1))  # a viewer
    assert not g.velocity("op", v(0.1))  # awaiting zero after the early e-stop
    assert g.velocity("op", v(0.0))
    assert g.velocity("op", v(0.2))
    clock.advance(0.5)  # exactly the dead-man time: still the owner's
    g.grant("b", OPERATOR)
    assert not g.velocity("b", v(0.1))
    clock.advance(0.001)
    assert g.velocity("b", v(0.0))  # now b takes over

    def bug():
        raise KeyError("x" * 100)

    assert not g.velocity("b", bug)
    rt.state.value = "walking"  # the fake's early e-stop left it "estop"; b has been walking it
    g.estop("b")
    clock.advance(0.5)  # exactly the settle time: accepted
    assert g.rearm("b")
    g.release("b")
    assert g.counters() == {"accepted": 3, "rejected": {"not_ready": 1, "estop_before_ready": 1, "forbidden": 1,
                                                        "awaiting_zero": 1, "busy": 1, "malformed": 1},
                            "estops": 2, "rearms": 1, "owner": None}
    assert rt.commands == [(0.0, 0.0, "remote:op"), (0.2, 0.0, "remote:op"), (0.0, 0.0, "remote:b"),
                           (0.0, 0.0, "stop")]
    assert rt.events == [
        ("remote_rejected", {"reason": "estop_before_ready", "source": "op",
                             "detail": "an e-stop came before the runtime was armed", "count": 1}),
        ("remote_auth", {"source": "eye", "role": "viewer"}),
        ("remote_rejected", {"reason": "forbidden", "source": "eye",
                             "detail": "a command needs the operator role (has viewer)", "count": 1}),
        ("remote_owner", {"source": "op", "previous": None}),
        ("remote_rejected", {"reason": "awaiting_zero", "source": "op",
                             "detail": "after an e-stop or re-arm, send a zero command first", "count": 1}),
        ("remote_auth", {"source": "b", "role": "operator"}),
        ("remote_rejected", {"reason": "busy", "source": "b", "detail": "op is commanding", "count": 1}),
        ("remote_owner", {"source": "b", "previous": "op"}),
        ("remote_rejected", {"reason": "malformed", "source": "b", "detail": "KeyError: '" + "x" * 79, "count": 1}),
        ("remote_estop", {"source": "b"}),
        ("remote_rearm", {"source": "b", "state": "estop"}),
        ("remote_owner", {"source": None, "previous": "b"}),
    ]
    assert notices == ["refused (forbidden) eye: a command needs the operator role (has viewer)",
                       "e-stop from b", "re-arm from b"]


def test_refusals_of_every_kind_name_their_source_and_reason():
    clock = Clock()
    g = CommandGate(None, deadman_s=0.5, clock=clock, open_access=False)
    assert not g.velocity("x", v(0.1))  # before the runtime, with no credential
    rt = FakeRuntime()
    g.attach(rt)
    g.grant("op", OPERATOR)
    g.estop("nobody")
    assert not g.rearm("nobody")
    g.estop("op")
    rt.state.value = "estop"
    assert not g.rearm("op")
    clock.advance(0.5)
    assert g.rearm("op")
    rt.state.value = "fault"  # a fault is re-armed as an e-stop is
    clock.advance(0.999)
    assert not g.rearm("op")
    clock.advance(0.001)
    assert g.rearm("op")
    assert not g.rearm("op")  # standing again: nothing to re-arm
    for _ in range(25):
        g.velocity("op", v(0.0))
    refused = [(info["reason"], info["source"], info["detail"]) for kind, info in rt.events
               if kind == "remote_rejected"]
    assert refused == [
        ("unauthenticated", "x", "a command needs the operator role (has no credential)"),  # noted before attach
        ("unauthenticated", "nobody", "an e-stop needs the operator role (has no credential)"),
        ("unauthenticated", "nobody", "a re-arm needs the operator role (has no credential)"),
        ("rearm_unsettled", "op", "an e-stop less than 0.5 s ago"),
        ("rearm_rate_limited", "op", "a re-arm less than 1 s ago"),
        ("rearm_not_latched", "op", "nothing to re-arm: the robot is standing"),
        ("rate_limited", "op", "more than 200 commands/s"),
        ("rate_limited", "op", "more than 200 commands/s"),
        ("rate_limited", "op", "more than 200 commands/s"),
        ("rate_limited", "op", "more than 200 commands/s"),
        ("rate_limited", "op", "more than 200 commands/s"),
    ][1:]
    assert g.counters()["rejected"] == {"unauthenticated": 3, "rearm_unsettled": 1, "rearm_rate_limited": 1,
                                        "rearm_not_latched": 1, "rate_limited": 5}
    assert rt.estops == 1 and g.counters()["estops"] == 1 and g.counters()["rearms"] == 2


def test_the_zero_command_threshold_is_the_runtimes_stop_epsilon(gate):
    g, rt, clock = gate
    g.estop("a")
    for cmd in ((2e-3, 0.0), (0.0, -2e-3)):
        assert not g.velocity("a", v(*cmd))
    assert g.velocity("a", v(1e-3, -1e-3))  # within stop_epsilon (1e-3): a zero
    assert g.velocity("a", v(0.1))


def test_the_bucket_refills_at_the_rate_and_is_per_source(gate):
    g, rt, clock = gate
    for _ in range(20):
        assert g.velocity("a", v(0.1))
    assert not g.velocity("a", v(0.1))
    clock.advance(0.5 / MAX_RATE_HZ)
    assert not g.velocity("a", v(0.1))  # half a token
    clock.advance(0.5 / MAX_RATE_HZ)
    assert g.velocity("a", v(0.1))
    assert not g.velocity("b", v(0.1))  # b has a full bucket: refused as busy (a owns), not rate-limited
    assert g.counters()["rejected"] == {"rate_limited": 2, "busy": 1}


def test_forgetting_a_source_forgets_its_role_and_bucket():
    clock = Clock()
    g = CommandGate(None, deadman_s=0.5, clock=clock, open_access=False)
    g.attach(FakeRuntime())
    g.grant("op", OPERATOR)
    for _ in range(20):
        g.velocity("op", v(0.1))
    g.release("op")
    assert g.role("op") == OPERATOR  # released, not forgotten
    g.release("op", forget=True)
    assert g.role("op") is None
    g.grant("op", OPERATOR)
    assert g.velocity("op", v(0.1))  # a fresh bucket


def test_security_refusals_are_lines_up_to_a_limit_and_details_are_bounded():
    from dyretkit.remote.gate import NOTICE_LIMIT_PER_KIND

    notices: list[str] = []
    g = CommandGate(FakeRuntime(), deadman_s=0.5, clock=Clock(), on_notice=notices.append, open_access=False)
    for i in range(NOTICE_LIMIT_PER_KIND + 2):
        g.reject(f"c{i}", "unauthorized", "x" * 300)
    assert len(notices) == NOTICE_LIMIT_PER_KIND
    assert notices[0] == "refused (unauthorized) c0: " + "x" * 120
    assert notices[-1] == f"refused (unauthorized) c{NOTICE_LIMIT_PER_KIND - 1}: " + "x" * 120 + \
        "; further ones are counted only"
    assert [info["detail"] for _, info in g.rt.events] == ["x" * 200] * (NOTICE_LIMIT_PER_KIND + 2)
    g.reject("front", "rate_limited", "batch", 5)  # the front's batches count as many
    assert g.counters()["rejected"] == {"unauthorized": NOTICE_LIMIT_PER_KIND + 2, "rate_limited": 5}
    assert len(notices) == NOTICE_LIMIT_PER_KIND  # not a security kind: no line


def test_events_carry_the_gates_clock():
    clock = Clock()
    stamped = []
    rt = FakeRuntime()
    rt.recorder = SimpleNamespace(event=lambda t, kind, info: stamped.append((t, kind)))
    g = CommandGate(rt, deadman_s=0.5, clock=clock)  # a runtime given at once is armed at once
    clock.advance(2.0)
    assert g.velocity("a", v(0.1))
    assert stamped == [(2_000_000_000, "remote_owner")]


def test_rearm_returns_what_happened_and_names_a_bus_refusal():
    clock = Clock()
    rt = FakeRuntime()
    g = CommandGate(rt, deadman_s=0.5, clock=clock)
    rt.state.value = "fault"  # latched by a fault, no e-stop ever: nothing to settle from
    assert g.rearm("a") is True

    def refuse(estops_seen=None):
        raise OSError("bus off")

    rt.rearm = refuse
    rt.state.value = "fault"
    clock.advance(1.0)
    assert g.rearm("a") is False
    assert rt.events[-1] == ("remote_rejected", {"reason": "rearm_failed", "source": "a",
                                                 "detail": "OSError: bus off", "count": 1})
    clock.advance(1.0)
    g.close()
    assert g.rearm("a") is False and g.counters()["rejected"] == {"rearm_failed": 1}


def test_a_decoders_refusal_names_its_source(gate):
    g, rt, _ = gate

    def bad():
        raise BadMessage("non_finite", "nan")

    g.velocity("src", bad)
    assert rt.events == [("remote_rejected", {"reason": "non_finite", "source": "src", "detail": "nan", "count": 1})]
    g.release("never-seen", forget=True)  # forgetting a source never seen is not an error


def test_idle_sources_are_forgotten_past_ten_thousand():
    """The rate buckets are bounded: past 10 000 sources, those idle for 10 s or more go."""
    clock = Clock()
    g = CommandGate(FakeRuntime(), deadman_s=0.5, clock=clock)
    for i in range(4000):
        g.velocity(f"a{i}", v(0.0))
    clock.advance(0.5)
    for i in range(1000):
        g.velocity(f"c{i}", v(0.0))
    clock.advance(0.5)
    for i in range(5000):
        g.velocity(f"b{i}", v(0.0))
    clock.advance(9.5)  # a: 10.5 s idle, c: exactly 10 s, b: 9.5 s
    g.velocity("x", v(0.0))
    assert len(g._bucket) == 10_001  # 10 000 was not past the bound
    g.velocity("y", v(0.0))
    assert set(g._bucket) == {f"b{i}" for i in range(5000)} | {"x", "y"}


def test_an_estop_reaching_the_runtime_while_a_rearm_is_judged_is_not_cleared_by_it():
    """Second review of decision 0032: the gate judged a re-arm (latched, settled), released its lock, then
    re-armed the runtime; an e-stop from another operator reaching the runtime in between (the gate passes
    an e-stop on before its bookkeeping) was cleared by that re-arm, and the robot armed. A real runtime on
    the loopback robot; the other e-stop is made to land exactly there."""
    from remote_inproc import shipped

    from dyretkit.bus.loopback import LoopbackBus
    from dyretkit.record.null import NullRecorder
    from dyretkit.runtime import Runtime, RuntimeConfig, State

    class OtherOperator(NullRecorder):
        """The gate's `remote_rearm` event is written between its checks and the runtime's re-arm."""

        def event(self, t_ns, kind, info):
            if kind == "remote_rearm":
                rt.estop()  # what `CommandGate.estop` does first, for another source

    rt = Runtime(shipped(), LoopbackBus(control_period_s=0.01), RuntimeConfig(rate_hz=100.0),
                 recorder=OtherOperator())
    clock = Clock()
    try:
        rt.open()
        rt.arm()
        for _ in range(5):
            rt.step()
        g = CommandGate(rt, deadman_s=0.5, clock=clock)
        g.estop("a")
        clock.advance(2.0)
        assert g.rearm("b") is False  # the e-stop that landed as it was judged holds
        assert rt.state == State.ESTOP and g.rearms == 0
        assert g.counters()["rejected"] == {"rearm_failed": 1}
        clock.advance(2.0)
        rt.recorder = NullRecorder()
        assert g.rearm("b") is True and rt.state == State.ARMING  # asked for after it: taken
    finally:
        rt.close()


def test_an_estop_flood_is_one_event_and_one_line_and_every_estop_reaches_the_runtime():
    """Decision 0036: each e-stop was an event (run.mcap, /events to every viewer) and a line on the terminal,
    so an operator's (or, without credentials, any local client's) e-stop flood wrote 10 kHz of both. A repeat
    while latched is counted only; every one still reaches the runtime at once."""
    notices: list[str] = []
    g = CommandGate(None, deadman_s=0.5, clock=Clock(), on_notice=notices.append)
    rt = FakeRuntime()
    g.attach(rt)
    for _ in range(50):
        g.estop("a")
    assert rt.estops == 50 and g.counters()["estops"] == 50
    assert [k for k, _ in rt.events] == ["remote_estop"] and notices == ["e-stop from a"]
