"""Bus load from the DBC, the rates and the bit rates, with worst-case bit stuffing.

Classic CAN (Davis, Burns, Bril, Lukkien 2007, "Controller Area Network (CAN) schedulability analysis:
refuted, revisited and revised", eq. 2): a frame of n data bytes takes at most
    g + 8n + 13 + floor((g + 8n - 1) / 4)  bits,   g = 34 (11-bit id) or 54 (29-bit id),
interframe space included (135 bits for 8 bytes, 11-bit id; 111 without stuffing).

CAN-FD (ISO 11898-1:2015 frame layout): the arbitration phase (SOF, id, RRS, IDE, FDF, res, BRS) and the
tail (CRC delimiter, ACK, EOF, IFS) run at the nominal rate; ESI, DLC, data, stuff count and CRC at the
data rate. Dynamic stuffing at worst adds one bit per 4 in the stuffed fields; the stuff count and the CRC
carry fixed stuff bits (one per 4 bits). This bounds a 64-byte frame at 1/5 Mbit/s to 170 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dyretkit.can.dbc import message_rate
from dyretkit.errors import UserError

DEFAULT_LIMIT = 0.70


def classic_bits(n_bytes: int, extended: bool = False) -> int:
    """Worst-case bits on the wire of a classic frame with `n_bytes` of data, bit stuffing included: the
    budget must hold for the unluckiest payload, not the average one."""
    g = 54 if extended else 34
    return g + 8 * n_bytes + 13 + (g + 8 * n_bytes - 1) // 4


def fd_time_s(n_bytes: int, nominal_bps: float, data_bps: float, extended: bool = False) -> float:
    """Worst-case seconds on the wire of a CAN-FD frame: arbitration at the nominal rate, data phase at
    the data rate, stuffing included."""
    arb = 1 + (29 + 2 if extended else 11) + 1 + 1 + 1 + 1 + 1  # SOF, id (+SRR, IDE), RRS, IDE, FDF, res, BRS
    arb += (arb - 1) // 4
    tail = 1 + 1 + 1 + 7 + 3  # CRC delimiter, ACK slot, ACK delimiter, EOF, IFS
    stuffed = 1 + 4 + 8 * n_bytes  # ESI, DLC, data
    crc = 17 if n_bytes <= 16 else 21
    fixed = 4 + crc  # stuff count (3 + parity) and CRC
    data = stuffed + (stuffed - 1) // 4 + fixed + math.ceil(fixed / 4)
    return (arb + tail) / nominal_bps + data / data_bps


@dataclass(frozen=True)
class LoadRow:
    """One frame's share of the bus at a control rate: a row of the bus-load table in
    docs/can-protocol.md."""

    frame_id: int
    name: str
    sender: str
    length: int
    fd: bool
    rate_hz: float  # 0 for event frames
    frame_us: float
    load: float  # fraction of the bus


def frames_in_use(db, fd: bool):
    """The frames a configuration sends: the classic setpoint frames, or the FD one on an FD bus."""
    for m in db.messages:
        if m.name == "SETPOINT_FD" and not fd:
            continue
        if m.name.startswith("SETPOINT_") and m.name != "SETPOINT_FD" and fd:
            continue
        yield m


def load_table(db, rate_hz: float, bitrate: float = 1_000_000, fd: bool = False,
               data_bitrate: float | None = None) -> list[LoadRow]:
    """One row per frame the configuration sends: its duration at worst-case stuffing and its share of the
    bus. Control-rate frames run at `rate_hz`, fixed-rate ones at the DBC's cycle time, event frames count
    zero."""
    if rate_hz <= 0 or bitrate <= 0:
        raise UserError(f"bus load: rate ({rate_hz} Hz) and bit rate ({bitrate} bit/s) must be positive")
    data_bps = float(data_bitrate or (5_000_000 if fd else bitrate))
    rows = []
    for m in frames_in_use(db, fd):
        if m.is_fd:
            t = fd_time_s(m.length, bitrate, data_bps, m.is_extended_frame)
        else:
            t = classic_bits(m.length, m.is_extended_frame) / bitrate
        kind = message_rate(m)
        hz = rate_hz if kind == "control" else (1000.0 / m.cycle_time if kind == "fixed" and m.cycle_time else 0.0)
        rows.append(LoadRow(m.frame_id, m.name, ",".join(m.senders), m.length, m.is_fd, hz, t * 1e6, hz * t))
    return rows


def total_load(rows: list[LoadRow]) -> float:
    """The bus's busy fraction for these rows (1.0 = saturated)."""
    return sum(r.load for r in rows)


