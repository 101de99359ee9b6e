"""The control loop is a safety boundary (issue 11): nothing from the recorder, the library, the bus or a
callback may leave an armed robot without a ramp to rest and a disarm; one clock for every record;
command values refused cleanly; rate limits across rearm; a fault is a non-zero exit with its reason."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_runtime_support import SpyLoopback, library

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.cli import main
from dyretkit.clock import now_ns
from dyretkit.errors import UserError
from dyretkit.gait.spline import PERIOD as PERIOD_ROW
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.record import NullRecorder
from dyretkit.record.reader import LogReader
from dyretkit.robot import load_meta
from dyretkit.runtime import Runtime, RuntimeConfig, State
from dyretkit.runtime.guard import RECORDER_METHODS
from dyretkit.runtime.report import format_text
from dyretkit.runtime.runtime import play
from dyretkit.runtime.script import parse_script

META = load_meta()
STEP = META.velocity_limit * 0.01
TOL = 1e-9
REPO = Path(__file__).resolve().parents[1]


class FailingRecorder(NullRecorder):
    """A recorder whose writes raise OSError (a full disk) from call `after` on, or once `fail` is set.
    Counts the calls it gets after its first failure: there must be none."""

    def __init__(self, after: int | None = None):
        self.after, self.fail, self.calls, self.calls_after_failure, self.failed = after, False, 0, 0, False

    def _hit(self, *args, **kwargs) -> None:
        self.calls += 1
        if self.failed:
            self.calls_after_failure += 1
        if self.fail or (self.after is not None and self.calls > self.after):
            self.failed = True
            raise OSError(28, "No space left on device")


for _name in RECORDER_METHODS:
    setattr(FailingRecorder, _name, FailingRecorder._hit)


def _walk(rt: Runtime, seconds: float = 3.0) -> None:
    rt.spin(seconds, before=lambda t: rt.command(0.05, 0.0))


def _armed(bus, walk_s: float | None = None) -> Runtime:
    """A runtime on `bus` (the sampled library, default settings), opened and armed, then walked `walk_s`
    (none: standing); the caller closes it."""
    rt = Runtime(library(), bus, RuntimeConfig())
    rt.open()
    rt.arm()
    if walk_s is not None:
        _walk(rt, walk_s)
    return rt


def _at_rest_and_disarmed(rt: Runtime, bus: SpyLoopback) -> None:
    np.testing.assert_allclose(bus.sent[-1], META.rest_pose, atol=1e-9)  # the ramp reached rest
    assert bus._disarmed or rt.state == State.FAULT and bus._disarmed
    steps = np.abs(np.diff(np.array(bus.sent), axis=0))
    assert np.all(steps <= STEP + TOL)  # and no setpoint jumped on the way


# -- break 1: logging failures ------------------------------------------------------------------------
def test_a_failing_recorder_stops_logging_not_the_robot():
    rec, bus, notices = FailingRecorder(after=600), SpyLoopback(), []
    rt = Runtime(library(), bus, RuntimeConfig(), recorder=rec, on_notice=notices.append)
    with rt:
        _walk(rt, 4.0)  # the recorder fails about 1 s in; the robot walks on
        assert rt.state == State.WALKING
        rep = rt.report()
    assert rec.failed and rec.calls_after_failure == 0
    assert rep["logging"]["ok"] is False and "No space left on device" in rep["logging"]["error"]
    assert 0.5 < rep["logging"]["stopped_at_s"] < 2.0 and rep["events"]["logging_stopped"] == 1
    assert sum("logging stopped" in n for n in notices) == 1
    assert rt.state == State.DISARMED  # close() ramped to rest and disarmed without touching the recorder
    _at_rest_and_disarmed(rt, bus)


def test_a_recorder_that_fails_in_close_does_not_stop_the_ramp_to_rest():
    rec, bus = FailingRecorder(), SpyLoopback()
    rt = Runtime(library(), bus, RuntimeConfig(), recorder=rec)
    with pytest.warns(RuntimeWarning, match="logging stopped"), rt:
        _walk(rt)
        assert rt.state == State.WALKING
        rec.fail = True  # the disk fills just as the run ends: close() -> stop() logs a command first
    assert rt.state == State.DISARMED and rec.calls_after_failure == 0
    _at_rest_and_disarmed(rt, bus)


def _dyret(args: list[str], fsize_kb: int | None = None, timeout: float = 240) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    limit = f"ulimit -f {fsize_kb}; " if fsize_kb is not None else ""
    cmd = limit + " ".join([f"'{sys.executable}'", "-m", "dyretkit.cli", *args])
    return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.mark.realtime
def test_disk_full_under_a_real_file_size_limit_ends_in_a_safe_stop_and_exit_1(tmp_path):
    """The issue's reproduction: a real-time run whose `ulimit -f` lets the log start (its header and model
    take ~35 kB, then ~55 kB per 1 s chunk) and refuses it a few seconds in (EFBIG)."""
    run = tmp_path / "log"
    out = _dyret(["run", "--realtime", "--speed", "0.05", "--duration", "6", "--log-dir", str(run), "--quiet",
                  "--json"], fsize_kb=200)
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("dyret: logging stopped")]
    assert len(lines) == 2 and "File too large" in lines[-1]  # the notice while running, the summary at exit
    rep = json.loads(out.stdout)
    assert rep["final_state"] == "walking" and rep["logging"]["ok"] is False
    loop = rep["loop"]
    assert loop["ticks"] + loop["skipped_ticks"] == 600  # the loop ran to the end of the script
    reader = LogReader(run / "run.mcap")
    n = sum(1 for e in reader.entries() if e.topic == "/joint_setpoints")
    assert 0 < n < 600 and not reader.complete  # what reached the disk reads back, like a killed log


# -- break 2: library contents ------------------------------------------------------------------------
def _library_with_period(period: float, which: int = 0) -> PrimitiveLibrary:
    lib = library()
    prims = list(lib.primitives)
    params = prims[which].params.copy()
    params[PERIOD_ROW] = period
    prims[which] = dataclasses.replace(prims[which], params=params)
    return PrimitiveLibrary(lib.name, lib.version, prims, dict(lib.descriptor_ranges))


@pytest.mark.parametrize("period", [5e-324, 1e300])
def test_the_runtime_refuses_a_period_it_cannot_run_before_arming(period):
    with pytest.raises(UserError, match=r"period .* outside what the runtime can run"):
        Runtime(_library_with_period(period), LoopbackBus())


def test_library_contents_that_fail_mid_walk_ramp_to_rest_and_fault():
    bus = SpyLoopback()
    rt = Runtime(library(), bus, RuntimeConfig())
    with rt:
        _walk(rt)
        assert rt.state == State.WALKING
        p = next(p for p in library().primitives if p.id == rt.current_primitive)
        keep = p.params[PERIOD_ROW].copy()
        p.params[PERIOD_ROW] = 5e-324  # what a resealed library held: the gait clock divides by zero
        try:
            _walk(rt, 2.0)
        finally:
            p.params[PERIOD_ROW] = keep
        assert rt.state == State.FAULT
        assert "gait clock is not finite (period 5e-324 s)" in rt.sm.reason
        assert "library contents" in rt.sm.reason
    _at_rest_and_disarmed(rt, bus)
    assert bus.counters["ignored_sends"] > 0  # disarmed: the bus was told to stop following


# -- the bus and the callbacks -----------------------------------------------------------------------
class FlakyBus(SpyLoopback):
    """Its cycle raises once before setpoint number `once` goes out, or on every call once `dead_after`
    setpoints went out."""

    def __init__(self, once: int | None = None, dead_after: int | None = None):
        super().__init__()
        self.once, self.dead_after, self.disarms = once, dead_after, 0

    def cycle(self, command):
        if command is not None and self.once is not None and len(self.sent) == self.once:
            self.once = None
            raise RuntimeError("transmit buffer full")
        if self.dead_after is not None and len(self.sent) >= self.dead_after:
            raise OSError(100, "Network is down")
        return super().cycle(command)

    def disarm(self):
        self.disarms += 1
        super().disarm()


def test_a_bus_exception_once_ramps_to_rest_then_faults():
    bus = FlakyBus(once=280)
    rt = Runtime(library(), bus, RuntimeConfig())
    with rt:
        _walk(rt, 5.0)
        assert rt.state == State.FAULT and "bus.cycle raised RuntimeError: transmit buffer full" in rt.sm.reason
    _at_rest_and_disarmed(rt, bus)


def test_a_bus_that_keeps_raising_is_disarmed_at_once():
    bus = FlakyBus(dead_after=280)
    rt = _armed(bus, walk_s=3.5)  # no exception escapes the loop
    assert rt.state == State.FAULT and bus.disarms == 1
    assert "bus.cycle raised OSError" in rt.sm.reason and "then" in rt.sm.reason
    assert len(bus.sent) == 280  # nothing is sent once the bus is down: the second failure disarms
    rt.close()


def test_a_raising_command_callback_ramps_to_rest_disarms_then_raises():
    bus = SpyLoopback()
    rt = _armed(bus)

    def controller(t):
        if t > 3.0:
            raise ValueError("controller died")
        rt.command(0.05, 0.0)

    with pytest.raises(ValueError, match="controller died"):
        rt.spin(3.2, before=controller)  # ends before the ramp would: spin finishes the ramp first
    assert rt.state == State.FAULT and "command callback raised ValueError: controller died" in rt.sm.reason
    _at_rest_and_disarmed(rt, bus)
    rt.close()


def _failing_from_now(method, error: Exception):
    """`method` that raises `error` on every call from the moment `fail[0]` is set."""
    fail = [False]

    def call(*a, **kw):
        if fail[0]:
            raise error
        return method(*a, **kw)

    return call, fail


def test_an_estimator_that_raises_on_every_tick_still_ramps_to_rest_then_disarms():
    """The estimator raising on every tick (its state broken mid-walk): the fault's ramp to rest needs no
    estimate, but the second tick's exception counted as a second failure and disarmed the robot at once,
    mid-stride, one tick into its ramp. Now the tick goes on without the estimator (not asked again until
    the next arm), the robot ramps to rest on fixed poses and disarms; a re-arm asks the estimator again."""
    bus = SpyLoopback()
    rt = _armed(bus, walk_s=3.0)
    assert rt.state == State.WALKING
    rt.estimator.update, fail = _failing_from_now(rt.estimator.update, FloatingPointError("covariance not finite"))
    fail[0] = True
    _walk(rt, 2.0)
    assert rt.state == State.FAULT
    assert rt.sm.reason == "estimating the body raised FloatingPointError: covariance not finite", rt.sm.reason
    _at_rest_and_disarmed(rt, bus)
    assert rt.events["software_fault"] == 1  # one failure, however many ticks it raised on
    fail[0] = False
    rt.rearm()
    _walk(rt, 3.0)
    assert rt.state == State.WALKING and rt.estimate is not None and rt.estimate.valid
    rt.close()


def test_bookkeeping_that_raises_on_every_tick_still_ramps_to_rest_then_disarms():
    """The report's accounts raising on every tick (after each send): one failure, the whole ramp."""
    bus = SpyLoopback()
    rt = _armed(bus, walk_s=3.0)
    sink = rt.report_sink
    sink.setpoints, fail = _failing_from_now(sink.setpoints, KeyError("segment"))
    rt._records = type(rt._records)(sink)  # the fan-out over the failing accounts
    fail[0] = True
    _walk(rt, 2.0)
    assert rt.state == State.FAULT and rt.sm.reason == "bookkeeping raised KeyError: 'segment'", rt.sm.reason
    _at_rest_and_disarmed(rt, bus)
    rt.close()


