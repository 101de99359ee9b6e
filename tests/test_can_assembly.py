"""`protocol.SequenceAssembler`: one rule, both ends. A sample made of several frames is used only when
every part of one sequence number is in; a lost frame costs that sample and no other, and never mixes two
samples. The first two emulator/host tests fail on the copies each end had before (they kept the oldest
partial samples and dropped every new one, and the host kept a partial sample for its number's next lap)."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest

from dyretkit.bus.registry import can_bus
from dyretkit.can import protocol as P
from dyretkit.can.codec import Codec
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.robot import load_meta

REST = load_meta().rest_pose
CODEC = Codec()


def _assembler(parts: int = 3):
    counts: dict[str, int] = {}

    def count(name: str) -> None:
        counts[name] = counts.get(name, 0) + 1

    return P.SequenceAssembler(parts, count, "stale", "incomplete"), counts


def test_a_sample_completes_only_with_all_its_parts_and_older_ones_are_stale():
    asm, counts = _assembler()
    assert asm.add(7, 0, "a") is None and asm.add(7, 1, "b") is None
    assert asm.add(7, 2, "c") == {0: "a", 1: "b", 2: "c"} and asm.last == 7
    assert asm.add(7, 0, "again") is None and asm.add(6, 0, "older") is None
    assert counts == {"stale": 2}
    assert asm.add(250 + 6 & 0xFF, 0, "x") is None  # 255 behind 7 is behind, not the next lap
    assert counts["stale"] == 3


def test_the_newest_partial_samples_are_kept():
    asm, counts = _assembler()
    for seq in range(1, 6):  # five samples, each missing a frame: the oldest one goes
        asm.add(seq, 0, seq)
        asm.add(seq, 1, seq)
    assert counts == {"incomplete": 1}
    assert asm.add(5, 2, 5) == {0: 5, 1: 5, 2: 5}  # the newest was kept, and completes
    assert counts == {"incomplete": 4}  # completing 5 drops 2..4: they can never be used now


def test_a_partial_sample_does_not_survive_into_its_numbers_next_lap():
    asm, _ = _assembler()
    asm.add(10, 0, "old")
    asm.add(10, 1, "old")
    asm.add(11, 0, "new")
    asm.add(11, 1, "new")
    assert asm.add(11, 2, "new") is not None
    for seq in range(12, 12 + 254):  # 2.5 s of complete samples later, seq 10 comes round again
        for part in range(3):
            asm.add(seq & 0xFF, part, "lap")
    assert asm.add(10, 2, "lap2") is None  # one part of the new lap: nothing of the old one is left


def test_a_single_frame_sample_is_whole_or_stale():
    asm, counts = _assembler()
    asm.add(3, 0, "partial")
    assert asm.whole(3) and asm.last == 3 and not asm.whole(3)
    assert counts == {"stale": 1}


@pytest.fixture
def emulator():
    ch = f"t-{uuid.uuid4().hex}"
    host, fw_bus = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    emu = FirmwareEmulator(fw_bus, None, control_period_s=0.01, codec=CODEC, clock=lambda: 0)
    emu.handle(CODEC.encode("ARM", {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 0,
                                    "watchdog_timeout_ms": 100}))
    yield emu
    host.shutdown()
    fw_bus.shutdown()


def test_emulator_applies_a_complete_set_after_five_with_a_frame_lost(emulator):
    for seq in range(1, 6):
        for frame in CODEC.setpoint_frames(REST, seq)[:2]:  # the third frame of each set is lost
            emulator.handle(frame)
    assert emulator.counters.get("setpoint_sets", 0) == 0
    for frame in CODEC.setpoint_frames(REST + 0.001, 6):
        emulator.handle(frame)
    assert emulator.counters["setpoint_sets"] == 1 and emulator.last_sp_seq == 6


def _telemetry(seq: int, x: np.ndarray) -> list[can.Message]:
    hw = CODEC.to_hw(x)
    return [f for kind in ("position", "velocity", "effort")
            for f in CODEC.telemetry_frames(kind, hw if kind == "position" else np.zeros(12), seq)]


def test_host_never_builds_a_joint_state_from_two_laps():
    bus = can_bus(interface="virtual", channel=f"t-{uuid.uuid4().hex}", heartbeat_timeout_s=3600,
                  telemetry_timeout_s=3600)
    with bus:
        old = REST + 0.1
        for frame in _telemetry(10, old)[1:]:  # set 10 without its first frame
            bus.on_frame(frame)
        for seq in range(11, 11 + 255):  # every other number, complete, on the same pose
            for frame in _telemetry(seq & 0xFF, REST):
                bus.on_frame(frame)
        assert bus.telemetry.last == 9  # 11 + 254 wraps to 9
        lap = _telemetry(10, REST)
        bus.on_frame(lap[0])  # the first frame of set 10's next lap
        assert bus.receive().position == pytest.approx(REST, abs=1e-3)  # not set 10 completed from 2.5 s ago
        for frame in lap[1:]:
            bus.on_frame(frame)
        assert bus.telemetry.last == 10
        np.testing.assert_allclose(bus.receive().position, REST, atol=1e-3)
        assert bus.health().counters.get("incomplete_telemetry", 0) == 1
