"""Selection, setpoints, loopback, control loop, scripts, the scripted run and `dyret run`."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_runtime_support import SpyLoopback, library

from dyretkit.bus.base import JointCommand
from dyretkit.bus.loopback import LoopbackBus
from dyretkit.cli import main
from dyretkit.clock import now_ns
from dyretkit.errors import UserError
from dyretkit.gait.spline import setpoints
from dyretkit.library.primitive import Primitive, PrimitiveLibrary
from dyretkit.robot import load_meta
from dyretkit.runtime import Runtime, RuntimeConfig, Selector, State
from dyretkit.runtime.loop import ControlLoop
from dyretkit.runtime.report import SEGMENT_KEYS, json_report
from dyretkit.runtime.runtime import play
from dyretkit.runtime.safety import CLAMP_KINDS
from dyretkit.runtime.script import load_script, parse_script
from dyretkit.runtime.setpoints import GaitGenerator, primitive_source

META = load_meta()
RANGES = {"turn_rate": (-1.0, 1.0), "speed": (-0.3, 0.3)}


def _prim(i, turn, speed, fitness=1.0, period=1.0, amp=0.1):
    p = np.zeros((5, 12))
    p[0], p[2], p[3], p[4] = amp, 0.25, META.rest_pose, period
    p[1] = np.repeat([0.0, 0.75, 0.5, 0.25], 3)
    return Primitive(f"p{i}", p, turn, speed, fitness, fitness - 10, "complex")


def _lib(points, fitness=None):
    fitness = fitness or [1.0] * len(points)
    return PrimitiveLibrary("t", "0.0.1", [_prim(i, t, s, f) for i, ((t, s), f) in
                                           enumerate(zip(points, fitness, strict=True))], dict(RANGES))


# -- selection ---------------------------------------------------------------------------------------
@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-0.3, 0.3)), min_size=1, max_size=30, unique=True),
       st.floats(-1, 1), st.floats(-0.3, 0.3))
def test_selection_is_the_nearest_in_normalised_space(points, turn, speed):
    sel = Selector(_lib(points), tie_tolerance=0.0, hysteresis=0.0).select(speed, turn)
    d = np.hypot((np.array(points)[:, 0] - turn) / 2.0, (np.array(points)[:, 1] - speed) / 0.6)
    assert d[sel.index] == pytest.approx(d.min(), abs=1e-12)


def test_fitness_breaks_ties_among_the_nearest():
    lib = _lib([(0.0, 0.1), (0.005, 0.1), (0.5, 0.1)], fitness=[10.0, 10.08, 10.09])
    assert Selector(lib, tie_tolerance=0.01).select(0.1, 0.0).primitive.id == "p1"
    assert Selector(lib, tie_tolerance=0.0).select(0.1, 0.0).primitive.id == "p0"


def test_hysteresis_stops_chatter_between_neighbours():
    lib = _lib([(0.0, 0.0), (0.0, 0.03)])  # 0.05 normalised apart; a noisy command sits in between
    rng = np.random.default_rng(1)
    noisy = 0.015 + rng.normal(0, 0.002, 500)  # jitter of 2 mm/s around the midpoint
    switches = {}
    for h in (0.0, 0.025):
        sel = Selector(lib, hysteresis=h, tie_tolerance=0.0)
        ids = [sel.select(v, 0.0).index for v in noisy]
        switches[h] = int(np.count_nonzero(np.diff(ids)))
    assert switches[0.0] > 50 and switches[0.025] == 0


def test_would_pick_is_the_pick_and_leaves_the_selector_as_it_was():
    """`Selector.would_pick` (the closed loop's gait, asked for under adaptation's anchor) answers what
    `select_normalised` would, hysteresis included, and moves neither the current gait nor the saturation
    episode: the next real pick is the one it would have been without the question."""
    lib = _lib([(0.0, 0.0), (0.0, 0.03)])
    asked, plain = Selector(lib, tie_tolerance=0.0), Selector(lib, tie_tolerance=0.0)
    rng = np.random.default_rng(2)
    for z in rng.uniform(-0.2, 1.2, (300, 2)):
        q = rng.uniform(-0.2, 1.2, 2)
        before = (asked.current, asked._saturated)
        peek = asked.would_pick(q)
        assert (asked.current, asked._saturated) == before
        twin = Selector(lib, tie_tolerance=0.0)
        twin.current, twin._saturated = before
        assert peek == twin.select_normalised(q).index
        a, b = asked.select_normalised(z), plain.select_normalised(z)
        assert (a.index, a.saturated, a.newly_saturated) == (b.index, b.saturated, b.newly_saturated)


def test_unreachable_command_saturates_and_says_so_once():
    notices = []
    lib = _lib([(0.0, 0.05), (0.2, 0.05)])
    rt = Runtime(lib, LoopbackBus(), RuntimeConfig(), on_notice=notices.append)
    with rt:
        for _ in range(250):
            rt.command(5.0, 0.0)  # 5 m/s: far outside the box
            rt.step()
        assert len(notices) == 1 and "beyond what library" in notices[0]
        assert rt.current_primitive in ("p0", "p1")
        assert rt.segments[-1].saturated
    assert rt.events["saturated"] == 1


# -- setpoints ---------------------------------------------------------------------------------------
def test_switch_keeps_phase_and_does_not_jump():
    a, b = _prim(0, 0, 0, amp=0.1, period=1.0), _prim(1, 0, 0, amp=0.3, period=2.0)
    g = GaitGenerator(primitive_source(a))
    for _ in range(37):
        g.advance(0.01)
    phase = g.phase
    before = g.output()
    g.fade_to(primitive_source(b), 0.5)
    np.testing.assert_array_equal(g.output(), before)  # the fade starts from exactly what was output
    for _ in range(50):
        g.advance(0.01)
    assert not g.fading
    # b now runs alone at the phase fraction the clock carried on with, at b's own period
    np.testing.assert_allclose(g.output(), setpoints(b.params, g.phase * 2.0))
    assert 0.37 < phase < 0.38 and g.phase == pytest.approx((phase + 0.5 / 1.5 * 0 + sum(
        0.01 / (1.0 * (1 - k / 50) + 2.0 * (k / 50)) for k in range(50))) % 1.0, abs=1e-9)


def test_the_mix_in_plain_floats_is_the_mix_of_the_sources_arrays():
    """The tick sums the mix in plain floats (`Source.values`); it is the numpy sum of the sources' arrays
    (`Source.at`) bit for bit, through fades of three and four sources, with levelled offsets, poses, and
    bad parameters (NaN, infinite, zero and subnormal periods, duty 0 and 1)."""
    import warnings

    from dyretkit.runtime.setpoints import pose_source, row_max

    def by_arrays(g):
        (w0, s0), *rest = g.weights()
        out = w0 * s0.at(g.phase)
        for w, s in rest:
            out = out + w * s.at(g.phase)
        return out

    def same(a, b):
        return np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))

    rng = np.random.default_rng(4)
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, 5e-324]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's own inf/nan on the bad values
        for k in range(300):
            prims = []
            for j in range(3):
                p = _prim(j, 0, 0, amp=float(rng.uniform(0, 0.3)), period=float(rng.uniform(0.5, 2)))
                p.params[1:3] = rng.uniform(0, 1, (2, 12))
                if (k + j) % 4 == 0:
                    p.params[rng.integers(5), rng.integers(12)] = special[(k + j) % len(special)]
                if k % 9 == 0:
                    p.params[2, rng.integers(12)] = float(k % 2)
                prims.append(p)
            offset = None if k % 2 else rng.normal(size=12) * 0.01
            g = GaitGenerator(pose_source(rng.normal(size=12), "measured"))
            for p in prims:
                g.fade_to(primitive_source(p, offset), 0.2)
                for _ in range(int(rng.integers(1, 15))):
                    try:
                        g.advance(0.01)
                    except (ArithmeticError, ZeroDivisionError):  # a bad period stops the clock: move it
                        g.phase = float(rng.uniform(0.0, 1.0))
                    assert same(g.output(), by_arrays(g))
                    for _w, src in g.weights():
                        assert same(np.array(src.values(g.phase)), src.at(g.phase))
                assert np.array_equal(row_max(p.params[4].tolist()), p.params[4].max(), equal_nan=True)
            g.fade_to(pose_source(np.zeros(12), "rest"), 0.1)
            assert same(g.output(), by_arrays(g))


def test_a_primitive_changed_in_place_is_read_afresh_the_next_tick():
    """The tick keeps each gait's parameters as floats by their contents: a value changed in place (a
    resealed library, a bad write) is what the very next reading gives, setpoints and period alike."""
    p = _prim(0, 0, 0, amp=0.2, period=1.0)
    src = primitive_source(p)
    g = GaitGenerator(src)
    g.phase = 0.3
    before, period = src.read(0.3)
    assert before == src.at(0.3).tolist() and period == 1.0
    p.params[0, 3] = 0.05  # an amplitude
    p.params[4, 7] = 1.25  # the slowest joint's period: the gait's period
    after, period = src.read(0.3)
    assert after == src.at(0.3).tolist() and after != before and period == 1.25
    assert g.output().tolist() == after and g.period() == 1.25
    p.params[2, 5] = 1.0  # a duty of 1: no columns, one_of_rows's guard
    assert src.read(0.3)[0] == src.at(0.3).tolist()


def test_the_tick_plan_is_asked_afresh_when_its_mode_or_input_changes():
    """The tick reuses its last plan while the mode and the tick's input are the same: a walk asks the same
    question every tick. A new input in the same mode (a stop command, a timeout) and a new mode with the
    same input (the start ramp's end) each get their own plan the very tick they happen."""
    rt = Runtime(library(), LoopbackBus(), RuntimeConfig(ramp_s=0.2, blend_s=0.2, command_timeout_s=0.1))
    with rt:
        states = []
        for _ in range(150):
            rt.command(0.05, 0.0)
            rt.step()
            states.append(rt.state)
        assert State.STARTING in states and states[-1] == State.WALKING  # the ramp's end took the new mode
        reused = rt._plan
        rt.command(0.05, 0.0)
        rt.step()
        assert rt._plan is reused  # walking on: the same plan
        rt.command(0.0, 0.0)
        rt.step()
        assert rt.state == State.STOPPING and rt.sm.reason == "stop command"  # same mode, new input
        for _ in range(100):
            rt.command(0.05, 0.0)
            rt.step()
        assert rt.state == State.WALKING
        for _ in range(12):  # no command: the dead-man's timeout, on the tick it fires
            rt.step()
        assert rt.state == State.STOPPING and rt.sm.reason == "command timeout"


def test_the_gait_clock_after_an_output_is_the_clock_read_afresh():
    """`advance` right after `output` takes the periods that output's reading of the parameters gave; the
    clock is the one that reads every primitive's period afresh, bit for bit, through fades of three
    sources, poses, levelled offsets and bad periods (NaN, infinite, zero, subnormal: the same error)."""
    import warnings

    from dyretkit.runtime.setpoints import pose_source

    rng = np.random.default_rng(5)
    special = [np.nan, np.inf, 0.0, -0.0, 5e-324, 1e300]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(200):
            prims = [_prim(j, 0, 0, amp=0.1, period=float(rng.uniform(0.5, 2))) for j in range(3)]
            if k % 3 == 0:
                prims[k % 3].params[4, rng.integers(12)] = special[k % len(special)]
            offset = None if k % 2 else rng.normal(size=12) * 0.01
            start = rng.normal(size=12)
            read, fresh = GaitGenerator(pose_source(start, "measured")), GaitGenerator(pose_source(start, "m"))
            for p in prims:
                for g in (read, fresh):
                    g.fade_to(primitive_source(p, offset), 0.2)
                for _ in range(int(rng.integers(1, 12))):
                    read.output()  # `fresh` is never output: its clock reads the periods itself
                    outcome = []
                    for g in (read, fresh):
                        try:
                            g.advance(0.01)
                            outcome.append(g.phase)
                        except (ArithmeticError, ZeroDivisionError) as exc:
                            outcome.append(type(exc))
                            g.phase = 0.25
                    assert outcome[0] == outcome[1] or (outcome[0] != outcome[0] and outcome[1] != outcome[1])
                    assert read.phase == fresh.phase


def test_start_ramps_from_measured_pose_and_stop_ramps_to_rest():
    import mujoco

    bus = SpyLoopback()
    bus.open()
    d = bus.robot.data
    d.qpos[7:19] += 0.15  # the robot is not at rest when armed
    d.ctrl[:] = d.qpos[7:19]
    mujoco.mj_forward(bus.robot.model, d)
    pose = d.qpos[7:19].copy()
    rt = Runtime(library(), bus, RuntimeConfig())
    with rt:
        rt.step()
        np.testing.assert_allclose(bus.sent[0], pose, atol=0.2 * STEP_MAX)  # starts where the robot is
        rt.spin(1.2)
        assert np.abs(bus.sent[-1] - META.rest_pose).max() < 1e-9
        assert rt.state == State.STANDING
        for _ in range(300):
            rt.command(0.05, 0.0)
            rt.step()
        assert rt.state == State.WALKING
        for _ in range(int(rt.cfg.ramp_s * 100) + 2):
            rt.stop()
            rt.step()
        assert rt.state == State.STANDING
        np.testing.assert_allclose(bus.sent[-1], META.rest_pose, atol=1e-9)


STEP_MAX = float(np.max(META.velocity_limit) * 0.01)


# -- loopback ----------------------------------------------------------------------------------------
def test_loopback_lockstep_steps_one_period_per_send():
    bus = LoopbackBus(control_period_s=0.01)
    with bus:
        t0 = bus.receive().t_ns
        for k in range(5):
            bus.send(JointCommand(0, META.rest_pose, k))
        assert bus.receive().t_ns - t0 == 50_000_000
        b = bus.body()
        assert b.position.shape == (3,) and abs(np.linalg.norm(b.quaternion) - 1) < 1e-9


def test_loopback_estop_holds_targets_until_arm():
    bus = LoopbackBus()
    with bus:
        bus.estop()
        q = META.rest_pose + 0.2
        bus.send(JointCommand(0, q, 0))
        np.testing.assert_allclose(bus.robot.data.ctrl, META.rest_pose)
        bus.arm()
        bus.send(JointCommand(0, q, 1))
        np.testing.assert_allclose(bus.robot.data.ctrl, q)


@pytest.mark.realtime
def test_loopback_realtime_never_runs_ahead_of_the_clock():
    bus = LoopbackBus(realtime=True)
    assert not bus.lockstep
    with bus:
        t_open = now_ns()
        for k in range(20):
            bus.send(JointCommand(0, META.rest_pose, k))
            time.sleep(0.002)
            assert bus.receive().t_ns <= now_ns() - t_open + bus.robot.timestep * 1e9 * 2
        assert bus.receive().t_ns > 0


# -- control loop ------------------------------------------------------------------------------------
class ScriptedClock:
    """Monotonic nanoseconds that move only when the code under test reads, sleeps or stalls: the
    real-time loop's skip logic is checked on exact times, whatever the load on the test machine."""

    def __init__(self, start_ns: int = 5_000_000_000):
        self.t = start_ns

    def now(self) -> int:
        self.t += 1_000  # every read costs a microsecond, so the loop's spin-wait terminates
        return self.t

    def sleep(self, s: float) -> None:
        self.t += int(s * 1e9)


def test_stalled_tick_skips_deadlines_instead_of_bursting():
    clock = ScriptedClock()
    calls = []

    def tick(t_ns, dt):
        calls.append((t_ns, dt))
        if len(calls) == 3:
            clock.sleep(0.045)  # a stall of more than four periods, inside the third tick
        return 0

    loop = ControlLoop(tick, 10_000_000, lockstep=False, clock=clock.now, sleep=clock.sleep)
    t0 = clock.t
    assert loop.run(15) == 12
    rel_ms = [(t - t0) / 1e6 for t, _ in calls]
    # the stall (20 -> 65 ms) covers the deadlines at 30, 40 and 50 ms: skipped, one tick at ~65 ms
    assert loop.stats.skipped == 3 and loop.stats.ticks == 12
    assert [round(r) for r in rel_ms[:4]] == [0, 10, 20, 65]
    assert [round(r) for r in rel_ms[4:]] == [70, 80, 90, 100, 110, 120, 130, 140]  # back on the grid
    assert np.diff(rel_ms).min() > 4.9  # never a burst: the late tick took the 60 ms slot, next is 70
    assert calls[3][1] == pytest.approx(0.04)  # the gait clock was told how much time passed
    assert all(dt == pytest.approx(0.01) for _, dt in calls[4:])
    assert loop.stats.overruns == 2  # the stalled tick itself, and the late one after it


def test_a_stall_past_the_last_deadline_ends_the_run_without_replaying():
    clock = ScriptedClock()
    calls = []

    def tick(t_ns, dt):
        calls.append(t_ns)
        if len(calls) == 2:
            clock.sleep(1.0)  # longer than all the remaining deadlines
        return 0

    loop = ControlLoop(tick, 10_000_000, lockstep=False, clock=clock.now, sleep=clock.sleep)
    assert loop.run(10) == 3  # first, second, one late tick for the last deadline
    assert loop.stats.ticks + loop.stats.skipped == 10


# -- scripts -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("doc, msg", [
    ([{"t": 0, "speed": 0.1, "turnrate": 0}], "entry 0: unknown key"),
    ([{"t": 0, "speed": "fast"}], r"entry 0: speed: expected a finite number in \[-1e\+06, 1e\+06\], got fast"),
    ([{"t": 0}, {"t": 2}, {"t": 1}], "entry 2: times must increase"),
    ([{"speed": 0.1}], "entry 0: missing 't'"),
    ({"commands": [{"t": 0}], "loop": True}, "unknown top-level key"),
    ([{"t": 0, "speed": float("nan")}], "entry 0: speed: expected a finite number in .*, got nan"),
    ([], "non-empty list"),
    ([{"t": 0, "speed": 10**400}], "entry 0: speed: expected a finite number in .*, got <an integer of 1329 bits>"),
])
def test_script_errors_name_file_and_entry(tmp_path, doc, msg):
    import yaml

    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(UserError, match=msg) as e:
        load_script(f)
    assert str(f) in str(e.value) and "\n" not in str(e.value)
    assert main(["run", "--script", str(f), "--library", str(tmp_path)]) == 2


