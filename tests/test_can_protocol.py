"""The DBC, the servo-id map, encode/decode round trips, scaling limits and the bus-load budget."""

from __future__ import annotations

import math
import uuid

import can
import numpy as np
import pytest

from dyretkit.bus.can_options import CanOptions
from dyretkit.bus.registry import can_bus
from dyretkit.can import protocol as P
from dyretkit.can.busload import check_budget, classic_bits, fd_time_s, load_table, max_rate, total_load
from dyretkit.can.codec import MALFORMED, UNKNOWN, Codec, EncodeRejected
from dyretkit.can.dbc import load_database, message_rate
from dyretkit.can.generate import doc_path, doc_tables, expected_files, splice_doc, stale
from dyretkit.errors import UserError
from dyretkit.robot import load_meta


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


def test_committed_dbc_c_codec_and_doc_table_are_current():
    assert stale() == [], "run: dyret can generate"


def test_doc_bus_load_table_matches_the_code():
    doc = doc_path().read_text()
    from dyretkit.can.dbc import dbc_path

    assert splice_doc(doc, doc_tables(dbc_path().read_text())) == doc
    # and the numbers in it are the ones the budget check computes
    load = check_budget(load_database(), 100.0)
    assert f"**{100 * load:.2f}**" in doc


def test_dbc_has_the_frames_the_issue_asks_for():
    db = load_database()
    names = {m.name for m in db.messages}
    assert {"ESTOP", "ARM", "HOST_HEARTBEAT", "FW_HEARTBEAT", "SETPOINT_FD"} <= names
    assert {f"SETPOINT_{g}" for g in range(3)} <= names
    fd = db.get_message_by_name("SETPOINT_FD")
    assert fd.is_fd and fd.length <= 64 and len([s for s in fd.signals if s.name.endswith("_position")]) == 12
    for g in range(3):
        m = db.get_message_by_name(f"SETPOINT_{g}")
        assert not m.is_fd and m.length == 8 and message_rate(m) == "control"
    for kind in ("POS", "VEL", "EFF", "STATUS"):
        assert {f"TELEM_{kind}_{g}" for g in range(3)} <= names
    arm = db.get_message_by_name("ARM")
    assert {"watchdog_timeout_ms", "arm_key"} <= {s.name for s in arm.signals}
    assert {"hb_seq"} <= {s.name for s in db.get_message_by_name("FW_HEARTBEAT").signals}
    assert {"hb_seq"} <= {s.name for s in db.get_message_by_name("HOST_HEARTBEAT").signals}
    # every signal has a finite range: nothing is left unchecked ([0|0] would mean no range in cantools)
    for m in db.messages:
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None and s.minimum < s.maximum or s.name == "arm_key"
    # priorities: e-stop beats everything, setpoints beat telemetry
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids["ESTOP"] == min(ids.values())
    assert ids["SETPOINT_2"] < ids["TELEM_POS_0"]


def test_servo_id_map_follows_the_metadata_fl_fr_br_bl(codec):
    meta = load_meta()
    assert meta.servo_ids["br_j0"] == 6 and meta.servo_ids["bl_j0"] == 9
    # canonical joint j carries the value j/100: the frame slot of servo 6 must carry br_j0's value
    canon = np.arange(12) / 100.0
    frames = codec.setpoint_frames(canon, seq=1)
    hw = {}
    for f in frames:
        d = codec.decode(f)
        hw.update({int(k[1:3]): v for k, v in d.values.items() if k.endswith("_position")})
    for joint, sid in meta.servo_ids.items():
        assert hw[sid] == pytest.approx(canon[meta.joint_index(joint)], abs=1e-4), joint
    assert hw[6] == pytest.approx(canon[meta.joint_index("br_j0")])
    assert hw[9] == pytest.approx(canon[meta.joint_index("bl_j0")])
    assert np.allclose(codec.to_canon(codec.to_hw(canon)), canon)


@pytest.mark.parametrize("fd", [False, True])
def test_setpoint_round_trip_within_half_a_step(codec, fd):
    rng = np.random.default_rng(1)
    step = P.POS_FD_SCALE if fd else P.POS_SCALE
    for _ in range(50):
        x = rng.uniform(-1.57, 1.57, 12)
        q = codec.quantise_setpoints(x, fd=fd)
        assert np.max(np.abs(q - x)) <= step / 2 + 1e-12
        assert np.array_equal(codec.quantise_setpoints(q, fd=fd), q)  # quantised values are fixed points


def test_telemetry_round_trip(codec):
    rng = np.random.default_rng(2)
    for kind, lim, scale in (("position", 1.638, P.POS_SCALE), ("velocity", 16, P.VEL_SCALE),
                             ("effort", 12, P.EFF_SCALE)):
        hw = rng.uniform(-lim, lim, 12)
        got = {}
        for f in codec.telemetry_frames(kind, hw, 77):
            d = codec.decode(f)
            assert d is not None and d.values["tm_seq"] == 77
            got.update({int(k[1:3]): v for k, v in d.values.items() if k.endswith(kind)})
        assert np.max(np.abs(np.array([got[s] for s in range(12)]) - hw)) <= scale / 2 + 1e-12


