"""The high-level interface: `Runtime(library, bus)`, `command(speed, turn_rate)`, `estop()`.

One tick: read the bus, check telemetry, falls and the command's freshness, step the state machine,
select a primitive for the (closed-loop corrected) command, produce the cross-faded setpoint on the
gait clock, pass it through the safety layer, send it, record everything. A high-level controller
calls `command` as often as it likes (from any thread); `spin` drives the loop in the calling thread,
`start` in a background thread.
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from collections.abc import Callable

import numpy as np

from dyretkit.bus.base import Bus, JointCommand
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.robot.metadata import RobotMeta, load_meta
from dyretkit.runtime.adaptation import Adaptation
from dyretkit.runtime.closed_loop import DescriptorPI
from dyretkit.runtime.config import RuntimeConfig
from dyretkit.runtime.guard import GuardedProgress, GuardedRecorder, check_library, command_value, describe
from dyretkit.runtime.loop import ControlLoop
from dyretkit.runtime.measure import Achieved
from dyretkit.runtime.recording import NullRecorder
from dyretkit.runtime.report import Segment, Segments
from dyretkit.runtime.safety import CLAMP_KINDS, SafetyLayer
from dyretkit.runtime.selection import Selector
from dyretkit.runtime.setpoints import GaitGenerator, pose_source, primitive_source
from dyretkit.runtime.state import ARMED, State, StateMachine
from dyretkit.userdata import printable


class Runtime:
    """Speed and turn-rate commands in, safe setpoints out on a bus, one tick at a time: selection, blending,
    safety layer and state machine around one control loop (docs/runtime.md)."""

    def __init__(self, library: PrimitiveLibrary, bus: Bus, config: RuntimeConfig | None = None,
                 recorder=None, meta: RobotMeta | None = None,
                 on_notice: Callable[[str], None] | None = None, adaptation: Adaptation | None = None):
        self.cfg = (config or RuntimeConfig()).validate()
        check_library(library, self.cfg.period_s)
        self.library = library
        self.bus = bus
        self.meta = meta or load_meta()
        # the caller's recorder behind a guard: a failing log stops logging, not the loop (guard.py)
        self.recorder = GuardedRecorder(recorder if recorder is not None else NullRecorder(),
                                        self._logging_stopped)
        self.on_notice = on_notice
        c = self.cfg
        self.selector = Selector(library, c.tie_tolerance, c.hysteresis, c.reach_radius, c.neighbours)
        self.safety = SafetyLayer(c.period_s, self.meta, c.rate_margin, c.limit_margin_rad, self._clamp_event)
        self.sm = StateMachine()
        self.pi = DescriptorPI(c.kp, c.ki, c.integral_limit, c.pi_deadband)
        # what adaptation learned carries over when one is handed in (a loaded file, an earlier run)
        self.adaptation = adaptation if adaptation is not None else (
            Adaptation.for_selector(self.selector, threaded=not bus.lockstep) if c.adapt else None)
        # the summary is built only when a real recorder will write it (the guard wraps every recorder)
        if self.adaptation is not None and type(self.recorder.inner) is not NullRecorder:
            self.adaptation.on_update = lambda summary: self.recorder.adaptation(self.t_ns, summary)
        periods = [float(np.max(p.params[4])) for p in library.primitives]
        self.gait_period_s = float(np.median(periods))
        self.achieved = Achieved(round(self.gait_period_s * c.rate_hz))
        self.settle_s = c.settle_s if c.settle_s is not None else c.blend_s + self.gait_period_s
        self.rest = self.meta.rest_pose.copy()
        self.gen: GaitGenerator | None = None
        self.loop = ControlLoop(self.tick, c.period_ns, bus.lockstep, self._timing)
        self._lock = threading.RLock()
        self._cmd = (0.0, 0.0)
        self._cmd_t_ns: int | None = None
        self._cmd_label = ""
        self._cmd_timed_out = False
        self.t_ns = 0  # time of the current (or last) tick
        self._t0_ns: int | None = None
        self._seq = 0
        self._last_js_t: int | None = None
        self._armed_t: int | None = None
        self.measured: np.ndarray | None = None
        self.last_setpoint: np.ndarray | None = None
        self._walk_since_ns = 0
        self._upright = True
        self.falls = 0
        self.switches = 0
        self.commands_rejected = 0
        self.events: dict[str, int] = {}
        self.segments = Segments()  # bounded: the newest kept whole, every one counted
        self.current_primitive: str | None = None
        self.target_z = np.zeros(2)
        self._thread: threading.Thread | None = None
        self._stop_thread = threading.Event()
        self._opened_bus = False
        self._in_tick = False
        self._stage = ""  # what the tick is doing (for a fault's reason)
        self._fault_ramp: str | None = None  # a software fault's reason while its ramp to rest runs
        self._ramp_done = False
        self._logging_stopped_s: float | None = None

    # -- lifecycle -----------------------------------------------------------------------------------
    def open(self) -> Runtime:
        self.bus.open()
        self._opened_bus = True
        return self

    def close(self) -> None:
        """Stop walking (ramp to rest), disarm and close the bus. Nothing in here can raise through
        before the disarm: the ticks are guarded, and the recorder is never called again once it failed."""
        self.stop_background()
        if self.adaptation is not None:
            self.adaptation.close()
        try:
            limit = int((self.cfg.ramp_s + 2 * self.cfg.command_timeout_s) * self.cfg.rate_hz) + 2
            if self._fault_ramp is not None:
                self.loop.run(limit, until=lambda: not self.sm.armed)
            if self.sm.state in (State.STARTING, State.WALKING, State.STOPPING):
                self.stop()
                self.loop.run(limit, until=lambda: self.sm.state == State.STANDING or not self.sm.armed)
        finally:
            try:
                if self.sm.armed:  # also after an interrupt (a second Ctrl-C) during the ramp above
                    self.disarm()
            finally:
                if self._opened_bus:
                    self.bus.close()
                    self._opened_bus = False

    def __enter__(self) -> Runtime:
        self.open()
        self.arm()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the high-level interface --------------------------------------------------------------------
    def command(self, speed: float, turn_rate: float, label: str = "") -> bool:
        """A fresh command (m/s, rad/s). NaN or inf is rejected (False; it does not refresh the timeout);
        a bool, a string or an integer beyond the double range raises TypeError / ValueError."""
        with self._lock:
            try:
                s, w = command_value(speed, "speed"), command_value(turn_rate, "turn_rate")
            except (TypeError, ValueError) as exc:
                self.commands_rejected += 1
                self._event("command_rejected", {"error": str(exc)})
                raise
            if not (math.isfinite(s) and math.isfinite(w)):
                self.commands_rejected += 1
                self._event("command_rejected", {"speed": repr(speed), "turn_rate": repr(turn_rate)})
                return False
            if (s, w) != self._cmd or not self.segments or label != self._cmd_label:
                self._new_segment(s, w, label)
            t = self._stamp()
            self._cmd = (s, w)
            self._cmd_label = label
            self._cmd_t_ns = t
            self._cmd_timed_out = False
            self.recorder.command(t, s, w)
            return True

    def stop(self) -> bool:
        return self.command(0.0, 0.0, self._cmd_label if self._is_stop(self._cmd) else "stop")

    def estop(self) -> None:
        """Latched: setpoints hold from now on, whatever the commands, until `rearm()`. The host latches
        first; if the bus then cannot pass the e-stop on, it is told to disarm and the error is raised."""
        with self._lock:
            self._go(State.ESTOP, "estop")
            try:
                self.bus.estop()
            except Exception as exc:
                self._event("estop_not_sent", {"error": describe(exc)})
                self._disarm_bus()
                raise

    def arm(self) -> None:
        with self._lock:
            if self.sm.latched:
                raise RuntimeError(f"runtime is in {self.sm.state.value}: call rearm() to clear the latch")
            if self.sm.state == State.DISARMED:
                self.bus.arm()
                self.gen = None  # the ramp starts from the measured pose on the next tick
                # a command from before (given while disarmed, e-stopped or faulted) is forgotten: after
                # an arm the robot walks only on a command given from now on
                self._cmd_t_ns = None
                self._cmd_timed_out = False
                self.selector.reset()
                self.pi.reset()
                self._go(State.ARMING, "arm")

    def rearm(self) -> None:
        """The explicit re-arm that clears an e-stop or fault: disarmed, then arming from the measured pose."""
        with self._lock:
            if self.sm.latched:
                self._go(State.DISARMED, "rearm")
            self.arm()

    def disarm(self) -> None:
        with self._lock:
            if self.sm.armed:
                error = self._disarm_bus()
                if error is None:
                    self._go(State.DISARMED, "disarm")
                else:
                    self._go(State.FAULT, error)

    @property
    def state(self) -> State:
        return self.sm.state

    # -- driving the loop ----------------------------------------------------------------------------
    def spin(self, duration_s: float, before: Callable[[float], None] | None = None, progress=None) -> int:
        """Run the control loop for `duration_s` (simulated in lockstep, wall-clock otherwise).

        Without `before`, the command in force when the spin starts is held for its whole length: the
        caller is blocked in here and cannot re-issue it, so the dead-man timeout could only fire as a false
        alarm (`rt.command(0.05, 0.0); rt.spin(5.0)` walks for 5 s). With `before(t)` the callback is the
        controller and the timeout applies. If `before` raises, the robot ramps to rest, disarms and
        latches a fault, and then the exception is raised here."""
        n = int(round(duration_s * self.cfg.rate_hz))
        failed: list[Exception] = []
        if before is None:
            with self._lock:
                hold = self._cmd_t_ns is not None and not self._cmd_timed_out

            def step(t: float) -> None:
                if hold:
                    with self._lock:
                        if not self._cmd_timed_out:
                            self._cmd_t_ns = self._stamp()
        else:
            def step(t: float) -> None:
                if failed:
                    return
                try:
                    before(t)
                except Exception as exc:
                    failed.append(exc)
                    with self._lock:
                        self._software_fault(f"the command callback raised {describe(exc)}")

        def until() -> bool:
            return bool(failed) and not self.sm.armed

        done = self.loop.run(n, before=step, until=until, progress=GuardedProgress(progress))
        if failed:
            limit = int(self.cfg.ramp_s * self.cfg.rate_hz) + 2
            done += self.loop.run(limit, until=until)
            raise failed[0]
        return done

    def step(self) -> None:
        """One tick (lockstep use)."""
        self.loop.run(1)

    def start(self) -> None:
        """Run the loop in a background thread until `stop_background()` or `close()`."""
        if self._thread is not None:
            return
        self._stop_thread.clear()

        def body():
            while not self._stop_thread.is_set():
                self.loop.run(1_000_000, until=self._stop_thread.is_set)

        self._thread = threading.Thread(target=body, name="dyret-runtime", daemon=True)
        self._thread.start()

    def stop_background(self) -> None:
        if self._thread is not None:
            self._stop_thread.set()
            self._thread.join()
            self._thread = None

    # -- one tick ------------------------------------------------------------------------------------
    def tick(self, t_ns: int, dt: float) -> int:
        """Returns the compute time (ns) spent outside the bus. Never raises (an Exception): whatever
        fails inside a tick becomes a fault (`_tick_failed`), and the loop goes on ticking the ramp to rest."""
        t_begin = time.perf_counter_ns()
        bus_ns = [0]
        with self._lock:
            self._in_tick = True
            try:
                self._tick(t_ns, dt, bus_ns)
            except Exception as exc:
                try:
                    self._tick_failed(exc)
                except Exception:  # the fault handling itself failed: disarm, latch, nothing more
                    self._disarm_bus()
                    self.sm.go(State.FAULT, f"{self._stage or 'the tick'} raised {describe(exc)}")
            finally:
                self._in_tick = False
        return time.perf_counter_ns() - t_begin - bus_ns[0]

    def _tick(self, t_ns: int, dt: float, bus_ns: list[int]) -> None:
        self.t_ns = t_ns
        if self._t0_ns is None:
            self._t0_ns = t_ns
        b0 = time.perf_counter_ns()
        self._stage = "bus.receive"
        js = self.bus.receive()
        self._stage = "bus.body"
        body = self.bus.body()
        bus_ns[0] += time.perf_counter_ns() - b0
        self._stage = "reading the robot state"
        self._read_state(t_ns, js, body)
        self._stage = "computing the setpoint (library contents)"
        raw = self._setpoint(t_ns, dt)
        self._stage = "the safety layer"
        sp = self.safety.filter(raw)
        self._stage = "advancing the gait clock (library contents)"
        if self.gen is not None:
            self.gen.advance(dt)
        self.last_setpoint = sp
        self._seq += 1
        b0 = time.perf_counter_ns()
        self._stage = "bus.send"
        self.bus.send(JointCommand(t_ns, sp, self._seq))
        bus_ns[0] += time.perf_counter_ns() - b0
        if self._ramp_done and self._fault_ramp is not None:
            self._fault(self._fault_ramp)
        self._stage = "bookkeeping"
        self._record(t_ns, sp, js, body)

    def _read_state(self, t_ns: int, js, body) -> None:
        if js is not None:
            if np.all(np.isfinite(js.position)):
                self.measured = np.asarray(js.position, dtype=np.float64)
                self._last_js_t = t_ns
            elif self.sm.armed:
                self._fault("non-finite joint state from the bus")
        if self.sm.armed:
            # the bus's own diagnosis first: it says more than "no joint state" (e.g. no firmware at all)
            health = self.bus.health()
            self.recorder.bus_health(t_ns, health)  # for the log's /diagnostics
            if not health.ok:
                self._fault("bus unhealthy: " + "; ".join(health.faults))
        if self.sm.armed:
            if self._armed_t is None:  # the first tick after arming starts the telemetry clock
                self._armed_t = t_ns
            seen = max(self._armed_t, self._last_js_t if self._last_js_t is not None else self._armed_t)
            if t_ns - seen > self.cfg.telemetry_timeout_s * 1e9:
                limit = self.cfg.telemetry_timeout_s
                if self._last_js_t is None or self._last_js_t < self._armed_t:
                    self._fault(f"telemetry lost: no joint state from the bus within {limit:g} s of arming")
                else:
                    self._fault(f"telemetry lost: no joint state for {(t_ns - seen) / 1e9:.3f} s "
                                f"(limit {limit:g} s)")
        if body is not None:
            self.achieved.update(body)
            fallen = self.achieved.fallen(body)
            if fallen and self._upright:
                self.falls += 1
                if self.segments:
                    self.segments[-1].falls += 1
                self._event("fall", {"z": float(body.position[2])})
                if self.adaptation is not None and self.selector.current is not None:
                    self.adaptation.fell(self.selector.current)
                if self.sm.armed:
                    self._fault("fall")
            self._upright = not fallen

    def _hold(self) -> np.ndarray:
        if self.last_setpoint is not None:
            return self.last_setpoint
        if self.measured is not None:
            return self.measured
        return self.rest

    def _is_stop(self, cmd: tuple[float, float]) -> bool:
        e = self.cfg.stop_epsilon
        return abs(cmd[0]) <= e and abs(cmd[1]) <= e

    def _setpoint(self, t_ns: int, dt: float) -> np.ndarray:
        st = self.sm.state
        if st not in ARMED:
            return self._hold()
        if self._fault_ramp is not None:  # a software fault: ramp to rest on fixed poses, then disarm
            if self.gen is None:
                self._fault(self._fault_ramp)
                return self._hold()
            self._ramp_done = not self.gen.fading  # this tick sends the rest pose: disarm once it is out
            return self.gen.output()
        c = self.cfg
        if st == State.ARMING:
            if self.gen is None:
                if self.measured is None:
                    return self._hold()
                self.gen = GaitGenerator(pose_source(self.measured, "measured"), self.gait_period_s)
                self.gen.fade_to(pose_source(self.rest, "rest"), c.ramp_s)
                if self.safety.previous is None:  # after a rearm the rate limit holds from the last setpoint
                    self.safety.reset_reference(self.measured)
            elif not self.gen.fading:
                self._go(State.STANDING, "ramped to rest")
                st = State.STANDING
        if st == State.ARMING:  # a command waits for the ramp: its timeout starts when it can be acted on
            return self.gen.output()
        fresh = self._cmd_t_ns is not None and (t_ns - self._cmd_t_ns) <= c.command_timeout_s * 1e9
        if self._cmd_t_ns is not None and not fresh and not self._cmd_timed_out:
            self._cmd_timed_out = True
            if self.segments:
                self.segments[-1].timeouts += 1
            age = (t_ns - self._cmd_t_ns) / 1e9
            self._event("command_timeout", {"age_s": age})
            if st in (State.STARTING, State.WALKING) and not self._is_stop(self._cmd):
                self._notice(f"no fresh command for {age:.2f} s (timeout {c.command_timeout_s:g} s): "
                             f"ramping to rest")
        go = fresh and not self._is_stop(self._cmd)

        if st == State.STANDING and go:
            self.gen = GaitGenerator(pose_source(self._hold() if self.measured is None else self.measured,
                                                 "measured"), self.gait_period_s)
            self._start_walking(c.ramp_s)
        elif st in (State.STARTING, State.WALKING):
            if not go:
                self._stop_walking()
            else:
                self._select(t_ns, dt)
                if st == State.STARTING and not self.gen.fading:
                    self._go(State.WALKING, "ramped into the gait")
                    self._walk_since_ns = t_ns
        elif st == State.STOPPING:
            if go:
                self._start_walking(c.ramp_s)
            elif not self.gen.fading:
                self._go(State.STANDING, "ramped to rest")
        if self.gen is None:
            return self._hold()
        return self.gen.output()

    def _start_walking(self, window_s: float) -> None:
        self.selector.reset()
        self.pi.reset()
        sel = self._selection(0.0, allow_pi=False)
        self._switch_to(sel, window_s)
        self._go(State.STARTING, "command")

    def _stop_walking(self) -> None:
        reason = "command timeout" if self._cmd_timed_out else "stop command"
        self.gen.fade_to(pose_source(self.rest, "rest"), self.cfg.ramp_s)
        if self.current_primitive is not None:
            self.recorder.switch(self.t_ns, self.current_primitive, "rest", {"reason": reason})
        self.current_primitive = None
        self.selector.reset()
        self.pi.reset()
        self._go(State.STOPPING, reason)

    def _selection(self, dt: float, allow_pi: bool = True):
        speed, turn = self._cmd
        command_z = z = self.selector.normalise(turn, speed)
        adapt = self.adaptation is not None
        meas = self._cycle_sample() if allow_pi and (self.cfg.closed_loop or adapt) else None
        if self.cfg.closed_loop or (adapt and self.cfg.adapt_trim):
            if meas is not None:
                # under adaptation the PI only trims the target between the gaits the model picks from
                self.pi.update(z, meas, self.selector.current, pin=not adapt)
            z = self.pi.target(z)
        self.target_z = z
        if adapt:
            sel = self._adapted(command_z, z, meas, start=not allow_pi)
        elif self.cfg.closed_loop and self.pi.pinned is not None:
            sel = self.selector.pin(self.pi.pinned, z)
        else:
            sel = self.selector.select_normalised(z)
        if sel.newly_saturated:
            t, s = self.selector.denormalise(self.selector.points[sel.index])
            msg = (f"command speed {speed:.3f} m/s, turn rate {turn:.3f} rad/s is beyond what library "
                   f"'{self.library.name}' can do: saturating to primitive {sel.primitive.id} "
                   f"(speed {s:.3f} m/s, turn rate {t:.3f} rad/s)")
            self._event("saturated", {"speed": speed, "turn_rate": turn, "primitive": sel.primitive.id})
            self._notice(msg)
        if sel.saturated and self.segments:
            self.segments[-1].saturated = True
        return sel

    def _cycle_sample(self) -> np.ndarray | None:
        """One sample per whole gait cycle of one primitive, after its cross-fade (closed_loop.py): the
        achieved (turn rate, speed), normalised, when a cycle has just completed, else None."""
        steady = self.sm.state == State.WALKING and not self.gen.fading
        wait = self.gait_period_s * (self.cfg.pi_settle_cycles if self.pi.fresh else 1.0)
        if not (steady and self.t_ns - self._walk_since_ns >= wait * 1e9 - 1):
            return None
        self._walk_since_ns = self.t_ns
        self.pi.fresh = False
        return self.selector.normalise(self.achieved.mean_turn_rate, self.achieved.mean_speed)

    def _adapted(self, command_z: np.ndarray, z: np.ndarray, meas: np.ndarray | None, start: bool):
        """Adaptation (adaptation.py): learn from each steady cycle, pick by the learned behaviour; a start
        from standing is chosen by (and learned into) the start pool until the first switch."""
        a = self.adaptation
        a.phase(start)
        if meas is not None and self.selector.current is not None:
            a.observe(self.selector.current, command_z, meas)
        return a.select(self.selector, z)

    def _select(self, t_ns: int, dt: float) -> None:
        sel = self._selection(dt)
        if sel.primitive.id != self.current_primitive:
            self._switch_to(sel, self.cfg.blend_s)

    def _switch_to(self, sel, window_s: float) -> None:
        p = sel.primitive
        self.recorder.switch(self.t_ns, self.current_primitive, p.id,
                             {"distance": sel.distance, "saturated": sel.saturated,
                              "target_turn_rate": self.selector.denormalise(self.target_z)[0],
                              "target_speed": self.selector.denormalise(self.target_z)[1]})
        if self.current_primitive is not None:
            self.switches += 1
            if self.segments:
                self.segments[-1].switches += 1
        self.current_primitive = p.id
        if self.segments:
            self.segments[-1].use(p.id)
        self.gen.fade_to(primitive_source(p), window_s)
        self.pi.fresh = True  # the next PI sample waits for the new primitive to settle
        self._walk_since_ns = self.t_ns + int(window_s * 1e9)

    # -- bookkeeping ---------------------------------------------------------------------------------
    def _go(self, new: State, reason: str) -> None:
        old, now = self.sm.go(new, reason)
        if old != now:
            if now == State.ARMING:
                self._armed_t = None
            if now == State.STANDING and old == State.ARMING and self._cmd_t_ns is not None \
                    and not self._cmd_timed_out:
                # the dead-man counts from when the runtime can act on a command, not from while it armed
                self._cmd_t_ns = max(self._cmd_t_ns, self.t_ns)
            if now not in ARMED:
                self.gen = None
                self.current_primitive = None
                self._fault_ramp = None
                self._ramp_done = False
            self._event("state", {"from": old.value, "to": now.value, "reason": reason})
            if self.segments:
                self.segments[-1].state(now.value)

    def _disarm_bus(self) -> str | None:
        """Tell the bus to disarm; the reason it could not, if it raised."""
        try:
            self.bus.disarm()
        except Exception as exc:
            return f"bus.disarm raised {describe(exc)}"
        return None

    def _fault(self, reason: str) -> None:
        """A fault that disarms now: the robot's state is unknown (telemetry, bus health, a fall)."""
        if self.sm.state != State.FAULT:
            error = self._disarm_bus()
            self._go(State.FAULT, reason if error is None else f"{reason}; {error}")

    def _software_fault(self, reason: str) -> None:
        """A fault of the software around the robot (library contents, a callback, an exception from the
        bus): the robot itself is fine, so ramp to rest from the last setpoint (fixed poses only: the gait
        that failed is not used again) and disarm when the ramp ends. A second one during the ramp, or one
        while nothing is armed, disarms at once."""
        self._event("software_fault", {"reason": reason})
        if not self.sm.armed:
            if not self.sm.latched:
                self._go(State.FAULT, reason)
            return
        if self._fault_ramp is not None:
            self._fault(f"{self._fault_ramp}; then {reason}")
            return
        self._fault_ramp = reason
        self.gen = GaitGenerator(pose_source(self._hold(), "hold"), self.gait_period_s)
        self.gen.fade_to(pose_source(self.rest, "rest"), self.cfg.ramp_s)
        if self.current_primitive is not None:
            self.recorder.switch(self._stamp(), self.current_primitive, "rest", {"reason": "fault"})
        self.current_primitive = None
        if self.sm.state in (State.STARTING, State.WALKING):
            self._go(State.STOPPING, f"fault: {reason}")
        self._notice(f"fault: {reason}; ramping to rest, then disarming")

    def _tick_failed(self, exc: Exception) -> None:
        self._software_fault(f"{self._stage or 'the tick'} raised {describe(exc)}")

    def _stamp(self) -> int:
        """The time a record made now carries: the tick's time inside a tick, the loop's clock outside
        one (simulated time in lockstep, the monotonic clock in real time). One clock for every record."""
        return self.t_ns if self._in_tick else self.loop.now()

    def _event(self, kind: str, info: dict) -> None:
        self.events[kind] = self.events.get(kind, 0) + 1
        self.recorder.event(self._stamp(), kind, info)

    def _notice(self, message: str) -> None:
        """Tell the operator (the CLI prints it); a notice sink that raises is dropped, never the loop."""
        if self.on_notice is None:
            return
        try:
            self.on_notice(printable(message, 400))
        except Exception:
            self.on_notice = None
            self.events["notice_failed"] = self.events.get("notice_failed", 0) + 1

    def _logging_stopped(self, method: str, reason: str) -> None:
        """The guard's report of a recorder failure: the run goes on unlogged, and says so."""
        t = self._stamp()
        self._logging_stopped_s = 0.0 if self._t0_ns is None else (t - self._t0_ns) / 1e9
        self.events["logging_stopped"] = self.events.get("logging_stopped", 0) + 1
        msg = (f"logging stopped at {self._logging_stopped_s:.2f} s (recorder.{method}: {reason}); "
               f"the robot keeps running, unlogged")
        if self.on_notice is not None:
            self._notice(msg)
        else:
            warnings.warn(msg, RuntimeWarning, stacklevel=2)

    def _clamp_event(self, kind: str, info: dict) -> None:
        if self.segments:
            seg = self.segments[-1]
            seg.clamps[info["kind"]] = seg.clamps.get(info["kind"], 0) + len(info["joints"])
        self._event(kind, info)

    def _timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        if overrun and self.segments:
            self.segments[-1].overruns += 1
        self.recorder.loop_timing(t_ns, period_ns, jitter_ns, overrun)

    def _new_segment(self, speed: float, turn: float, label: str) -> None:
        t = 0.0 if self._t0_ns is None else max(0.0, (self._stamp() - self._t0_ns) / 1e9)
        seg = Segment(self.segments.count, label, t, speed, turn, self.settle_s, t_end_s=t)
        seg.use(self.current_primitive)
        seg.state(self.sm.state.value)
        self.segments.append(seg)
        self.pi.reset()  # the closed loop's memory is per command
        if self.adaptation is not None:
            self.adaptation.reset_command()  # ... adaptation's is not (only the errors against the old one)

    def _record(self, t_ns: int, sp: np.ndarray, js, body) -> None:
        rec = self.recorder
        rec.setpoints(t_ns, sp)
        if js is not None:
            rec.joint_state(t_ns, js)
        if body is not None:
            rec.body(t_ns, body)
            if self.achieved.valid:
                rec.achieved(t_ns, self.achieved.mean_speed, self.achieved.mean_turn_rate)
        if self.segments and self.achieved.valid and self._t0_ns is not None:
            a = self.achieved
            self.segments[-1].add((t_ns - self._t0_ns) / 1e9, a.speed, a.turn_rate,
                                  a.mean_speed if a.full else None, a.mean_turn_rate if a.full else None)

    # -- the report ----------------------------------------------------------------------------------
    def logging_status(self) -> dict:
        return {"ok": self.recorder.ok, "error": self.recorder.error, "stopped_at_s": self._logging_stopped_s}

    def report(self) -> dict:
        segs = self.segments.to_dicts()
        dur = 0.0 if self._t0_ns is None else (self.t_ns - self._t0_ns) / 1e9 + self.cfg.period_s
        return {
            "library": {"name": self.library.name, "version": self.library.version,
                        "primitives": len(self.library.primitives),
                        "path": str(self.library.path) if self.library.path else None},
            "bus": self.bus.name,
            "rate_hz": self.cfg.rate_hz,
            "closed_loop": self.cfg.closed_loop,
            "adapt": self.adaptation is not None,
            "adaptation": None if self.adaptation is None else self.adaptation.stats(),
            "duration_s": dur,
            "falls": self.falls,
            "switches": self.switches,
            "clamps": {k: self.safety.counts[k] for k in CLAMP_KINDS},
            "commands_rejected": self.commands_rejected,
            "events": dict(self.events),
            "loop": self.loop.stats.to_dict(),
            "final_state": self.sm.state.value,
            "final_reason": self.sm.reason if self.sm.latched else "",
            "logging": self.logging_status(),
            "segments": segs,
            "tracking": self.segments.tracking(segs),
            **({"segments_dropped": self.segments.dropped} if self.segments.dropped else {}),
        }


def play(library: PrimitiveLibrary, bus: Bus, script, config: RuntimeConfig | None = None, recorder=None,
         progress=None, on_notice: Callable[[str], None] | None = None,
         adaptation: Adaptation | None = None) -> dict:
    """Walk `script` (dyretkit.runtime.script.Script) on `bus`; the report of the run. What `dyret run` does."""
    rt = Runtime(library, bus, config, recorder=recorder, on_notice=on_notice, adaptation=adaptation)
    with rt:
        def before(t: float) -> None:
            s = script.at(t)
            rt.command(s.speed, s.turn_rate, s.label)

        rt.spin(script.end, before=before, progress=progress)
        report = rt.report()
    if rt.sm.latched and not report["final_reason"]:  # the stop in close() faulted: the report says so
        report.update(final_state=rt.sm.state.value, final_reason=rt.sm.reason)
    report["logging"] = rt.logging_status()
    return report