def test_demo_script_is_straight_left_right_faster_stop():
    sc = load_script("sim/scripts/demo.yaml")
    assert [s.label for s in sc.steps] == ["straight", "left", "right", "faster", "stop"]
    assert sc.steps[1].turn_rate > 0 > sc.steps[2].turn_rate and sc.steps[3].speed > sc.steps[0].speed
    assert sc.steps[4].speed == sc.steps[4].turn_rate == 0.0
    assert sc.at(10.5).label == "left" and sc.at(9.9).label == "straight" and sc.end == 50


# -- the scripted run --------------------------------------------------------------------------------
def test_scripted_run_tracks_commands_without_a_fall():
    """The demo timeline on the in-memory library (the shipped library: test_runtime_shipped.py)."""
    rep = play(library(), SpyLoopback(), load_script("sim/scripts/demo.yaml"), RuntimeConfig())
    doc = json.loads(json.dumps(json_report(rep)))
    assert doc["falls"] == 0
    segs = doc["segments"]
    assert [s["label"] for s in segs] == ["straight", "left", "right", "faster", "stop"]
    for s in segs:
        assert all(isinstance(s[k], float) for k in SEGMENT_KEYS)
        assert abs(s["achieved_speed"] - s["commanded_speed"]) < 0.04, s
        assert abs(s["achieved_turn_rate"] - s["commanded_turn_rate"]) < 0.2, s
    assert segs[1]["achieved_turn_rate"] > 0.1 and segs[2]["achieved_turn_rate"] < -0.1  # left is left
    assert abs(segs[4]["achieved_speed"]) < 0.01  # stopped
    assert doc["final_state"] == "standing"
    assert doc["switches"] >= 3
    # every kind is reported; a library inside the joint limits never needs the limit clamp or NaN guard
    assert sorted(doc["clamps"]) == sorted(CLAMP_KINDS)
    assert doc["clamps"]["nonfinite"] == 0 and doc["clamps"]["joint_limit"] == 0


