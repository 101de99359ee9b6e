"""Levelling (issue 13, docs/decisions/0014-level-the-robot-before-walking.md): a robot with a leg at another length is levelled
while it stands, the heights carry every gait, they persist in the adaptation file, and nothing the
levelling reads can move a leg beyond its bound."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from dyretkit.cli import main
from dyretkit.lab.scenario import load_scenario, loopback_bus
from dyretkit.library.loader import default_library_dir, load_library
from dyretkit.runtime import RuntimeConfig
from dyretkit.runtime.adaptation import Adaptation
from dyretkit.runtime.runtime import Runtime
from dyretkit.runtime.selection import Selector
from dyretkit.runtime.stance import (
    CONVERGED_MM,
    MAX_HEIGHT_MM,
    MAX_READINGS,
    MAX_STEP_MM,
    Kinematics,
    Leveller,
    stance_model,
)
from dyretkit.runtime.state import State


@pytest.fixture(scope="module")
def lib():
    return load_library(default_library_dir())


@pytest.fixture(autouse=True)
def _measured_afresh():
    """Each test measures the levelling data itself (0.4 s), so a test sees what the code computes now,
    not a value cached by an earlier test (mutation testing forks after one run has filled the cache)."""
    stance_model.cache_clear()


def _stand(lib, scenario, seconds=6.0, adaptation=None, **cfg):
    sc = None if scenario == "nominal" else load_scenario(scenario)
    rt = Runtime(lib, loopback_bus(sc), RuntimeConfig(adapt=True, **cfg), adaptation=adaptation)
    with rt:
        rt.spin(seconds)
    return rt


def test_the_height_map_moves_each_foot_straight_down():
    """A leg's height is a foot moved along the vertical at the rest pose (x and y kept): what the
    correction means physically, checked on the model's own kinematics."""
    kin = Kinematics()
    model = stance_model()
    d = mujoco.MjData(kin.model)
    feet = [mujoco.mj_name2id(kin.model, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in kin.meta.legs]

    def feet_at(q):
        d.qpos[:] = kin.model.qpos0
        d.qpos[7:19] = q
        mujoco.mj_kinematics(kin.model, d)
        return d.geom_xpos[feet].copy()

    rest = feet_at(kin.meta.rest_pose)
    for i in range(len(kin.meta.legs)):
        h = np.zeros(len(kin.meta.legs))
        h[i] = 10.0
        moved = feet_at(kin.meta.rest_pose + model.offsets(h)) - rest
        assert moved[i, 2] == pytest.approx(-0.010, abs=0.0015)  # 10 mm further from the hip
        # x kept; y moves a little: the abducted leg (j0 at its rest offset) lowers its foot in its own plane
        assert abs(moved[i, 0]) < 0.0015 and abs(moved[i, 1]) < 0.0025
        assert np.all(np.delete(moved, i, axis=0) == 0.0)  # the other legs stay where they were


def test_the_nominal_robot_stands_level_and_walks_unchanged(lib):
    """The nominal robot reads the nominal readings: one reading, no correction, and the rest pose and
    gaits are the model's own."""
    rt = _stand(lib, "nominal", 3.0)
    lv = rt.leveller
    assert lv is not None and lv.known and lv.readings == 1
    assert np.all(lv.heights == 0.0)
    assert np.array_equal(rt.rest, rt.meta.rest_pose)


def test_a_short_leg_is_found_from_standing_and_levelled(lib):
    """The short-leg robot (front-right tibia 20 mm short): the front-right leg is lengthened by most of
    it and the other three shortened (the mean height changes nothing levelling can read), and the
    readings come back to the nominal robot's."""
    rt = _stand(lib, "short-leg", 8.0)
    lv = rt.leveller
    assert lv.known and 2 <= lv.readings < MAX_READINGS
    h = dict(zip(lv.model.legs, lv.heights, strict=True))
    assert 10.0 < h["fr"] - np.mean([h["fl"], h["bl"], h["br"]]) < 22.0
    assert all(h[leg] < 0 for leg in ("fl", "bl", "br"))
    # levelled: tilt and twist as the nominal robot reads them
    js, body = rt.bus.robot.joint_state(), rt.bus.robot.body_state()
    reading = lv.kin.reading(js.position, js.effort, body.quaternion)
    assert np.all(np.abs(reading - lv.model.nominal) < [0.3, 0.3, 8.0]), reading
    assert np.allclose(rt.rest, rt.meta.rest_pose + lv.offsets())
    assert rt.report()["stance"]["known"] is True


def test_a_walk_waits_for_levelling_then_every_gait_carries_it(lib):
    """A command given at once is held while the robot levels (it stands, the dead-man still counts),
    then it walks, and the setpoints of the gait it walks are the gait's own plus the heights' offsets."""
    sc = load_scenario("short-leg")
    rt = Runtime(lib, loopback_bus(sc), RuntimeConfig(adapt=True))
    states = []
    with rt:
        for _ in range(900):
            rt.command(0.05, 0.0)
            rt.step()
            states.append((rt.sm.state, rt.leveller.pending))
        assert rt.sm.state == State.WALKING and rt.falls == 0
        src = rt.gen.target
        phase = rt.gen.phase
    walking_at = next(k for k, (s, _) in enumerate(states) if s in (State.STARTING, State.WALKING))
    assert not states[walking_at][1]  # never on a gait before levelling is done
    assert walking_at > 150  # the arming ramp and at least two readings of standing
    assert src.primitive is not None and np.array_equal(src.offset, rt.leveller.offsets())
    from dyretkit.gait.spline import setpoints
    expected = setpoints(src.primitive.params, phase * float(np.max(src.primitive.params[4])))
    assert np.allclose(src.at(phase) - expected, rt.leveller.offsets())


def test_levelling_is_part_of_adaptation_and_can_be_turned_off(lib):
    rt = Runtime(lib, loopback_bus(load_scenario("short-leg")), RuntimeConfig(adapt=True, level=False))
    assert rt.leveller is None and rt.report()["stance"] is None
    assert Runtime(lib, loopback_bus(), RuntimeConfig()).leveller is None  # open loop: as evolved
    assert Runtime(lib, loopback_bus(), RuntimeConfig(closed_loop=True)).leveller is None


def _ticks_to_walk(rt, limit=1000) -> int:
    ticks = 0
    with rt:
        while rt.sm.state not in (State.STARTING, State.WALKING) and ticks < limit:
            rt.command(0.05, 0.0)
            rt.step()
            ticks += 1
    return ticks


def test_the_heights_persist_and_a_loaded_stance_is_confirmed_by_one_reading(lib, tmp_path):
    """Saved with what adaptation learned; a second run starts from them, and one reading confirms them
    (issue 24: a loaded stance is a starting point the robot verifies, never a command)."""
    first = _stand(lib, "short-leg", 8.0)
    assert first.leveller.readings >= 3  # the short leg takes three readings from scratch
    path = tmp_path / "robot.json"
    first.adaptation.save(path)
    doc = json.loads(path.read_text())
    assert doc["format_version"] == 4
    saved = doc["stance"]["leg_height_mm"]
    assert saved["fr"] == pytest.approx(first.leveller.heights[1], abs=1e-3)
    a = Adaptation.for_selector(Selector(lib))
    a.load(path)
    rt = Runtime(lib, loopback_bus(load_scenario("short-leg")), RuntimeConfig(adapt=True), adaptation=a)
    assert rt.leveller.verifying and rt.leveller.pending  # not trusted before the robot stood on it
    np.testing.assert_allclose(rt.leveller.heights, first.leveller.heights, atol=1e-3)
    ticks = _ticks_to_walk(rt)
    lv = rt.leveller
    assert lv.discarded is None and not lv.verifying and lv.readings <= 2  # confirmed, then at most one step
    np.testing.assert_allclose(lv.heights, first.leveller.heights, atol=1.0)
    # the arming ramp (1 s) and a reading (0.75 s settle + 0.5 s window) at least; levelling from scratch
    # takes 677 ticks (3 readings, 2 fades), from the saved stance 452 (a 0.5 mm step, then level)
    assert 100 + 125 <= ticks < 500


def _signed_stance(lib, stance) -> str:
    from dyretkit.runtime.adaptation import _digest

    body = {k: v for k, v in Adaptation.for_selector(Selector(lib)).to_doc().items() if k != "sha256"}
    body["stance"] = stance
    return json.dumps({**body, "sha256": _digest(body)})


@pytest.mark.parametrize("stance, message", [
    ({"leg_height_mm": {"fl": 30.0, "fr": -30.0, "bl": -30.0, "br": 30.0}},
     "stance.leg_height_mm: not a stance levelling produces: expected each leg from -25 to 25 mm"),
    # every leg 10 mm longer: the fourth mode, which levelling never moves (issue 24: bounds are those
    # levelling itself can produce; 25 mm on all four was accepted)
    ({"leg_height_mm": {"fl": 10.0, "fr": 10.0, "bl": 10.0, "br": 10.0}},
     "expected the four heights summing to zero (levelling never moves all legs together), not +40 mm"),
    ({"leg_height_mm": {"fl": 0.0, "fr": 0.0, "bl": 0.0, "br": 0.002}}, "summing to zero"),
    ({"leg_height_mm": {"fl": 0, "fr": "1", "bl": 0, "br": 0}}, "stance.leg_height_mm.fr: expected a number"),
    ({"leg_height_mm": {"fl": 0, "fr": 1e400, "bl": 0, "br": 0}}, "not an adaptation file"),
    ({"leg_height_mm": {"fl": 0, "fr": 0, "bl": 0}}, "stance: expected {leg_height_mm: {fl, fr, bl, br}}"),
    ({"leg_height_mm": {"fl": 0, "fr": 0, "bl": 0, "br": 0, "xx": 1}}, "stance: expected"),
    ({"leg_height_mm": [0, 0, 0, 0]}, "stance: expected"),
    ({"leg_height_mm": {"fl": 0, "fr": 0, "bl": 0, "br": 0}, "extra": 1}, "stance: expected"),
    ("level", "stance: expected"),
])
def test_a_bad_stance_in_a_signed_file_is_refused_and_the_file_kept(lib, tmp_path, capsys, stance, message):
    f = tmp_path / "robot.json"
    text = _signed_stance(lib, stance)
    f.write_text(text)
    rc = main(["run", "--adapt", "--adaptation", str(f), "--speed", "0.05", "--duration", "1", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and f.read_text() == text
    assert len(err.splitlines()) == 1 and "Traceback" not in err and message in err, err


def test_a_file_without_a_stance_still_loads_and_levels_afresh(lib):
    """Format 2 files (before levelling) are read: no stance, so the run levels first."""
    doc = Adaptation.for_selector(Selector(lib)).to_doc()
    assert "stance" not in doc
    doc.pop("sha256")
    doc["format_version"] = 2
    a = Adaptation.for_selector(Selector(lib))
    a.load_doc(doc)
    assert a.stance_mm is None
    rt = Runtime(lib, loopback_bus(), RuntimeConfig(adapt=True), adaptation=a)
    assert rt.leveller.pending


def _feed(lv: Leveller, joints, effort, quat, seconds: float, t0: int = 0, dt_ns: int = 10_000_000) -> int:
    moved = 0
    for k in range(int(seconds * 1e9 / dt_ns)):
        moved += lv.still(t0 + k * dt_ns, joints, effort, quat)
    return moved


def test_a_reading_that_is_not_finite_never_moves_a_leg():
    """A NaN effort or IMU value (a bad frame) is counted and skipped: the heights stay where they are."""
    lv = Leveller()
    q = np.array([1.0, 0.0, 0.0, 0.0])
    effort = np.full(12, np.nan)
    assert _feed(lv, lv.kin.meta.rest_pose, effort, q, 10.0) == 0  # never a step
    assert lv.skipped >= 1 and np.all(lv.heights == 0.0)
    assert not lv.pending  # after MAX_READINGS bad readings the robot walks as it stands
    lv2 = Leveller()
    _feed(lv2, lv2.kin.meta.rest_pose, np.zeros(12), np.array([np.nan, 0, 0, 0]), 2.0)
    assert lv2.skipped == 1 and np.all(lv2.heights == 0.0)


def test_a_robot_that_cannot_be_levelled_stays_within_bounds_and_stops_waiting():
    """A reading that never changes (a tilt no leg height undoes, e.g. standing on a slope beyond the
    bound) moves the legs by at most one bounded step per reading and to at most MAX_HEIGHT_MM, and
    after MAX_READINGS readings the walk command is obeyed."""
    lv = Leveller()
    tilt = np.array([np.cos(0.2), np.sin(0.2), 0.0, 0.0])  # 23 degrees of roll, forever
    _feed(lv, lv.kin.meta.rest_pose, np.zeros(12), tilt, 30.0)
    assert lv.readings == MAX_READINGS and lv.known and not lv.pending
    assert _feed(lv, lv.kin.meta.rest_pose, np.zeros(12), tilt, 5.0, t0=5 * 10 ** 10) == 0  # this stand is done
    assert lv.readings == MAX_READINGS
    assert np.all(np.abs(lv.heights) <= MAX_HEIGHT_MM)
    assert np.max(np.abs(lv.heights)) == pytest.approx(MAX_READINGS * MAX_STEP_MM)  # one bounded step each
    lv.interrupt()  # walked, and stands again: another stand's readings, still within the bound
    _feed(lv, lv.kin.meta.rest_pose, np.zeros(12), tilt, 30.0, t0=10 ** 11)
    assert lv.readings == 2 * MAX_READINGS
    assert np.max(np.abs(lv.heights)) == pytest.approx(MAX_HEIGHT_MM)


def test_a_step_smaller_than_the_tolerance_ends_levelling():
    lv = Leveller()
    assert lv.pending and lv.unavailable is None and lv.stats()["unavailable"] is None
    assert _feed(lv, lv.kin.meta.rest_pose, np.zeros(12), np.array([1.0, 0, 0, 0]), 2.0) == 0
    model = lv.model
    step = model.step(lv.kin.reading(lv.kin.meta.rest_pose, np.zeros(12), np.array([1.0, 0, 0, 0])))
    assert np.max(np.abs(step)) < CONVERGED_MM
    assert lv.known and lv.readings == 1


def test_the_cli_levels_with_adapt_and_not_with_no_level(capsys):
    assert main(["run", "--adapt", "--scenario", "short-leg", "--speed", "0.05", "--duration", "8", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["stance"]["known"] and rep["stance"]["leg_height_mm"]["fr"] > 8
    assert main(["run", "--adapt", "--no-level", "--scenario", "short-leg", "--speed", "0.05", "--duration", "2",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stance"] is None


@pytest.mark.parametrize("flag", [["--no-level"], ["--no-adapt-trim"]])
def test_an_adaptation_option_without_adapt_is_refused_not_ignored(capsys, flag):
    assert main(["run", *flag, "--speed", "0.05", "--duration", "1", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith(f"{flag[0]} needs --adapt") and len(err.splitlines()) == 1


def test_the_levelling_study_runs_as_written_and_the_labels_hold_again_levelled(capsys):
    """`python benchmarks/study_levelling.py` (README, docs/decisions/0014-level-the-robot-before-walking.md): on the short-leg robot
    the gaits walked with the levelled heights do what their labels say far more closely than as stored,
    and on the nominal robot levelling changes nothing."""
    from script_support import load_script

    mod = load_script("benchmarks/study_levelling.py")
    assert mod.main(["--scenarios", "nominal,short-leg"]) == 0
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in capsys.readouterr().out.splitlines()[2:]}
    nominal, short = rows["nominal"], rows["short-leg"]
    assert nominal[2] == nominal[3] and nominal[4] == nominal[5]  # level already: the same gaits
    assert float(short[3]) < 0.3 * float(short[2])  # label error, levelled against as stored
    assert float(short[5]) < float(short[4])  # and the best single gait per command is better
    assert mod.main(["--scenarios", "no-such-robot"]) == 2


def test_the_levelling_is_logged_to_mcap_and_drawn_in_rerun(tmp_path, capsys):
    """Each levelling step is an event in the log, the posterior summary carries the heights on
    /adaptation, and the Rerun recording draws them (adaptation/stance_mm)."""
    from rerun.chunk import RrdReader

    from dyretkit.record.reader import LogReader

    log = tmp_path / "log"
    assert main(["run", "--adapt", "--scenario", "short-leg", "--speed", "0.05", "--turn-rate", "0.2",
                 "--duration", "12", "--quiet", "--json", "--log-dir", str(log), "--rrd", str(log / "run.rrd")]) == 0
    rep = json.loads(capsys.readouterr().out)
    heights = [rep["stance"]["leg_height_mm"][leg] for leg in ("fl", "fr", "bl", "br")]
    entries = list(LogReader(log / "run.mcap").entries())
    events = [json.loads(e.msg.data) for e in entries if e.topic == "/events"]
    levelled = [e for e in events if "levelled" in json.dumps(e)]
    assert len(levelled) >= 2  # one per step that moved the legs (3 readings: 2 steps and the check)
    last = json.loads([e for e in entries if e.topic == "/adaptation"][-1].msg.data)
    assert last["stance_mm"] == pytest.approx(heights, abs=1e-3)
    drawn = {str(ch.entity_path) for ch in RrdReader(log / "run.rrd").stream().to_chunks()}
    assert "/adaptation/stance_mm" in drawn


@pytest.mark.realtime
def test_a_bus_with_no_imu_walks_at_once_instead_of_waiting_to_level(lib):
    """The real robot over CAN reports no body orientation today: levelling has nothing to read, so it
    gives up and the walk command is obeyed (it used to wait for readings that never come). A real CanBus
    on python-can's virtual interface, the firmware emulator in its own thread with no simulated body."""
    import uuid

    import can

    from dyretkit.bus.can import CanBus
    from dyretkit.bus.can_options import CanOptions
    from dyretkit.can.emulator import FirmwareEmulator

    ch = f"dyret-level-{uuid.uuid4().hex[:8]}"
    emu = FirmwareEmulator(can.Bus(interface="virtual", channel=ch), None, control_period_s=0.01)
    emu.start()
    notices: list[str] = []
    try:
        bus = CanBus(CanOptions(interface="virtual", channel=ch))
        rt = Runtime(lib, bus, RuntimeConfig(adapt=True), on_notice=notices.append)
        states = []
        with rt:
            rt.spin(3.0, before=lambda t: (rt.command(0.05, 0.0), states.append(rt.sm.state)))
            assert rt.sm.state in (State.STARTING, State.WALKING), (rt.sm.state, rt.sm.reason, notices)
        assert rt.leveller.unavailable and rt.leveller.readings == 0 and np.all(rt.leveller.heights == 0)
        assert any("levelling skipped" in n for n in notices)
    finally:
        emu.stop()
        emu.bus.shutdown()


def _tilted(roll_rad: float, scale: float = 1.0) -> np.ndarray:
    return scale * np.array([np.cos(roll_rad / 2), np.sin(roll_rad / 2), 0.0, 0.0])


def test_a_reading_is_the_mean_of_the_window_after_the_settle_exactly():
    """Ticks every 10 ms from standing still: samples from 0.75 s to 1.25 s inclusive (51 ticks) make one
    reading, returned on the 1.25 s tick, and it is the reading of their mean (the IMU's quaternion
    normalised: a reading does not depend on its length)."""
    lv = Leveller()
    lv.interrupt()  # a stand interrupted before it began starts from nothing, too
    rest = lv.kin.meta.rest_pose
    rng = np.random.default_rng(3)
    efforts = [rng.normal(0.0, 0.5, 12) for _ in range(200)]
    moved_at = []
    for k in range(200):
        if lv.still(k * 10_000_000, rest, efforts[k], _tilted(0.02, scale=2.0)):
            moved_at.append(k)
        if lv.readings:
            break
    assert k == 125 and lv.last_samples == 51
    expected = lv.kin.reading(rest, np.mean(efforts[75:126], axis=0), _tilted(0.02))
    np.testing.assert_allclose(lv.last_reading, expected, rtol=1e-12, atol=1e-12)
    assert moved_at == ([125] if np.max(np.abs(lv.model.step(expected))) >= CONVERGED_MM else [])
    assert lv.stats()["last_reading"] == pytest.approx(list(expected), abs=1e-4)


def test_still_says_true_only_on_a_reading_that_moved_the_legs():
    lv = Leveller()
    rest = lv.kin.meta.rest_pose
    said = [lv.still(k * 10_000_000, rest, np.zeros(12), _tilted(0.05)) for k in range(400)]
    assert sum(said) == lv.readings >= 2  # a 3-degree roll, steps of at most 4 mm a mode: each reading moves
    assert lv.last_samples == 51  # the second reading averages its own window, nothing of the first
    # the next reading settles afresh from the tick after the last (in a run, after the fade it caused)
    assert [k for k, s in enumerate(said) if s][:2] == [125, 251]


def test_a_leg_stretched_straight_is_skipped_not_raised():
    """All joints at zero: each leg straight down, its foot Jacobian singular, no load can be read."""
    lv = Leveller()
    _feed(lv, np.zeros(12), np.ones(12), _tilted(0.0), 2.6)
    assert lv.skipped == 2 and lv.readings == 2 and np.all(lv.heights == 0.0)
    assert lv.last_reading is not None and np.all(np.isnan(lv.last_reading))
    assert lv.stats()["last_reading"] == [None, None, None]


def test_the_step_is_from_the_nominal_reading_and_bounded_both_ways():
    m = stance_model()
    model = type(m)(m.legs, m.modes, m.to_joints, np.array([1.0, -2.0, 30.0]), np.eye(3))
    assert np.all(model.step(np.array([1.0, -2.0, 30.0])) == 0.0)  # the nominal robot's reading: no step
    up = model.step(np.array([1.0 - 100.0, -2.0, 30.0]))  # far below in roll: +MAX_STEP_MM on that mode
    np.testing.assert_allclose(up, MAX_STEP_MM * m.modes[0])
    down = model.step(np.array([1.0, -2.0, 30.0 + 100.0]))
    np.testing.assert_allclose(down, -MAX_STEP_MM * m.modes[2])
    assert model.offsets(np.array([1, 0, 0, 0])).dtype == np.float64
    np.testing.assert_array_equal(model.offsets([1, 0, 0, 0]), m.to_joints[:, 0])


def test_the_leveller_measures_the_library_s_own_leg_extensions():
    """A library evolved with extended legs is levelled on that model (femur and tibia as given)."""
    from dyretkit.robot.build import build_model

    lv = Leveller(femur_mm=5.0, tibia_mm=20.0)
    assert lv.model is stance_model(5.0, 20.0) and lv.model is not stance_model()
    ref = build_model(5.0, 20.0)
    np.testing.assert_array_equal(lv.kin.model.geom_pos, ref.geom_pos)
    np.testing.assert_array_equal(lv.kin.model.body_pos, ref.body_pos)


def test_roll_and_pitch_are_read_from_the_quaternion():
    """A chassis rolled 0.1 rad and pitched -0.05 rad (yaw 0.7, which levelling ignores) reads exactly that."""
    kin = Kinematics()
    r, p, y = 0.1, -0.05, 0.7
    cr, sr, cp, sp, cy, sy = np.cos(r / 2), np.sin(r / 2), np.cos(p / 2), np.sin(p / 2), np.cos(y / 2), np.sin(y / 2)
    q = np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])  # ZYX, w x y z
    reading = kin.reading(kin.meta.rest_pose, np.zeros(12), q)
    assert reading[0] == pytest.approx(np.degrees(r), abs=1e-9)
    assert reading[1] == pytest.approx(np.degrees(p), abs=1e-9)


def test_the_defaults_are_the_library_s_unextended_model():
    from dyretkit.robot.build import build_model

    assert Kinematics().model is build_model() and Leveller().model is stance_model(0.0, 0.0)
    lv = Leveller()
    assert (lv.settle_ns, lv.window_ns) == (750_000_000, 500_000_000)


def test_the_report_s_stance_says_what_levelling_did(lib):
    rt = _stand(lib, "short-leg", 8.0)
    lv = rt.leveller
    st = rt.report()["stance"]
    assert set(st) == {"leg_height_mm", "readings", "skipped", "known", "unavailable", "last_reading", "discarded"}
    assert st["leg_height_mm"] == {leg: round(float(h), 3) for leg, h in zip(lv.model.legs, lv.heights, strict=True)}
    assert (st["readings"], st["skipped"], st["known"], st["unavailable"]) == (lv.readings, 0, True, None)
    assert st["discarded"] is None  # no file, nothing to discard


def _contact_loads(robot, legs) -> np.ndarray:
    """Each foot's vertical ground force as MuJoCo's contact solver has it: the truth a load estimate from
    joint efforts is checked against."""
    m, d = robot.model, robot.data
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{leg}_foot") for leg in legs]
    out, f6 = np.zeros(len(legs)), np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        for k, g in enumerate(feet):
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(m, d, i, f6)
                out[k] += (c.frame.reshape(3, 3).T @ f6[:3])[2] * (1.0 if g == c.geom2 else -1.0)
    return out


@pytest.mark.parametrize("scenario", ["nominal", "short-leg"])
def test_the_loads_read_from_the_efforts_are_the_contact_forces_less_each_leg_s_own_weight(scenario):
    """Standing still, each foot's load from its leg's efforts is the contact force on that foot less a
    constant (the leg's own weight, which the efforts hold up): the same on a level and a tilted robot, so
    the twist levelling reads is the contacts' twist."""
    from dyretkit.robot.build import build_model
    from dyretkit.robot.physics import SimRobot
    from dyretkit.robot.variation import vary_model

    kin = Kinematics()
    model = build_model() if scenario == "nominal" else vary_model(build_model(), load_scenario(scenario).variation)
    robot = SimRobot(model=model)
    robot.set_targets(kin.meta.rest_pose)
    robot.step(2.0)
    js, body = robot.joint_state(), robot.body_state()
    bias = kin.loads(js.position, js.effort, body.quaternion) - _contact_loads(robot, kin.meta.legs)
    assert np.ptp(bias) < 0.7  # one constant for every leg (4.2 N here: below the leg's 0.8 kg weight)
    assert -8.0 < bias.mean() < 0.0
    true = _contact_loads(robot, kin.meta.legs)
    assert kin._twist(kin.loads(js.position, js.effort, body.quaternion)) == pytest.approx(kin._twist(true), abs=1.0)
