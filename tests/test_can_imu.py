"""The IMU over CAN: the emulator relays the simulated unit in IMU_* frames and `CanBus.cycle` assembles
them into `Feedback.imu`. The host gets the IMU only from those frames: it never reads the emulator's
robot (the side channel `CanBus.body()` was), and turns away what a sane unit would not send."""

from __future__ import annotations

import sys
import uuid

import can
import numpy as np
import pytest

from dyretkit.bus.base import JointCommand
from dyretkit.bus.can import CanBus
from dyretkit.bus.can_options import CanOptions
from dyretkit.bus.can_transport import open_can
from dyretkit.bus.registry import can_bus
from dyretkit.can import protocol as P
from dyretkit.can.codec import Codec
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.robot import load_meta
from dyretkit.robot.imu_noise import XSENS_MTI30, SimulatedImu
from dyretkit.robot.physics import SimRobot

REST = load_meta().rest_pose


def _channel() -> str:
    return f"t-{uuid.uuid4().hex}"


class WatchedRobot(SimRobot):
    """A SimRobot that notes which module asked for its body or IMU state: only the emulator may."""

    def __init__(self) -> None:
        super().__init__()
        self.readers: set[str] = set()

    def _note(self) -> None:
        """The first module up the stack outside the robot stage (the IMU model reads for its caller)."""
        frame = sys._getframe(2)
        while frame is not None and frame.f_globals.get("__name__", "").startswith("dyretkit.robot."):
            frame = frame.f_back
        self.readers.add(frame.f_globals.get("__name__", "?") if frame is not None else "?")

    def body_state(self):  # type: ignore[override]
        self._note()
        return super().body_state()

    def imu_sample(self):  # type: ignore[override]
        self._note()
        return super().imu_sample()


