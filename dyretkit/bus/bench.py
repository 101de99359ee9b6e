"""`dyret bench sensing`: what the sensors cost the host per control tick (docs/sensing.md, "Cost").

Each figure is the median over repeats (the figures interleaved within a repeat, so a load spike on a
shared machine hits them alike), printed beside its baseline: the IMU noise model beside the truth query
it wraps (`SimRobot.imu_sample`), the CAN IMU assembly beside the joint-telemetry assembly the host
already does every tick, the `SensedBus` decorator beside a bare call of the same stub backend, and all
of it against the 10 ms tick of the 100 Hz loop. About 10 s.
"""

from __future__ import annotations

import argparse
import json
import time
import uuid
from collections.abc import Callable
from typing import Any

import numpy as np

TICK_US = 10_000.0  # the 100 Hz control period


def _per_call_us(fn: Callable[[], object], n: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return 1e6 * (time.perf_counter() - t0) / n


def _cases() -> tuple[dict[str, Callable[[], object]], Callable[[], None]]:
    """The measured calls by figure name, and the clean-up (the CAN bus is open while they run)."""
    from dyretkit.bus.base import Bus, BusHealth, Feedback, JointCommand, JointState
    from dyretkit.bus.can import CanBus
    from dyretkit.bus.can_options import CanOptions
    from dyretkit.bus.sensing import ImuChoice, SensedBus
    from dyretkit.can.codec import Codec
    from dyretkit.record.null import NullRecorder
    from dyretkit.robot import load_meta
    from dyretkit.robot.imu_noise import XSENS_MTI30, ImuNoise, SimulatedImu
    from dyretkit.robot.physics import SimRobot

    robot = SimRobot()
    robot.step(0.5)
    truth = robot.imu_sample()
    noise = ImuNoise(XSENS_MTI30, seed=0)
    sim_imu = SimulatedImu(XSENS_MTI30, seed=0)
    clock = [0]

    def simulated_read() -> object:
        clock[0] += 10_000_000
        return sim_imu.read(clock[0], robot.imu_sample)

    codec = Codec()
    meta = load_meta()
    host = CanBus(CanOptions(interface="virtual", channel=f"bench-{uuid.uuid4().hex}",
                             telemetry_timeout_s=3600.0, heartbeat_timeout_s=3600.0), codec=codec)
    host.open()
    seq = [0]

    def imu_frames() -> list:
        seq[0] = (seq[0] + 1) & 0xFF
        return codec.imu_frames(truth.orientation, truth.angular_velocity, truth.linear_acceleration, seq[0])[0]

    def telem_frames() -> list:
        seq[0] = (seq[0] + 1) & 0xFF
        hw = codec.to_hw(meta.rest_pose)
        return [m for kind in ("position", "velocity", "effort") for m in codec.telemetry_frames(kind, hw, seq[0])]

    imu_sets = [imu_frames() for _ in range(256)]
    telem_sets = [telem_frames() for _ in range(256)]
    k = [0, 0]

    def assemble(sets: list, slot: int) -> Callable[[], None]:
        def run() -> None:
            frames = sets[k[slot] & 0xFF]
            k[slot] += 1
            for m in frames:
                host.on_frame(m)
        return run

    js = JointState(0, meta.rest_pose.copy(), np.zeros(12), np.zeros(12))
    fixed = Feedback(js, None, BusHealth(True), truth)

    class Stub(Bus):
        """A backend that answers at once with a fixed feedback: the decorator's own cost, nothing else."""

        lockstep = True

        def open(self) -> None: ...
        def close(self) -> None: ...
        def send(self, command: JointCommand) -> None: ...
        def receive(self) -> JointState | None:
            return js
        def health(self) -> BusHealth:
            return fixed.health
        def cycle(self, command: JointCommand | None) -> Feedback:
            return fixed

    stub = Stub()
    sensed = SensedBus(Stub(), ImuChoice("bus"))  # what the runtime pays: no log, so no truth either
    logged = SensedBus(Stub(), ImuChoice("bus"), truth=robot.body_state)
    logged.record_to(NullRecorder())  # the truth tap read per tick, the records handed to a recorder
    cmd = JointCommand(0, meta.rest_pose)
    cases: dict[str, Callable[[], object]] = {
        "imu_truth_us": robot.imu_sample,
        "imu_noise_us": lambda: noise.apply(truth),
        "simulated_imu_tick_us": simulated_read,
        "can_imu_encode_us": imu_frames,
        "can_imu_assembly_us": assemble(imu_sets, 0),
        "can_telemetry_assembly_us": assemble(telem_sets, 1),
        "stub_cycle_us": lambda: stub.cycle(cmd),
        "sensed_cycle_us": lambda: sensed.cycle(cmd),
        "sensed_logged_cycle_us": lambda: logged.cycle(cmd),
    }
    return cases, host.close


def measure(repeats: int = 5, n: int = 2000) -> dict[str, Any]:
    """The median (and range) of each figure over `repeats` interleaved repeats of `n` calls."""
    cases, done = _cases()
    try:
        reps: dict[str, list[float]] = {name: [] for name in cases}
        for _ in range(repeats):
            for name, fn in cases.items():
                reps[name].append(_per_call_us(fn, n))
    finally:
        done()
    out: dict[str, Any] = {name: float(np.median(v)) for name, v in reps.items()}
    out["ranges"] = {name: [float(min(v)), float(max(v))] for name, v in reps.items()}
    out["repeats"], out["calls"] = repeats, n
    noise_tick = out["simulated_imu_tick_us"]
    can_tick = out["can_imu_assembly_us"]
    out["sensors_share_of_tick_pct"] = 100 * (noise_tick + out["sensed_cycle_us"] - out["stub_cycle_us"]) / TICK_US
    out["can_imu_share_of_tick_pct"] = 100 * can_tick / TICK_US
    return out


def format_text(r: dict[str, Any]) -> str:
    """The figures as `dyret bench sensing` prints them, each beside its baseline."""
    def row(label: str, key: str, base: str | None = None, base_label: str = "") -> str:
        lo, hi = r["ranges"][key]
        text = f"  {label:<44} {r[key]:8.1f} us  [{lo:.1f}-{hi:.1f}]"
        if base is not None:
            text += f"   baseline {base_label}: {r[base]:.1f} us"
        return text

    return "\n".join([
        f"sensing cost per 100 Hz tick (median of {r['repeats']} interleaved repeats x {r['calls']} calls):",
        row("IMU noise model (ImuNoise.apply)", "imu_noise_us", "imu_truth_us", "the truth query it wraps"),
        row("simulated IMU per tick (truth + noise)", "simulated_imu_tick_us"),
        row("firmware: IMU sample to 3 frames", "can_imu_encode_us"),
        row("host: 3 IMU frames to Feedback.imu", "can_imu_assembly_us", "can_telemetry_assembly_us",
            "9 telemetry frames to JointState"),
        row("SensedBus.cycle over a stub backend", "sensed_cycle_us", "stub_cycle_us", "the stub alone"),
        row("  the same, logging /imu and the truth tap", "sensed_logged_cycle_us"),
        f"  loopback sensors: {r['sensors_share_of_tick_pct']:.2f} % of the 10 ms tick; CAN IMU assembly: "
        f"{r['can_imu_share_of_tick_pct']:.2f} %",
    ])


def register_bench(sub: argparse._SubParsersAction) -> None:
    """Add `dyret bench sensing`."""
    p = sub.add_parser("sensing", help="per-tick cost of the IMU noise model, the CAN IMU frames and the "
                                       "sensor decorator, beside their baselines (about 10 s)")
    p.add_argument("--repeats", type=int, default=5, help="interleaved repeats (median reported)")
    p.add_argument("--calls", type=int, default=2000, help="calls per figure per repeat")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=_command)


def _command(args: argparse.Namespace) -> int:
    from dyretkit.errors import UserError

    if args.repeats < 1 or args.calls < 1:
        raise UserError("--repeats and --calls must be at least 1")
    r = measure(args.repeats, args.calls)
    print(json.dumps(r, indent=1) if args.json else format_text(r))
    return 0
