"""Backends by name, as python-can chooses interfaces by a string. Imports are lazy so that the
loopback user does not pay for CAN and the reverse.

This is also where a command's flags become a backend: `can_bus` groups them into `CanOptions` and, for
`--emulate`, builds the firmware emulator and hands it to the bus as its lockstep peer (the bus itself
does not know the emulator)."""

from __future__ import annotations

import importlib
from dataclasses import fields
from typing import TYPE_CHECKING, Any

from dyretkit.bus.base import Bus
from dyretkit.errors import UserError

if TYPE_CHECKING:
    from dyretkit.bus.can import CanBus
    from dyretkit.robot.imu_noise import ImuNoiseSpec
    from dyretkit.robot.physics import SimRobot

# name -> "module:callable"; each takes keyword options only.
BACKENDS = {
    "loopback": "dyretkit.bus.loopback:LoopbackBus",
    "can": "dyretkit.bus.registry:can_bus",
}


def open_bus(kind: str, **options: Any) -> Bus:
    """Construct (not yet open) the backend `kind` with its keyword options."""
    if kind not in BACKENDS:
        raise UserError(f"unknown bus '{kind}' (known: {', '.join(sorted(BACKENDS))})")
    module, name = BACKENDS[kind].split(":")
    bus: Bus = getattr(importlib.import_module(module), name)(**options)
    return bus


def can_bus(*, emulate: bool = False, robot: SimRobot | None = None, femur_mm: float = 0.0,
            tibia_mm: float = 0.0, imu_noise: ImuNoiseSpec | None = None, seed: int = 0,
            **options: Any) -> CanBus:
    """The CAN backend from keyword flags: `CanOptions` fields, and any other keyword for python-can's
    `Bus` (as `extra`). With `emulate`, the firmware emulator runs in this process on the same channel,
    in lockstep, on `robot` (a scenario's varied robot) or the nominal one with the given leg extensions,
    and relays the simulated IMU (`imu_noise`, default the Xsens model; `seed` draws its noise) in IMU
    frames. The emulator stays reachable as `bus.peer` for the lab's truth tap; the bus reads none of it."""
    from dyretkit.bus.can import CanBus
    from dyretkit.bus.can_options import CanOptions

    names = {f.name for f in fields(CanOptions)}
    known = {k: v for k, v in options.items() if k in names}
    known["extra"] = {**known.get("extra", {}), **{k: v for k, v in options.items() if k not in names}}
    opts = CanOptions(**known)
    if not emulate:
        return CanBus(opts)

    from dyretkit.bus.can_transport import open_can
    from dyretkit.can.codec import Codec
    from dyretkit.can.dbc import load_database
    from dyretkit.can.emulator import FirmwareEmulator
    from dyretkit.robot.imu_noise import XSENS_MTI30, SimulatedImu
    from dyretkit.robot.physics import SimRobot

    codec = Codec(load_database(opts.dbc_path))  # one DBC read, both ends
    sim = robot if robot is not None else SimRobot(femur_mm=femur_mm, tibia_mm=tibia_mm)
    peer = FirmwareEmulator(open_can(opts), sim, control_period_s=opts.control_period_s, fd=opts.fd,
                            codec=codec, clock=lambda: sim.time_ns, record=True,
                            imu=SimulatedImu(imu_noise if imu_noise is not None else XSENS_MTI30, seed))
    return CanBus(opts, peer=peer, codec=codec)
