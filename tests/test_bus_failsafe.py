"""The host's fail-safe on a scripted clock: every time-out fires after its limit and not before, every
fault asks for one safe stop, a re-arm clears only what has recovered, and a long silence stays one
reason. No bus, no thread, no sleep: the policy is `HostFailsafe`, fed times and observations."""

from __future__ import annotations

from dyretkit.bus.failsafe import ERROR_FRAMES_PER_S, TX_FAIL_TICKS, FailsafeLimits, HostFailsafe
from dyretkit.can import protocol as P

MS = 1_000_000
LIMITS = FailsafeLimits(telemetry_timeout_ns=100 * MS, heartbeat_timeout_ns=350 * MS,
                        where="virtual channel x")


def _alive(fs: HostFailsafe, t: int) -> None:
    fs.telemetry(t)
    fs.heartbeat(t, P.PROTOCOL_VERSION)


def test_telemetry_timeout_fires_after_the_limit_not_at_it():
    fs = HostFailsafe(LIMITS, now_ns=0)
    _alive(fs, 10 * MS)
    fs.check(110 * MS, bus_off=False)
    assert fs.faults == []
    fs.check(111 * MS, bus_off=False)
    assert fs.faults == ["telemetry timeout: none for 101 ms (limit 100 ms)"]
    assert fs.take_safe_stop() and not fs.take_safe_stop()  # one safe stop per fault


def test_silence_from_opening_names_the_interface():
    fs = HostFailsafe(LIMITS, now_ns=5 * MS)
    fs.check(105 * MS, bus_off=False)
    assert not fs.faults
    fs.check(106 * MS, bus_off=False)
    assert "within 100 ms of opening virtual channel x" in fs.faults[0]


def test_lockstep_does_not_time_telemetry_but_times_heartbeats():
    fs = HostFailsafe(FailsafeLimits(100 * MS, 350 * MS, watch_telemetry=False), now_ns=0)
    fs.check(350 * MS, bus_off=False)
    assert not fs.faults
    fs.check(351 * MS, bus_off=False)
    assert fs.faults == ["firmware heartbeat lost: none for 351 ms (limit 350 ms)"]


def test_a_long_silence_stays_one_reason_per_cause():
    fs = HostFailsafe(LIMITS, now_ns=0)
    _alive(fs, 0)
    for k in range(1, 100_000):  # 1000 s of ticks without a word from the firmware
        fs.check(k * 10 * MS, bus_off=False)
    assert len(fs.faults) == 2 and fs.fault_count == 2
    assert fs.take_safe_stop() and not fs.take_safe_stop()


def test_error_frames_fault_as_a_burst_within_one_second_and_bus_off_at_once():
    fs = HostFailsafe(LIMITS, now_ns=0)
    for k in range(ERROR_FRAMES_PER_S - 1):
        fs.error_frame(k * 100 * MS, bus_off=False)  # 9 within 0.8 s
    fs.error_frame(1000 * MS, bus_off=False)  # the first one is now a second old: still 9 in the window
    assert not fs.faults
    fs.error_frame(1001 * MS, bus_off=False)
    assert fs.faults == [f"bus errors: {ERROR_FRAMES_PER_S} error frames within 1 s"]
    fs.error_frame(1002 * MS, bus_off=True)
    assert fs.faults[-1] == "bus-off (error frame)"
    _alive(fs, 1003 * MS)
    fs.check(1003 * MS, bus_off=True)  # the controller's own state says bus-off
    assert fs.faults[-1] == "bus-off"


def test_frames_that_cannot_be_sent_fault_after_three_ticks_in_a_row():
    fs = HostFailsafe(LIMITS, now_ns=0)
    for _ in range(TX_FAIL_TICKS - 1):
        fs.transmitted(False, "queue full")
    fs.transmitted(True)
    for _ in range(TX_FAIL_TICKS - 1):
        fs.transmitted(False, "queue full")
    assert not fs.faults
    fs.transmitted(False, "queue full")
    assert fs.faults == ["bus error: frames not sent for 3 ticks (queue full)"]


def test_another_protocol_version_faults():
    fs = HostFailsafe(LIMITS, now_ns=0)
    fs.heartbeat(0, P.PROTOCOL_VERSION + 1)
    assert fs.faults == [f"firmware speaks protocol v{P.PROTOCOL_VERSION + 1}, host v{P.PROTOCOL_VERSION}"]


def test_a_rearm_clears_faults_only_once_the_cause_is_gone():
    fs = HostFailsafe(LIMITS, now_ns=0)
    _alive(fs, 0)
    fs.check(200 * MS, bus_off=False)
    assert fs.faults and not fs.clear_if_recovered(200 * MS, bus_off=False)
    _alive(fs, 210 * MS)
    assert not fs.clear_if_recovered(220 * MS, bus_off=True)  # the bus is still off
    assert fs.clear_if_recovered(220 * MS, bus_off=False) and fs.faults == []
    fs.check(400 * MS, bus_off=False)  # the same cause again is a new fault, with its own safe stop
    fs.take_safe_stop()
    assert len(fs.faults) == 1 and fs.fault_count == 2


def test_host_heartbeat_is_due_every_period():
    fs = HostFailsafe(LIMITS, now_ns=0)
    period = int(P.HEARTBEAT_PERIOD_S * 1e9)
    due = [t for t in range(0, 5 * period, 10 * MS) if fs.heartbeat_due(t)]
    assert due == [0, period, 2 * period, 3 * period, 4 * period]


def test_a_timeout_with_stale_telemetry_arriving_says_so():
    """Decision 0036: a node that sent one telemetry set 100 sequence numbers ahead made the firmware's own
    frames stale, and the time-out said only "none for 106 ms", as if the firmware were dead."""
    fs = HostFailsafe(LIMITS, now_ns=0)
    _alive(fs, 10 * MS)
    for _ in range(9):
        fs.stale_telemetry()
    fs.check(111 * MS, bus_off=False)
    assert fs.faults == ["telemetry timeout: none for 101 ms (limit 100 ms); 9 frames came stale meanwhile "
                         "(behind the newest set's sequence number: another node sending telemetry?)"]
    fs = HostFailsafe(LIMITS, now_ns=0)
    fs.stale_telemetry()
    _alive(fs, 10 * MS)  # a complete set since: those were not why
    fs.check(111 * MS, bus_off=False)
    assert fs.faults == ["telemetry timeout: none for 101 ms (limit 100 ms)"]