def test_dyret_run_reports_a_missing_library_in_one_line(tmp_path, capsys):
    assert main(["run", "--library", str(tmp_path / "nope"), "--speed", "0.1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dyret: error:") and "nope" in err and "\n" not in err


def test_run_is_recorded_to_mcap_when_asked(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from dyretkit.record import Recorder as RecordRecorder
    from dyretkit.runtime.recording import Recorder

    assert Recorder is RecordRecorder, "the runtime must log through dyretkit.record, not its no-op fallback"
    sc = parse_script([{"t": 0, "speed": 0.05}, {"t": 1.5, "speed": 0.0}])
    rec = Recorder(tmp_path, metadata={"test": "runtime"})
    try:
        rep = play(library(), LoopbackBus(), sc, RuntimeConfig(), recorder=rec)
    finally:
        rec.close()
    counts: dict[str, int] = {}
    switches = []
    with open(tmp_path / "run.mcap", "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/primitive/switch":
                switches.append(json.loads(msg.data))
    ticks = rep["loop"]["ticks"]
    assert counts["/joint_setpoints"] >= ticks and counts["/joint_states"] >= ticks
    assert counts["/command"] >= int(sc.end * 100) and counts["/loop_timing"] >= ticks
    assert counts["/events"] >= 4  # state changes at least
    assert switches and switches[0]["to"] in {p.id for p in library().primitives}


@pytest.mark.realtime
def test_realtime_loopback_run_keeps_the_same_guarantees():
    """Wall-clock mode: the loop sleeps to deadlines and the physics follows the clock. No timing is
    asserted; what must hold is the same as in lockstep: limits, rate, and the state machine's path."""
    bus = SpyLoopback(realtime=True)
    rt = Runtime(library(), bus, RuntimeConfig(ramp_s=0.2, blend_s=0.2))
    assert not bus.lockstep
    with rt:
        rt.spin(0.3)
        assert rt.state == State.STANDING
        rt.command(0.05, 0.0)
        rt.spin(0.1, before=lambda t: rt.command(0.05, 0.0))
        assert rt.state in (State.STARTING, State.WALKING)
        stats = rt.loop.stats
        assert stats.ticks + stats.skipped == 40  # every deadline was either run or skipped, none twice
    sent = np.array(bus.sent)
    assert np.all(np.abs(np.diff(sent, axis=0)) <= STEP_MAX + 1e-9)
    assert bus.counters["physics_steps"] > 0


def test_lockstep_runs_are_repeatable():
    sc = parse_script([{"t": 0, "speed": 0.05, "turn_rate": 0.2}])
    a, b = (play(library(), LoopbackBus(), parse_script([{"t": 0, "speed": 0.05, "turn_rate": 0.2}]),
                 RuntimeConfig()) for _ in range(2))
    assert sc.end == 5.0
    assert a["segments"][0]["achieved_turn_rate"] == b["segments"][0]["achieved_turn_rate"]
    assert a["segments"][0]["primitives"] == b["segments"][0]["primitives"]


def test_config_is_validated():
    with pytest.raises(UserError, match="rate_hz"):
        RuntimeConfig(rate_hz=0).validate()
    with pytest.raises(UserError, match="settle_s"):
        RuntimeConfig(settle_s=float("nan")).validate()
    assert main(["run", "--rate", "-5", "--speed", "0.1", "--quiet"]) == 2


@pytest.mark.realtime
def test_background_loop_takes_commands_and_estop_from_another_thread():
    bus = SpyLoopback(realtime=True)
    rt = Runtime(library(), bus, RuntimeConfig(ramp_s=0.2))
    rt.open()
    rt.arm()
    rt.start()
    try:
        deadline = time.monotonic() + 5.0
        while rt.state != State.STANDING and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(20):
            rt.command(0.05, 0.0)
            time.sleep(0.01)
        assert rt.state in (State.STARTING, State.WALKING)
        rt.estop()
        n = len(bus.sent)
        time.sleep(0.1)
    finally:
        rt.stop_background()
    assert rt.state == State.ESTOP
    after = np.array(bus.sent[n:])
    assert len(after) > 0 and np.all(after == after[0])  # held: nothing moves after the e-stop
    rt.close()


@pytest.mark.parametrize("shipped", [False, True])
def test_a_held_target_picks_what_a_fresh_search_would(shipped):
    """The selector remembers its last pick by its inputs (the clipped target and the current primitive):
    over targets held, changed, repeated after a change, outside the box and after resets, every Selection
    is the one a search from scratch gives (the shipped library selects by cost, the test one by distance)."""
    from dyretkit.library.loader import default_library_dir, load_library

    lib = load_library(default_library_dir()) if shipped else library()
    memo, fresh = Selector(lib), Selector(lib)
    rng = np.random.default_rng(2)
    targets = [rng.uniform(-0.2, 1.2, 2) for _ in range(12)]
    z = targets[0]
    for k in range(400):
        if k % 5 == 0:  # held for five ticks, then another (often one seen before)
            z = targets[int(rng.integers(len(targets)))]
        if k % 97 == 0:
            memo.reset()
            fresh.reset()
        fresh._memo = None  # a search every call
        a, b = memo.select_normalised(z.copy()), fresh.select_normalised(z.copy())
        assert (a.index, a.distance, a.saturated, a.newly_saturated) == (
            b.index, b.distance, b.saturated, b.newly_saturated)
        assert memo.current == fresh.current
    assert memo.library.has_spread == shipped
