"""Golden frames: byte-exact examples that the Python codec, the C codec and the firmware must all agree on.

The bytes are packed here from raw integers by a plain little-endian bit packer that does not use
cantools, so the file checks cantools' (and the generated C's) layout rather than repeating it. The file
`firmware_iface/golden_frames.txt` is written once per protocol version (`dyret can golden --write`) and
then only read: a change to it is a protocol change. Line format (whitespace separated):

    frame  NAME 0xID DLC HEX sig=value ...   encode(values) == HEX and decode(HEX) == values
    reject NAME 0xID DLC HEX sig ...         decodes, but the named signals are out of range
    short  NAME 0xID DLC HEX                 too short for NAME: must be refused
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dyretkit.can import protocol as P
from dyretkit.can.dbc import firmware_dir, protocol_frames
from dyretkit.robot.metadata import RobotMeta, load_meta

GOLDEN_NAME = "golden_frames.txt"


@dataclass(frozen=True)
class GoldenLine:
    """One line of the golden file. `values` holds every signal for a `frame` line, the offending signals for
    a `reject` line (the value is unused) and nothing for a `short` line."""

    kind: str  # frame | reject | short
    name: str
    frame_id: int
    dlc: int
    data: bytes
    values: dict[str, float]  # frame: every signal; reject: the offending signals (value unused)


def pack_raw(frame: P.Frame, raw: dict[str, int]) -> bytes:
    """Little-endian (Intel) bit packing of raw integers, two's complement for signed signals."""
    word = 0
    for s in frame.signals:
        r = int(raw[s.name])
        word |= (r & ((1 << s.length) - 1)) << s.start
    return word.to_bytes(frame.length, "little")


def _phys(s: P.Sig, raw: int) -> float:
    return raw * s.scale + s.offset


def _frame(frames: dict[str, P.Frame], name: str, raw: dict[str, int]) -> GoldenLine:
    f = frames[name]
    values = {s.name: _phys(s, raw[s.name]) for s in f.signals}
    return GoldenLine("frame", name, f.frame_id, f.length, pack_raw(f, raw), values)


def _group(frames, name: str, kind: str, seq_name: str, first: int, raws: list[int], seq: int) -> GoldenLine:
    raw = {f"s{first + k:02d}_{kind}": r for k, r in enumerate(raws)}
    raw[seq_name] = seq
    return _frame(frames, name, raw)