@pytest.mark.parametrize("settings", [{"closed_loop": True}, {"adapt": True}])
def test_a_finite_command_of_1e308_saturates_as_a_large_one_does(settings):
    """A finite but extreme command (1.7e308 m/s passes every finiteness check; `dyret run --speed 1.7e308`
    takes it) overflowed the closed loop's and adaptation's arithmetic: the selection target became NaN and
    the robot walked whatever gait a NaN picks. Now it walks what a merely large command walks."""
    def walk(speed: float, turn: float) -> tuple[list[str | None], Runtime]:
        rt = Runtime(library(), LoopbackBus(), RuntimeConfig(**settings))
        picks: list[str | None] = []
        with rt:
            def controller(t):
                rt.command(speed, turn)
                picks.append(rt.current_primitive)
                assert np.all(np.isfinite(rt.target_z)), rt.target_z
            rt.spin(8.0, before=controller)
            assert rt.state == State.WALKING
        return picks, rt

    extreme, rt = walk(1.7e308, -1.7e308)
    large, _ = walk(1e6, -1e6)
    assert extreme == large
    assert rt.segments[0].saturated


class ShortJointsBus(SpyLoopback):
    """The real loopback whose joint state loses its last joint once `short` is set (a bus that mis-assembles
    its telemetry)."""

    short = False

    def cycle(self, command):
        fb = super().cycle(command)
        if self.short and fb.joints is not None:
            js = fb.joints
            fb = dataclasses.replace(fb, joints=dataclasses.replace(
                js, position=js.position[:11], velocity=js.velocity[:11], effort=js.effort[:11]))
        return fb


