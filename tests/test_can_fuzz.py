"""Property-based fuzzing of both decoders with random ids, lengths, flags and bytes: nothing crashes,
and nothing unsafe is accepted (no out-of-range value, no arming without the key, no target beyond the
joint limits)."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dyretkit.bus.registry import can_bus
from dyretkit.can import protocol as P
from dyretkit.can.codec import Codec
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.robot import load_meta

CODEC = Codec()
META = load_meta()
OUR_IDS = sorted(m.frame_id for m in CODEC.db.messages)
FD_LENGTHS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64]


@st.composite
def frames(draw):
    fd = draw(st.booleans())
    extended = draw(st.booleans())
    # half the time one of our ids, so the decoders' checks are reached, not just the id lookup
    if draw(st.booleans()):
        fid = draw(st.sampled_from(OUR_IDS))
    else:
        fid = draw(st.integers(0, 0x1FFFFFFF if extended else 0x7FF))
    n = draw(st.sampled_from(FD_LENGTHS)) if fd else draw(st.integers(0, 8))
    data = draw(st.binary(min_size=n, max_size=n))
    return can.Message(arbitration_id=fid, data=data, is_extended_id=extended, is_fd=fd,
                       is_error_frame=draw(st.integers(0, 20)) == 0)


def _arm_is_valid(msg: can.Message) -> bool:
    """Independent of cantools: a valid arm frame by the protocol doc."""
    d = bytes(msg.data)
    return (msg.arbitration_id == P.ID_ARM and not msg.is_extended_id and not msg.is_fd and len(d) == 5
            and d[0] == 1 and d[1] == P.ARM_KEY and 20 <= int.from_bytes(d[3:5], "little") <= 500)


@settings(max_examples=600, deadline=None)
@given(frames(), st.booleans())
def test_codec_never_crashes_and_accepts_only_in_range_values(msg, fd_bus):
    d, reason = CODEC.classify(msg, fd_bus=fd_bus)
    if d is None:
        assert reason in ("unknown_frames", "malformed_frames", "error_frames")
        return
    m = CODEC.message(d.name)
    assert m.frame_id == msg.arbitration_id and not msg.is_extended_id and not msg.is_error_frame
    assert len(msg.data) == m.length and bool(msg.is_fd) == m.is_fd
    for s in m.signals:
        assert s.minimum - 1e-9 <= d.values[s.name] <= s.maximum + 1e-9
    if d.name.startswith("SETPOINT"):
        pos = [v for k, v in d.values.items() if k.endswith("_position")]
        assert all(-1.57 - 1e-9 <= v <= 1.57 + 1e-9 for v in pos)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(frames(), min_size=1, max_size=30), st.booleans())
def test_emulator_survives_garbage_and_never_arms_or_moves_out_of_limits(msgs, fd):
    fw_bus = can.Bus(interface="virtual", channel=f"fz-{uuid.uuid4().hex}")
    emu = FirmwareEmulator(fw_bus, None, control_period_s=0.01, codec=CODEC, clock=lambda: 0, fd=fd)
    try:
        for msg in msgs:
            was = emu.state
            emu.handle(msg)
            if emu.state == P.FwState.ACTIVE and was != P.FwState.ACTIVE:
                assert _arm_is_valid(msg)
            assert np.all(emu.target >= META.lower - 1e-9) and np.all(emu.target <= META.upper + 1e-9)
            assert np.all(np.isfinite(emu.command()))
        emu.tick()
    finally:
        fw_bus.shutdown()


@pytest.fixture(scope="module")
def host():
    bus = can_bus(interface="virtual", channel=f"fz-{uuid.uuid4().hex}", heartbeat_timeout_s=3600,
                 telemetry_timeout_s=3600)
    bus.open()
    yield bus
    bus.close()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(msgs=st.lists(frames(), min_size=1, max_size=30))
def test_host_survives_garbage_and_its_joint_state_stays_in_range(host, msgs):
    before = host.health().counters.get("frames_received", 0)
    for msg in msgs:
        host.on_frame(msg)  # what the notifier thread does, called directly so every frame is seen
    js = host.receive()
    assert host.health().counters["frames_received"] == before + len(msgs)
    if js is not None:
        assert np.all(np.abs(js.position) <= P.POS_TELEM_LIMIT + 1e-9)
        assert np.all(np.abs(js.velocity) <= P.VEL_LIMIT + 1e-9)
        assert np.all(np.abs(js.effort) <= P.EFF_LIMIT + 1e-9)


@st.composite
def random_sets(draw, base_id: int, count: int = 3):
    """A whole group set (same sequence byte) with random payload bytes: reaches the set assembly."""
    seq = draw(st.integers(0, 255))
    return [can.Message(arbitration_id=base_id + g, data=draw(st.binary(min_size=7, max_size=7)) + bytes([seq]),
                        is_extended_id=False) for g in range(count)]


@settings(max_examples=200, deadline=None)
@given(st.lists(random_sets(P.ID_SETPOINT), min_size=1, max_size=8))
def test_armed_emulator_never_targets_beyond_limits_from_random_setpoint_sets(sets):
    fw_bus = can.Bus(interface="virtual", channel=f"fz-{uuid.uuid4().hex}")
    emu = FirmwareEmulator(fw_bus, None, control_period_s=0.01, codec=CODEC, clock=lambda: 0)
    try:
        emu.handle(CODEC.encode("ARM", {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 0,
                                        "watchdog_timeout_ms": 100}))
        prev = emu.target.copy()
        for s in sets:
            for m in s:
                emu.handle(m)
            assert np.all(emu.target >= META.lower) and np.all(emu.target <= META.upper)
            assert np.all(np.abs(emu.target - prev) <= META.velocity_limit * 0.01 + 1e-12)
            prev = emu.target.copy()
    finally:
        fw_bus.shutdown()


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pos=random_sets(P.ID_TELEM_POS), vel=random_sets(P.ID_TELEM_VEL), eff=random_sets(P.ID_TELEM_EFF))
def test_host_builds_joint_state_only_from_in_range_telemetry(host, pos, vel, eff):
    seq = pos[0].data[7]
    for m in vel + eff:
        m.data[7] = seq
    with host._lock:  # start each example with an empty assembly (the fixture is shared across examples)
        host.telemetry.reset()
    before = host.health().counters.get("telemetry_sets", 0)
    for m in pos + vel + eff:
        host.on_frame(m)
    after = host.health().counters.get("telemetry_sets", 0)
    accepted = [CODEC.decode(m) is not None for m in pos + vel + eff]
    if after > before:
        assert all(accepted)
        js = host.receive()
        assert np.all(np.abs(js.position) <= P.POS_TELEM_LIMIT + 1e-9)
        assert np.all(np.abs(js.velocity) <= P.VEL_LIMIT + 1e-9)
        assert np.all(np.abs(js.effort) <= P.EFF_LIMIT + 1e-9)