def golden_lines(meta: RobotMeta | None = None) -> list[GoldenLine]:
    """The golden cases, packed from chosen raw integers: the rest pose, values near the ends of the ranges,
    sequence numbers near 255, out-of-range values that must be rejected and frames too short to decode.
    The committed file is written from this once; a test checks that the code still produces its bytes."""
    meta = meta or load_meta()
    frames = {f.name: f for f in protocol_frames(meta)}
    rest_hw = meta.rest_pose[meta.servo_order()]
    rest_raw = [round(v / P.POS_SCALE) for v in rest_hw]
    out = [_group(frames, f"SETPOINT_{g}", "position", "sp_seq", 4 * g, rest_raw[4 * g:4 * g + 4], 7)
           for g in range(P.GROUPS)]
    out.append(_group(frames, "SETPOINT_0", "position", "sp_seq", 0, [7850, -7850, 0, 1], 255))
    fd_raw = {f"s{s:02d}_position": round(v / P.POS_FD_SCALE) for s, v in enumerate(rest_hw)}
    fd_raw["sp_seq"] = 42
    out.append(_frame(frames, "SETPOINT_FD", fd_raw))
    out.append(_group(frames, "TELEM_POS_1", "position", "tm_seq", 4, [8190, -8190, 123, -1], 200))
    out.append(_group(frames, "TELEM_VEL_0", "velocity", "tm_seq", 0, [100, -100, 8000, -8000], 1))
    out.append(_group(frames, "TELEM_EFF_2", "effort", "tm_seq", 8, [4200, -4200, 0, 6000], 9))
    st = {}
    for k, (t, fb) in enumerate([(110, 0), (0, 1), (255, 8), (140, 15)]):
        st[f"s{k:02d}_temperature"], st[f"s{k:02d}_faults"] = t, fb
    out.append(_frame(frames, "TELEM_STATUS_0", st))
    out.append(_frame(frames, "HOST_HEARTBEAT", {"hb_seq": 3, "host_state": 1, "protocol_version": 1}))
    out.append(_frame(frames, "FW_HEARTBEAT", {"hb_seq": 250, "fw_state": 2, "protocol_version": 1,
                                               "last_setpoint_seq": 17, "watchdog_trips": 1,
                                               "setpoints_clamped": 300, "frames_rejected": 2}))
    arm = {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 4, "watchdog_timeout_ms": 100}
    out.append(_frame(frames, "ARM", arm))
    out.append(_frame(frames, "ARM", {**arm, "arm_request": 0, "arm_seq": 5}))
    out.append(_frame(frames, "ESTOP", {"estop_source": 0, "estop_reason": 7}))
    # one IMU sample (three frames of imu_seq 254): a tilted, turned body, then the ends of the ranges
    out.append(_frame(frames, "IMU_QUAT", {"qw": 7990, "qx": 120, "qy": -300, "qz": 0, "imu_seq": 254}))
    out.append(_frame(frames, "IMU_GYRO", {"gyro_x": 10, "gyro_y": -25, "gyro_z": 32000, "imu_status": 1,
                                           "imu_seq": 254}))
    out.append(_frame(frames, "IMU_ACCEL", {"accel_x": -40, "accel_y": 32000, "accel_z": 1962, "imu_seq": 254}))

    def reject(name: str, base: GoldenLine, bad: dict[str, int]) -> GoldenLine:
        f = frames[name]
        raw = {s.name: round((base.values[s.name] - s.offset) / s.scale) for s in f.signals}
        raw.update(bad)
        return GoldenLine("reject", name, f.frame_id, f.length, pack_raw(f, raw), dict.fromkeys(bad, 0.0))

    out.append(reject("SETPOINT_0", out[0], {"s00_position": 8191}))
    out.append(reject("SETPOINT_1", out[1], {"s05_position": -7851}))
    out.append(reject("SETPOINT_FD", out[4], {"s11_position": 15701}))
    arm_line = next(x for x in out if x.name == "ARM")
    out.append(reject("ARM", arm_line, {"arm_key": 0}))
    out.append(reject("ARM", arm_line, {"watchdog_timeout_ms": 5}))
    out.append(reject("FW_HEARTBEAT", next(x for x in out if x.name == "FW_HEARTBEAT"), {"fw_state": 7}))
    out.append(reject("TELEM_VEL_0", next(x for x in out if x.name == "TELEM_VEL_0"), {"s00_velocity": 8191}))
    out.append(reject("HOST_HEARTBEAT", next(x for x in out if x.name == "HOST_HEARTBEAT"), {"host_state": 5}))
    out.append(reject("IMU_QUAT", next(x for x in out if x.name == "IMU_QUAT"), {"qw": 8001}))
    out.append(reject("IMU_GYRO", next(x for x in out if x.name == "IMU_GYRO"), {"gyro_x": -32001}))
    out.append(reject("IMU_ACCEL", next(x for x in out if x.name == "IMU_ACCEL"), {"accel_z": 32767}))
    out.append(GoldenLine("short", "SETPOINT_0", out[0].frame_id, 7, out[0].data[:7], {}))
    out.append(GoldenLine("short", "ARM", arm_line.frame_id, 4, arm_line.data[:4], {}))
    imu = next(x for x in out if x.name == "IMU_GYRO")
    out.append(GoldenLine("short", "IMU_GYRO", imu.frame_id, 6, imu.data[:6], {}))
    return out


def format_lines(lines: list[GoldenLine]) -> str:
    """The golden file's text, with a header saying who reads it; written once per protocol version."""
    text = [f"# DyRET CAN protocol v{P.PROTOCOL_VERSION} golden frames (see dyretkit/can/golden.py for the format).",
            "# Read by tests/test_can_golden.py (Python) and firmware_iface/test/test_golden.c (C)."]
    for g in lines:
        vals = " ".join(f"{k}={v!r}" if g.kind == "frame" else k for k, v in g.values.items())
        text.append(f"{g.kind} {g.name} 0x{g.frame_id:03X} {g.dlc} {g.data.hex()} {vals}".rstrip())
    return "\n".join(text) + "\n"


def golden_path() -> Path:
    """The committed golden file (firmware_iface/golden_frames.txt) that the Python and C tests both read."""
    return firmware_dir() / GOLDEN_NAME


def read_golden(path: str | Path | None = None) -> list[GoldenLine]:
    """Parse a golden file (the committed one by default); a line of unknown kind raises with file and line,
    since a golden file is a fixed reference and a damaged one must not pass as fewer checks."""
    p = Path(path) if path is not None else golden_path()
    out = []
    for n, line in enumerate(p.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        kind, name, fid, dlc, data, *rest = line.split()
        if kind not in ("frame", "reject", "short"):
            raise ValueError(f"{p}:{n}: unknown kind '{kind}'")
        values = {}
        for item in rest:
            k, _, v = item.partition("=")
            values[k] = float(v) if v else 0.0
        out.append(GoldenLine(kind, name, int(fid, 16), int(dlc), bytes.fromhex(data), values))
    return out