class EmulatorTap(FirmwareEmulator):
    """The emulator, keeping every IMU sample it relayed (to compare with what the host assembled)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.relayed: list = []

    def _send_imu(self) -> None:
        before = self._imu_sent
        super()._send_imu()
        if self._imu_sent is not before:
            self.relayed.append(self._imu_sent)


def _bus(robot: SimRobot, imu: SimulatedImu | None) -> tuple[CanBus, EmulatorTap]:
    opts = CanOptions(interface="virtual", channel=_channel())
    codec = Codec()
    peer = EmulatorTap(open_can(opts), robot, codec=codec, clock=lambda: robot.time_ns, imu=imu)
    return CanBus(opts, peer=peer, codec=codec), peer


def test_the_host_assembles_every_relayed_imu_sample_from_the_frames_alone():
    robot = WatchedRobot()
    bus, peer = _bus(robot, SimulatedImu(XSENS_MTI30, seed=4))
    got = []
    with bus:
        bus.arm()
        fb = bus.cycle(None)
        got.append(fb.imu)
        target = REST.copy()
        for k in range(1, 51):
            target[1] = REST[1] + 0.2 * np.sin(k / 8)
            fb = bus.cycle(JointCommand(k * 10_000_000, target.copy()))
            assert fb.body is None  # no truth beside the wire
            got.append(fb.imu)
        counters = fb.health.counters
    assert len(peer.relayed) == 51 and counters["imu_samples"] == 51
    for host, fw in zip(got, peer.relayed, strict=True):
        assert host is not None
        # the DBC's resolution: 1.25e-4 a quaternion component, 0.5 mrad/s, 5 mm/s^2
        assert np.abs(host.orientation - fw.orientation).max() < 2e-4
        assert np.abs(host.angular_velocity - fw.angular_velocity).max() <= 0.00025 + 1e-12
        assert np.abs(host.linear_acceleration - fw.linear_acceleration).max() <= 0.0025 + 1e-12
        assert abs(np.linalg.norm(host.orientation) - 1.0) < 1e-12
    assert robot.readers == {"dyretkit.can.emulator"}, robot.readers  # the bus never read the robot


def test_without_imu_frames_the_host_has_no_imu_though_the_robot_is_beside_it():
    bus, _ = _bus(WatchedRobot(), None)
    with bus:
        bus.arm()
        for k in range(1, 6):
            fb = bus.cycle(JointCommand(k * 10_000_000, REST.copy()))
            assert fb.joints is not None and fb.imu is None and fb.body is None
    assert bus.peer is not None and bus.peer.robot is not None


def test_emulate_relays_the_imu_through_the_registry_with_the_seeded_noise():
    def run(seed: int):
        with can_bus(interface="virtual", channel=_channel(), emulate=True, seed=seed) as bus:
            bus.arm()
            return [bus.cycle(JointCommand(k * 10_000_000, REST.copy())).imu for k in range(1, 21)]

    a, b, c = run(3), run(3), run(4)
    assert all(x is not None for x in a)
    assert all(np.array_equal(x.angular_velocity, y.angular_velocity) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x.angular_velocity, y.angular_velocity) for x, y in zip(a, c, strict=True))


def _host() -> tuple[CanBus, Codec]:
    codec = Codec()
    bus = CanBus(CanOptions(interface="virtual", channel=_channel(), telemetry_timeout_s=5.0,
                            heartbeat_timeout_s=5.0), codec=codec)
    return bus, codec


def _frames(codec: Codec, q, gyro=(0.0, 0.0, 0.1), accel=(0.0, 0.0, 9.81), seq: int = 1, status: int = 0):
    return codec.imu_frames(np.asarray(q, dtype=float), np.asarray(gyro), np.asarray(accel), seq, status)[0]


def test_the_host_refuses_a_faulted_or_non_unit_sample_and_never_mixes_two_samples():
    bus, codec = _host()
    with bus:
        for m in _frames(codec, (1.0, 0.0, 0.0, 0.0), seq=1):
            bus.on_frame(m)
        assert bus.imu is not None and bus.imu.angular_velocity[2] == pytest.approx(0.1)
        first = bus.imu
        for m in _frames(codec, (0.5, 0.0, 0.0, 0.0), seq=2):  # |q| = 0.5: not an orientation
            bus.on_frame(m)
        for m in _frames(codec, (1.0, 0.0, 0.0, 0.0), seq=3, status=P.IMU_STATUS_FAULT):
            bus.on_frame(m)
        assert bus.imu is first and bus.counters["imu_rejected"] == 2
        # the quaternion of sample 4 with the rates of sample 5: neither completes
        q4 = _frames(codec, (1.0, 0.0, 0.0, 0.0), gyro=(0.0, 0.0, 0.4), seq=4)
        q5 = _frames(codec, (1.0, 0.0, 0.0, 0.0), gyro=(0.0, 0.0, 0.5), seq=5)
        for m in (q4[0], q5[1], q5[2]):
            bus.on_frame(m)
        assert bus.imu is first
        bus.on_frame(q5[0])  # sample 5 completes: its own parts only
        assert bus.imu.angular_velocity[2] == pytest.approx(0.5)
        for m in q4[1:]:  # sample 4's late parts are stale now
            bus.on_frame(m)
        assert bus.imu.angular_velocity[2] == pytest.approx(0.5) and bus.counters["stale_imu"] == 2


def test_the_firmware_saturates_a_spike_and_flags_a_dead_unit_rather_than_send_nothing():
    codec = Codec()
    frames, status = codec.imu_frames(np.array([1.0, 0, 0, 0]), np.array([40.0, 0, 0]), np.zeros(3), 9)
    assert status == P.IMU_STATUS_RANGE
    d = codec.decode(frames[1])
    assert d is not None and d.values["gyro_x"] == pytest.approx(P.GYRO_LIMIT)
    _, status = codec.imu_frames(np.array([np.nan, 0, 0, 0]), np.zeros(3), np.zeros(3), 10)
    assert status & P.IMU_STATUS_FAULT
    bus, _ = _host()
    with bus:
        for m in codec.imu_frames(np.array([np.nan, 0, 0, 0]), np.zeros(3), np.zeros(3), 10)[0]:
            bus.on_frame(m)
        assert bus.imu is None and bus.counters["imu_rejected"] == 1


def test_imu_frames_of_another_layout_are_malformed_not_an_imu():
    bus, codec = _host()
    with bus:
        good = _frames(codec, (1.0, 0.0, 0.0, 0.0))
        bus.on_frame(can.Message(arbitration_id=P.ID_IMU_GYRO, data=bytes(good[1].data)[:6], is_extended_id=False))
        for m in (good[0], good[2]):
            bus.on_frame(m)
        assert bus.imu is None and bus.counters["malformed_frames"] == 1


def test_the_host_backend_has_no_way_to_the_simulated_state_in_its_source():
    """Beside the run above: nowhere in the CAN host's source is a simulated robot's state read (the
    method calls and MuJoCo arrays a side channel would need); `robot` is named only for its model."""
    import ast
    from pathlib import Path

    import dyretkit.bus.can as host

    tree = ast.parse(Path(host.__file__).read_text())
    reads = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    assert not reads & {"body_state", "imu_sample", "joint_state", "qpos", "qvel", "xmat", "data", "sensordata"}
    robot_uses = [n for n in ast.walk(tree) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                  and n.value.id == "robot"]
    assert {n.attr for n in robot_uses} == {"model"}