def test_a_joint_state_of_the_wrong_size_disarms_at_once_as_a_robot_fault():
    """Eleven joints from a twelve-joint robot: its state is unknown, a fault of the robot (disarm at once),
    not of the software (a ramp on fixed poses, over telemetry that no longer says where the legs are).
    It reached the runtime only as the estimator's exception."""
    bus = ShortJointsBus()
    rt = _armed(bus, walk_s=3.0)
    sent = len(bus.sent)
    bus.short = True
    _walk(rt, 1.0)
    assert rt.state == State.FAULT
    assert rt.sm.reason == "malformed joint state from the bus: 11 positions, not 12", rt.sm.reason
    assert bus._disarmed and bus.counters["ignored_sends"] == len(bus.sent) - sent - 1  # the tick's own send
    rt.close()


def test_a_raising_notice_sink_or_progress_bar_does_not_stop_the_loop():
    class Broken:
        def update(self, n):
            raise BrokenPipeError

    def notice(msg):
        raise BrokenPipeError

    rep = play(library(), LoopbackBus(), parse_script([{"t": 0, "speed": 5.0}, {"t": 2.0, "speed": 0.0}]),
               RuntimeConfig(), progress=Broken(), on_notice=notice)  # 5 m/s saturates: a notice
    assert rep["loop"]["ticks"] == 700 and rep["events"]["notice_failed"] == 1


