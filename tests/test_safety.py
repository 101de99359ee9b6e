"""The safety layer and the state machine: nothing that leaves the runtime breaks a limit, whatever the
commands (property tests with hypothesis on the real loopback robot)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_runtime_support import SpyLoopback, library

from dyretkit.robot import load_meta
from dyretkit.runtime import Runtime, RuntimeConfig, SafetyLayer, State
from dyretkit.runtime.state import IllegalTransition, StateMachine

META = load_meta()
PERIOD = 0.01
STEP = META.velocity_limit * PERIOD
TOL = 1e-9

wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 1e6), st.just(float("nan")))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.lists(wild, min_size=12, max_size=12), min_size=1, max_size=40))
def test_filter_never_leaves_limits_or_rate(seq):
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(META.rest_pose)
    prev = META.rest_pose.copy()
    nonfinite = 0
    for raw in seq:
        raw = np.array(raw)
        nonfinite += int((~np.isfinite(raw)).sum())
        out = s.filter(raw)
        assert np.all(np.isfinite(out))
        assert np.all(out >= META.lower - TOL) and np.all(out <= META.upper + TOL)
        assert np.all(np.abs(out - prev) <= STEP + TOL)
        prev = out
    assert s.counts["nonfinite"] == nonfinite


def test_filter_counts_each_kind():
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(META.rest_pose)
    q = META.rest_pose.copy()
    q[0] = np.nan
    q[1] = 10.0  # beyond the limit and far beyond one step
    out = s.filter(q)
    assert out[0] == META.rest_pose[0]
    assert out[1] == pytest.approx(META.rest_pose[1] + STEP[1])
    assert s.counts == {"nonfinite": 1, "joint_limit": 1, "rate_limit": 1}


@pytest.mark.parametrize("held", [False, True])
def test_a_non_finite_reference_is_not_a_reference(held):
    """A reference with a NaN joint (`reset_reference` of a bad encoder's reading) made every step from it
    NaN and every setpoint after it, for good: the joint keeps the reference it had (rest if none)."""
    s = SafetyLayer(PERIOD, META)
    start = META.rest_pose + 0.01
    if held:
        s.reset_reference(start)
    bad = META.rest_pose.copy()
    bad[4], bad[7] = np.nan, np.nan
    s.reset_reference(bad)
    expect = start if held else META.rest_pose
    assert s.previous[4] == expect[4] and s.previous[7] == expect[7] and s.previous[0] == bad[0]
    assert s.counts["nonfinite"] == 2
    prev = s.previous.copy()
    for raw in (META.upper.tolist(), np.array(META.lower), META.rest_pose.tolist()):
        out = s.filter(raw)
        assert np.all(np.isfinite(out))
        assert np.all(out >= META.lower - TOL) and np.all(out <= META.upper + TOL)
        assert np.all(np.abs(out - prev) <= STEP + TOL)
        prev = out


def test_a_reference_of_the_wrong_length_is_refused_when_set():
    s = SafetyLayer(PERIOD, META)
    s.reset_reference(META.rest_pose)
    with pytest.raises(ValueError, match="11 joints, not 12"):
        s.previous = META.rest_pose[:11]
    assert s.previous.tobytes() == META.rest_pose.tobytes()  # the reference it had stays


class _NumpySafety(SafetyLayer):
    """The filter as it was written in numpy before the plain-float clamps, verbatim: the oracle."""

    def filter(self, setpoint: np.ndarray) -> np.ndarray:
        q = np.array(setpoint, dtype=np.float64, copy=True).reshape(-1)
        prev = self.previous
        if not math.isfinite(float(q.sum())):
            bad = ~np.isfinite(q)
            if bad.any():
                self._count("nonfinite", bad)
                q[bad] = prev[bad] if prev is not None else self.meta.rest_pose[bad]
        clipped = np.minimum(np.maximum(q, self.lower), self.upper)
        self._count("joint_limit", clipped != q)
        q = clipped
        if prev is not None:
            step = q - prev
            limited = np.minimum(np.maximum(step, -self.max_step), self.max_step)
            self._count("rate_limit", limited != step)
            q = prev + limited
        self.previous = q
        return q.copy()


@settings(max_examples=150, deadline=None)
@given(st.lists(st.lists(st.one_of(wild, st.sampled_from([0.0, -0.0])), min_size=12, max_size=12), min_size=1,
                max_size=30), st.booleans())
def test_the_plain_float_clamps_are_the_numpy_filter(seq, reference):
    """The filter's clamps in plain floats give the numpy filter's setpoints bit for bit (signed zeros,
    limits, steps, NaN and infinities held), the same counts and the same events in the same order."""
    events: tuple[list, list] = ([], [])
    new = SafetyLayer(PERIOD, META, on_event=lambda k, i: events[0].append((k, i)))
    old = _NumpySafety(PERIOD, META, on_event=lambda k, i: events[1].append((k, i)))
    for s in (new, old):
        s.reset_reference(META.rest_pose if reference else None)
    for k, raw in enumerate(seq):
        # the runtime hands its generator's plain floats in as a list: the same gate as an array
        a = new.filter([float(v) for v in raw] if k % 2 else np.array(raw))
        b = old.filter(np.array(raw))
        assert a.tobytes() == b.tobytes() and new.previous.tobytes() == old.previous.tobytes()
        a[0] = 99.0  # the caller's copy: the layer's own reference does not move
        assert new.previous[0] != 99.0
    assert new.counts == old.counts and new.ticks_clamped == old.ticks_clamped and events[0] == events[1]


# commands a high-level controller might send between two ticks: nothing, one, or a burst
command = st.tuples(st.one_of(st.floats(-0.3, 0.3), wild), st.one_of(st.floats(-1.0, 1.0), wild))
tick_commands = st.lists(command, min_size=0, max_size=4)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(tick_commands, st.integers(1, 40)), min_size=1, max_size=8))
def test_runtime_setpoints_respect_limits_for_any_commands(plan):
    lib = library()
    bus = SpyLoopback()
    rt = Runtime(lib, bus, RuntimeConfig(blend_s=0.2, ramp_s=0.3))
    with rt:
        start = len(bus.sent)
        for cmds, ticks in plan:
            for speed, turn in cmds:
                rt.command(speed, turn)
            rt.spin(ticks * PERIOD)
        # then silence (a controller callback that commands nothing; a bare spin would hold the last
        # command): whatever came before, the command timeout brings the robot to rest. A command given
        # while arming starts its timeout when the arming ramp ends, hence one more ramp.
        rt.spin(rt.cfg.command_timeout_s + 2 * rt.cfg.ramp_s + 0.05, before=lambda t: None)
        if rt.falls == 0:
            assert rt.state == State.STANDING
            np.testing.assert_allclose(bus.sent[-1], META.rest_pose, atol=1e-9)
        sent = np.array(bus.sent[start:])
    assert np.all(np.isfinite(sent))
    assert np.all(sent >= META.lower - TOL) and np.all(sent <= META.upper + TOL)
    steps = np.abs(np.diff(np.vstack([bus.sent[0][None], sent]), axis=0))
    assert np.all(steps <= STEP + TOL)
    bad = sum(1 for cmds, _ in plan for c in cmds if not all(map(math.isfinite, c)))
    assert rt.commands_rejected == bad


def _walking(lib, **cfg):
    bus = SpyLoopback()
    rt = Runtime(lib, bus, RuntimeConfig(**cfg))
    rt.open()
    rt.arm()
    for _ in range(300):  # 3 s: arm ramp, start ramp, walking
        rt.command(0.05, 0.0)
        rt.step()
    assert rt.state == State.WALKING
    return rt, bus


def test_command_timeout_brings_the_robot_to_rest():
    rt, bus = _walking(library())
    # no fresh command from here on: the controller steps the loop but has stopped commanding
    ticks = int((rt.cfg.command_timeout_s + rt.cfg.ramp_s) * rt.cfg.rate_hz) + 5
    for _ in range(ticks):
        rt.step()
    assert rt.state == State.STANDING
    assert rt.events["command_timeout"] == 1
    np.testing.assert_allclose(bus.sent[-1], META.rest_pose, atol=1e-9)
    rt.spin(1.0)  # the servos settle at rest and the robot stays up
    assert np.max(np.abs(rt.measured - META.rest_pose)) < 0.1
    assert rt.falls == 0
    rt.close()


def test_estop_latches_until_explicit_rearm():
    rt, bus = _walking(library())
    rt.estop()
    held = bus.sent[-1].copy()
    for _ in range(50):
        rt.command(0.1, 0.5)
        rt.step()
        assert rt.state == State.ESTOP
        np.testing.assert_array_equal(bus.sent[-1], held)
    assert not bus.health().ok and "estop latched" in bus.health().faults
    with pytest.raises(RuntimeError, match="rearm"):
        rt.arm()
    rt.disarm()  # disarm does not clear the latch either
    assert rt.state == State.ESTOP
    rt.rearm()
    assert rt.state == State.ARMING and bus.health().ok
    rt.spin(rt.cfg.ramp_s + 0.1)
    assert rt.state == State.STANDING
    rt.close()


def test_state_machine_refuses_shortcuts():
    sm = StateMachine()
    with pytest.raises(IllegalTransition):
        sm.go(State.WALKING)
    sm.go(State.ARMING)
    sm.go(State.ESTOP)
    sm.go(State.FAULT)  # an e-stop is never downgraded
    assert sm.state == State.ESTOP
    with pytest.raises(IllegalTransition):
        sm.go(State.ARMING)
    sm.go(State.DISARMED)
    assert not sm.latched


class _MuteAfter(SpyLoopback):
    """The real loopback robot whose telemetry stops after `n` sends (a cut cable, a dead node)."""

    def __init__(self, n, **kw):
        super().__init__(**kw)
        self.n = n

    def cycle(self, command):
        fb = super().cycle(command)
        if len(self.sent) >= self.n:
            fb.joints = None
        return fb


def test_lost_telemetry_faults_and_holds():
    bus = _MuteAfter(250)
    rt = Runtime(library(), bus, RuntimeConfig())
    rt.open()
    rt.arm()
    for _ in range(250 + int(rt.cfg.telemetry_timeout_s * 100) + 2):
        rt.command(0.05, 0.0)
        rt.step()
    assert rt.state == State.FAULT and rt.sm.reason.startswith("telemetry lost: no joint state for")
    held = bus.sent[-1].copy()
    rt.spin(0.2)
    assert all(np.array_equal(q, held) for q in bus.sent[-20:])
    assert bus.counters["ignored_sends"] >= 20  # the bus was told to stop following
    rt.close()


def test_no_telemetry_yet_is_not_a_fault_on_the_first_tick():
    bus = _MuteAfter(0)
    rt = Runtime(library(), bus, RuntimeConfig())
    rt.open()
    rt.arm()
    rt.tick(10**15, 0.01)  # a monotonic clock far from zero, nothing heard yet
    assert rt.state == State.ARMING
    rt.tick(10**15 + 200_000_000, 0.01)
    assert rt.state == State.FAULT
    rt.close()