def max_rate(db, bitrate: float = 1_000_000, fd: bool = False, data_bitrate: float | None = None,
             limit: float = DEFAULT_LIMIT) -> float:
    """The highest control rate (Hz) whose load stays within `limit` (load is affine in the rate)."""
    one = total_load(load_table(db, 1.0, bitrate, fd, data_bitrate))
    per_hz = total_load(load_table(db, 2.0, bitrate, fd, data_bitrate)) - one
    fixed = one - per_hz
    return (limit - fixed) / per_hz if per_hz > 0 else math.inf


def check_budget(db, rate_hz: float, bitrate: float = 1_000_000, fd: bool = False,
                 data_bitrate: float | None = None, limit: float = DEFAULT_LIMIT) -> float:
    """The planned load; over `limit` is a UserError that gives the numbers and the way out."""
    if not (0 < limit <= 1):
        raise UserError(f"bus load limit must lie in (0, 1], got {limit}")
    rows = load_table(db, rate_hz, bitrate, fd, data_bitrate)
    load = total_load(rows)
    if load > limit:
        parts: dict[str, float] = {}
        for r in rows:
            kind = r.name.split("_")[0].lower()
            parts[kind] = parts.get(kind, 0.0) + r.load
        split = ", ".join(f"{k} {100 * v:.1f} %" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]) if v)
        raise UserError(
            f"CAN bus load {100 * load:.1f} % exceeds the {100 * limit:.0f} % limit at {rate_hz:g} Hz on "
            f"{bitrate / 1000:g} kbit/s{' CAN-FD' if fd else ''} (worst-case stuffing; {split}); "
            f"max rate within the limit is {max_rate(db, bitrate, fd, data_bitrate, limit):.0f} Hz")
    return load


def markdown_table(db, rate_hz: float, bitrate: float = 1_000_000, fd: bool = False,
                   data_bitrate: float | None = None, limit: float = DEFAULT_LIMIT) -> str:
    """The load table as it appears in docs/can-protocol.md (`dyret can load` prints the same text), so the
    doc's figures are regenerated, never typed."""
    rows = load_table(db, rate_hz, bitrate, fd, data_bitrate)
    mode = (f"CAN-FD {bitrate / 1e6:g}/{(data_bitrate or 5_000_000) / 1e6:g} Mbit/s" if fd
            else f"classic CAN {bitrate / 1e6:g} Mbit/s")
    out = [f"Control rate {rate_hz:g} Hz, {mode}, worst-case bit stuffing:", "",
           "| id | frame | sender | bytes | rate (Hz) | frame (us) | load (%) |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        rate = f"{r.rate_hz:g}" if r.rate_hz else "event"
        out.append(f"| 0x{r.frame_id:03X} | {r.name}{' (FD)' if r.fd else ''} | {r.sender} | {r.length} | "
                   f"{rate} | {r.frame_us:.1f} | {100 * r.load:.2f} |")
    out.append(f"| | **total** | | | | | **{100 * total_load(rows):.2f}** |")
    out.append("")
    out.append(f"Highest control rate within the {100 * limit:.0f} % budget: "
               f"{max_rate(db, bitrate, fd, data_bitrate, limit):.0f} Hz.")
    return "\n".join(out)