# -- break 8: one clock ---------------------------------------------------------------------------------
class StampRecorder(NullRecorder):
    def __init__(self):
        self.stamps: list[tuple[str, int]] = []

    def command(self, t_ns, speed, turn_rate):
        self.stamps.append(("command", t_ns))

    def event(self, t_ns, kind, info):
        self.stamps.append((kind, t_ns))

    def setpoints(self, t_ns, position):
        self.stamps.append(("setpoints", t_ns))


@pytest.mark.realtime
def test_realtime_records_share_the_monotonic_clock_and_no_spurious_timeout():
    rec = StampRecorder()
    bus = SpyLoopback(realtime=True)
    rt = Runtime(library(), bus, RuntimeConfig(ramp_s=0.2), recorder=rec)
    t_open = now_ns()
    rt.open()
    rt.arm()
    rt.command(0.05, 0.0)  # before any tick
    rt.spin(0.5, before=lambda t: rt.command(0.05, 0.0))
    rt.close()
    t_end = now_ns()
    assert rec.stamps[0][0] == "state" and rec.stamps[1][0] == "command"
    assert all(t_open <= t <= t_end for _, t in rec.stamps), rec.stamps[:3]
    assert "command_timeout" not in rt.events


# -- break 9: commands and rearm ----------------------------------------------------------------------
def test_booleans_strings_and_huge_integers_are_refused_as_commands():
    rt = Runtime(library(), LoopbackBus())
    with pytest.raises(ValueError, match="speed is an integer of 1329 bits, beyond the double range"):
        rt.command(10**400, 0)
    with pytest.raises(TypeError, match="speed must be a real number.*bool True"):
        rt.command(True, 0)
    with pytest.raises(TypeError, match="turn_rate must be a real number.*str"):
        rt.command(0.0, "0.1")
    assert rt.commands_rejected == 3 and rt.deadman.t_ns is None  # none of them counts as a command
    assert rt.command(np.float32(0.05), np.int64(0)) is True  # numpy numbers are numbers
    assert rt.command(float("nan"), 0.0) is False  # non-finite: rejected without raising, as before