@pytest.mark.parametrize("bad", [1.5701, -1.58, float("nan"), float("inf")])
def test_out_of_range_setpoint_cannot_be_encoded(codec, bad):
    x = load_meta().rest_pose.copy()
    x[4] = bad
    with pytest.raises(EncodeRejected):
        codec.setpoint_frames(x, seq=0)
    with pytest.raises(EncodeRejected):
        codec.setpoint_frames(x, seq=0, fd=True)


def test_arm_key_and_watchdog_range_cannot_be_encoded_wrong(codec):
    ok = {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 0, "watchdog_timeout_ms": 100}
    codec.encode("ARM", ok)
    for bad in ({"arm_key": 0x5A}, {"watchdog_timeout_ms": 10}, {"watchdog_timeout_ms": 600}):
        with pytest.raises(EncodeRejected):
            codec.encode("ARM", {**ok, **bad})


def test_frames_of_the_wrong_shape_are_refused(codec):
    good = codec.setpoint_frames(load_meta().rest_pose, seq=3)[0]
    assert codec.decode(good) is not None
    short = can.Message(arbitration_id=good.arbitration_id, data=good.data[:7], is_extended_id=False)
    long_fd = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data) + bytes(4), is_fd=True,
                          is_extended_id=False)
    as_fd = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_fd=True, is_extended_id=False)
    extended = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_extended_id=True)
    remote = can.Message(arbitration_id=good.arbitration_id, is_remote_frame=True, dlc=8, is_extended_id=False)
    unknown = can.Message(arbitration_id=0x555, data=good.data, is_extended_id=False)
    assert codec.classify(short)[1] == MALFORMED
    assert codec.classify(long_fd)[1] == MALFORMED
    assert codec.classify(as_fd)[1] == MALFORMED
    assert codec.classify(extended)[1] == UNKNOWN
    assert codec.classify(remote)[1] == MALFORMED
    assert codec.classify(unknown)[1] == UNKNOWN
    fd = codec.setpoint_frames(load_meta().rest_pose, seq=3, fd=True)[0]
    assert codec.classify(fd, fd_bus=True)[0] is not None
    assert codec.classify(fd, fd_bus=False)[1] == MALFORMED  # an FD setpoint on a classic bus is not ours


def test_worst_case_frame_lengths_match_the_references():
    # Davis et al. 2007: 8-byte standard frame 135 bits with worst-case stuffing (111 unstuffed, spec table)
    assert classic_bits(8) == 135
    assert classic_bits(0) == 55
    assert classic_bits(8, extended=True) == 160
    # CAN-FD 64 bytes at 1/5 Mbit/s: about 140-170 us (docs/dyret-spec.md reference numbers)
    assert 140e-6 <= fd_time_s(64, 1e6, 5e6) <= 170e-6
    assert fd_time_s(8, 1e6, 5e6) < classic_bits(8) / 1e6


def test_budget_scales_with_rate_and_errors_with_the_numbers():
    db = load_database()
    l100 = total_load(load_table(db, 100))
    l200 = total_load(load_table(db, 200))
    per_tick = sum(r.load for r in load_table(db, 200) if r.rate_hz == 200) / 2  # at 100 Hz
    assert l200 - l100 == pytest.approx(per_tick)
    # control-rate frames: 3 setpoint + 9 telemetry frames of 135 bits; the IMU's 3 run at its own 100 Hz
    assert per_tick == pytest.approx(12 * 135 * 100 / 1e6)
    imu = [r for r in load_table(db, 200) if r.name.startswith("IMU_")]
    assert [r.rate_hz for r in imu] == [100.0] * 3 and sum(r.load for r in imu) == pytest.approx(3 * 135 * 100 / 1e6)
    hz = max_rate(db)
    assert total_load(load_table(db, hz)) == pytest.approx(0.7)
    check_budget(db, hz * 0.99)
    with pytest.raises(UserError) as err:
        check_budget(db, 500)
    msg = str(err.value)
    assert "85.7 %" in msg and "70 %" in msg and "500 Hz" in msg and f"{hz:.0f} Hz" in msg
    assert not math.isclose(total_load(load_table(db, 100, fd=True)), l100)


def test_canbus_refuses_to_open_over_budget():
    bus = can_bus(interface="virtual", channel=f"t-{uuid.uuid4().hex}", control_period_s=1 / 500)
    with pytest.raises(UserError, match="exceeds the 70 % limit"):
        bus.open()
    # the same rate fits with a higher limit, or on CAN-FD with a fast data phase
    with can_bus(interface="virtual", channel=f"t-{uuid.uuid4().hex}", control_period_s=1 / 500,
                bus_load_limit=0.9) as ok:
        assert ok.bus_load == pytest.approx(0.857, abs=1e-3)


@pytest.mark.parametrize("kwargs,match", [
    ({"log_path": "x.txt"}, "CAN log must end in"),
    ({"control_period_s": 0}, "control period"),
    ({"watchdog_ms": 5}, "watchdog"),
])
def test_bad_options_are_user_errors(kwargs, match):
    with pytest.raises(UserError, match=match):
        CanOptions(**kwargs)


def test_unknown_interface_is_a_user_error():
    with pytest.raises(UserError, match="cannot open CAN interface 'nosuchiface'"):
        can_bus(interface="nosuchiface", channel="x").open()


def test_expected_files_cover_dbc_c_and_doc():
    names = {p.name for p in expected_files()}
    assert {"dyret.dbc", "dyret.h", "dyret.c", "golden_table.h", "can-protocol.md"} <= names