def test_rate_limits_hold_across_rearm():
    """The servos' targets: from the pose they hold after the e-stop (where the legs were, decision 0025),
    not from the last setpoint sent, which led a swinging leg by up to 14 steps of the limit."""
    bus = SpyLoopback()
    rt = Runtime(library(), bus, RuntimeConfig())
    with rt:
        _walk(rt)
        rt.estop()
        targets = [bus.robot.data.ctrl.copy()]  # what the servos hold
        rt.rearm()
        for _ in range(150):
            rt.step()
            targets.append(bus.robot.data.ctrl.copy())
        steps = np.abs(np.diff(np.array(targets), axis=0))
        assert np.all(steps <= STEP + TOL), (steps / STEP).max()
        assert rt.state == State.STANDING


def test_a_command_from_before_an_estop_does_not_walk_after_rearm():
    rt = Runtime(library(), SpyLoopback(), RuntimeConfig())
    with rt:
        _walk(rt)
        rt.estop()
        rt.command(0.1, 0.0)
        rt.rearm()
        rt.spin(3.0)
        assert rt.state == State.STANDING


# -- the README's example and `dyret run` without a command --------------------------------------------
def test_the_readme_python_example_walks_as_written():
    with Runtime(library(), LoopbackBus()) as rt:
        rt.command(0.05, 0.0)
        rt.spin(5.0)
        assert rt.state == State.WALKING and "command_timeout" not in rt.events
        seg = rt.report()["segments"][0]
        assert seg["primitives"] and seg["achieved_speed"] > 0.01


def test_a_command_given_while_arming_times_out_from_when_the_runtime_can_act():
    rt = Runtime(library(), LoopbackBus(), RuntimeConfig())
    with rt:
        rt.command(0.05, 0.0)
        for _ in range(140):  # 1 s arming ramp, then 0.4 s: still fresh (0.5 s from standing)
            rt.step()
        assert rt.state == State.STARTING and "command_timeout" not in rt.events
        for _ in range(20):
            rt.step()
        assert rt.events["command_timeout"] == 1 and rt.state == State.STOPPING


def test_dyret_run_without_a_command_says_so(capsys):
    assert main(["run", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dyret: error: no command:") and "\n" not in err


@pytest.mark.parametrize("flag", ["--speed", "--turn-rate"])
def test_dyret_run_refuses_a_non_finite_command_in_one_line(flag, capsys):
    assert main(["run", flag, "1e400", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"dyret: error: {flag} must be a finite number, got inf"


# -- break 10: a fault is a non-zero exit, with its reason --------------------------------------------
def test_dyret_run_on_can_with_no_firmware_exits_1_with_the_reason(capsys):
    assert main(["run", "--bus", "can", "--speed", "0.05", "--duration", "0.5", "--quiet"]) == 1
    out, err = capsys.readouterr()
    assert "final state: fault (" in out and "no telemetry from the firmware" in out
    last = err.strip().splitlines()[-1]
    assert last.startswith("dyret: run ended in fault: ") and "no telemetry from the firmware" in last


# -- control characters from labels --------------------------------------------------------------------
def test_script_labels_are_printed_with_control_characters_escaped():
    rep = play(library(), LoopbackBus(), parse_script([{"t": 0, "speed": 0.0, "label": "\x1b[2Jwipe\x07"}]),
               RuntimeConfig())
    text = format_text(rep)
    assert "\x1b" not in text and "\x07" not in text and "\\x1b[2Jwipe" in text


def test_a_fall_in_the_closing_ramp_is_in_the_report_and_the_exit(tmp_path, capsys):
    """`dyret run` on a robot whose hips and knees give 2 % of their torque: it sags through the walk and
    falls as the run closes, ramping to rest. The report said "final state: fault (fall)" beside "falls 0"
    (its counts were taken at the script's end, before the close's ramp). Exit 1 with the reason, and the
    fall counted, in the text and in the JSON report."""
    weak = {f"{leg}_j{j}": 0.02 for leg in ("fl", "fr", "bl", "br") for j in (1, 2)}
    scenario = tmp_path / "collapse.yaml"
    scenario.write_text(json.dumps({"name": "collapse", "description": "hips and knees at 2 % torque",
                                    "variation": {"joint_torque": weak}}))
    argv = ["run", "--scenario", str(scenario), "--speed", "0.05", "--duration", "3", "--quiet"]
    assert main(argv) == 1
    out, err = capsys.readouterr()
    assert err.strip().splitlines()[-1] == "dyret: run ended in fault: fall"
    assert "final state: fault (fall)" in out and "falls 1," in out, out
    assert main([*argv, "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert rep["falls"] == 1 and rep["events"]["fall"] == 1 and rep["final_reason"] == "fall"


def test_a_run_whose_log_directory_was_removed_under_it_exits_1_saying_the_log_is_gone(tmp_path, capsys,
                                                                                      monkeypatch):
    """The run's log directory removed half a second into the walk (a cleanup job, an operator's `rm -r`):
    the open file takes every write, and the run exited 0 with its log gone, unsaid. Now the robot still
    walks its script and ramps to rest, and the exit is 1 with one line saying the log is gone."""
    import shutil

    log = tmp_path / "log"
    spin = Runtime.spin

    def removing(self, duration_s, *a, **kw):
        done = spin(self, 0.5, *a, **kw)
        shutil.rmtree(log)
        return done + spin(self, duration_s - 0.5, *a, **kw)

    monkeypatch.setattr(Runtime, "spin", removing)
    rc = main(["run", "--speed", "0.05", "--duration", "3", "--quiet", "--log-dir", str(log)])
    out, err = capsys.readouterr()
    assert rc == 1, err
    assert "final state: walking" in out
    assert err.strip().splitlines()[-1] == (f"dyret: logging stopped while closing the log (FileNotFoundError: "
                                            f"[Errno 2] removed while it was written: '{log / 'run.mcap'}'); "
                                            f"{log / 'run.mcap'} is gone"), err


class LateTelemetryBus(SpyLoopback):
    """The real loopback whose first `late` answers carry no joint state (a CAN bus opened and armed before
    the firmware's first telemetry frame came in)."""

    def __init__(self, late: int):
        super().__init__()
        self.late = late
        self.answers = 0

    def cycle(self, command):
        fb = super().cycle(command)
        self.answers += 1
        return dataclasses.replace(fb, joints=None) if self.answers <= self.late else fb


class ShortQuantityBus(SpyLoopback):
    """The real loopback whose joint state loses the last joint of one quantity once `short` is set."""

    def __init__(self, quantity: str):
        super().__init__()
        self.quantity, self.short = quantity, False

    def cycle(self, command):
        fb = super().cycle(command)
        if self.short and fb.joints is not None:
            cut = getattr(fb.joints, self.quantity)[:11]
            fb = dataclasses.replace(fb, joints=dataclasses.replace(fb.joints, **{self.quantity: cut}))
        return fb


@pytest.mark.parametrize(("quantity", "says"), [("velocity", "velocities"), ("effort", "efforts")])
def test_velocities_or_efforts_of_the_wrong_size_disarm_at_once_as_a_robot_fault(quantity, says):
    """Positions of the right size, velocities (or efforts) not: the estimator's IndexError made it a
    software fault, and the legs ramped 2 s on fixed poses over telemetry nobody could read."""
    bus = ShortQuantityBus(quantity)
    rt = _armed(bus, walk_s=3.0)
    sent = len(bus.sent)
    bus.short = True
    _walk(rt, 1.0)
    assert rt.state == State.FAULT
    assert rt.sm.reason == f"malformed joint state from the bus: 11 {says}, not 12", rt.sm.reason
    assert bus._disarmed and bus.counters["ignored_sends"] == len(bus.sent) - sent - 1  # the tick's own send
    assert "software_fault" not in rt.events
    rt.close()


def test_a_malformed_joint_state_while_disarmed_is_ignored_and_the_robot_arms_after():
    """Disarmed, a mis-sized joint state is not used; it latched a software fault (the estimator's
    exception) that refused the next arm and left the estimator unasked until a rearm."""
    bus = ShortQuantityBus("velocity")
    rt = Runtime(library(), bus, RuntimeConfig())
    rt.open()
    bus.short = True
    rt.spin(0.1)  # (shorter than the IMU's loss: the loopback's world stands still while nothing is sent)
    assert rt.state != State.FAULT and "software_fault" not in rt.events, rt.sm.reason
    bus.short = False
    rt.arm()
    rt.spin(2.0)
    assert rt.state == State.STANDING, rt.sm.reason
    assert rt.estimate is not None and rt.estimate.valid
    rt.close()


def test_nothing_is_sent_before_the_runtime_knows_a_pose_to_rate_limit_from():
    """Armed before any joint state came in, the runtime sent the rest pose: a setpoint with nothing to
    rate-limit it against, to an armed bus, wherever the legs were (the firmware's own rate limit was all
    that stood between). Now it sends nothing until a pose is measured, then ramps from that pose."""
    bus = LateTelemetryBus(late=5)
    rt = Runtime(library(), bus, RuntimeConfig())
    rt.open()
    assert bus.robot is not None
    folded = META.rest_pose + 0.1 * (META.upper - META.rest_pose)  # the legs away from rest
    bus.robot.data.qpos[7:19] = folded
    bus.robot.set_targets(folded)
    rt.arm()
    for _ in range(5):
        rt.step()
    assert bus.sent == [] and rt.state == State.ARMING  # read only: nothing to send yet
    rt.spin(2.0)
    assert rt.state == State.STANDING, rt.sm.reason
    first = bus.sent[0]
    assert np.abs(first - folded).max() < 0.05  # from where the legs were, not rest
    assert np.all(np.abs(np.diff(np.array(bus.sent), axis=0)) <= STEP + TOL)
    rt.close()


def test_a_bus_that_refuses_to_arm_is_closed_again_by_the_with_block():
    """`with Runtime(...)` opens the bus and arms it; a bus whose arm raised was left open (Python does not
    call `__exit__` when `__enter__` raises): on CAN, the socket and its notifier thread stayed."""
    class Refusing(LoopbackBus):
        def arm(self):
            raise RuntimeError("firmware refused the arm key")

    bus = Refusing()
    with pytest.raises(RuntimeError, match="refused the arm key"), Runtime(library(), bus, RuntimeConfig()):
        pass
    with pytest.raises(RuntimeError, match="not open"):
        bus.cycle(None)
