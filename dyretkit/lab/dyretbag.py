"""A simulated DyRET run written as the real robot's lab would log it: a ROS 1 bag in DyRET's own messages
(`python -m dyretkit.lab.dyretbag OUT.bag [--seconds S] [--seed N] [--mcap DIR]`), the test data and the
shipped example of `dyret replay LOG.bag` (docs/data/dyret-sim.bag, docs/replay-ros1.md).

What is in it comes from the loopback bus's feedback, as a runtime reads it: the joints (position, velocity,
effort as a current) on /dyret/state in servo-id order, the IMU reading (`Feedback.imu`, with whatever sensor
model the bus applies) on /dyret/sensor/imu, the setpoints on /dyret/command, and the simulator's body pose
(`Feedback.body`, truth) as the motion capture on /dyret/sensor/pose, with seeded capture noise. The IMU and
the pose are written in DyRET's frames (dyret_msgs). `--mcap DIR` writes the same run through our Recorder
too, so the two logs of one run can be compared. Same arguments, same bytes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer

from dyretkit.bus.base import JointCommand
from dyretkit.bus.loopback import LoopbackBus
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path
from dyretkit.gait import builtin_layout, setpoints
from dyretkit.record import Recorder
from dyretkit.record import dyret_msgs as dm
from dyretkit.record.simrun import GENES, TICK_S

T0_NS = 1_530_000_000 * 10**9  # a 2018 wall-clock start, as the lab's bags have (epoch stamps)
MOCAP_NOISE_M = 0.0005  # OptiTrack-class position noise per axis (sub-millimetre), seeded
MOCAP_NOISE_RAD = 0.001  # and orientation noise per axis
SUPPLY_V = 12.0  # the servos' supply (their datasheet figures are at 12 V)
# the Xsens launch's covariance diagonals (dyret_hardware launch/standalone.launch)
IMU_COV = {"orientation": (0.01745, 0.01745, 0.15708), "angular_velocity": (4e-4,) * 3,
           "linear_acceleration": (4e-4,) * 3}


def _header(T: dict, t_ns: int, frame_id: str, seq: int):
    return T["std_msgs/msg/Header"](seq=seq, stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9,
                                    nanosec=t_ns % 10**9), frame_id=frame_id)


def _quat(T: dict, wxyz: np.ndarray):
    w, x, y, z = (float(v) for v in wxyz)
    return T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _vec(T: dict, v: np.ndarray, kind: str = "geometry_msgs/msg/Vector3"):
    return T[kind](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _small_rotation(rng: np.random.Generator, sigma: float) -> np.ndarray:
    half = rng.normal(0.0, sigma, 3) / 2
    q = np.array([1.0, *half])
    return q / np.linalg.norm(q)


def generate(bag: Path, *, seconds: float = 6.0, seed: int = 0, mcap_dir: Path | None = None,
             femur_mm: float = 0.0, tibia_mm: float = 0.0) -> Path:
    """Write the bag (atomically) and, with `mcap_dir`, the same run's run.mcap; returns the bag's path."""
    if not seconds > 0:
        raise UserError(f"--seconds {seconds}: must be positive")
    store = dm.typestore()
    T = store.types
    rng = np.random.default_rng(seed)
    params = builtin_layout("simple").params(GENES)
    to_servo = dm.canonical_to_servo()
    amps = 1.0 / dm.nm_per_amp()
    prismatic = np.array([femur_mm, tibia_mm] * 4, dtype=np.float32)
    bus = LoopbackBus(femur_mm=femur_mm, tibia_mm=tibia_mm, seed=seed)  # the IMU noise, seeded too
    rec = None
    with atomic_path(bag) as tmp, bus:
        tmp.unlink()  # the writer refuses an existing file
        w = Writer(tmp)
        w.set_compression(Writer.CompressionFormat.BZ2)
        w.open()
        try:
            conn = {topic: w.add_connection(topic, kind, typestore=store) for topic, kind in dm.TOPICS.items()}
            if mcap_dir is not None:
                rec = Recorder(mcap_dir, metadata={"bus": "loopback", "producer": "dyretkit.lab.dyretbag",
                                                   "femur_mm": str(femur_mm), "tibia_mm": str(tibia_mm)},
                               model=bus.model)
            for seq in range(int(round(seconds / TICK_S))):
                t_cmd = T0_NS + int(round(seq * TICK_S * 1e9))
                q = setpoints(params, seq * TICK_S)
                cmd = T[dm.POSE](header=_header(T, t_cmd, "base_link", seq),
                                 revolute=q[to_servo].astype(np.float32), prismatic=prismatic[:2].copy())
                w.write(conn[dm.COMMAND_TOPIC], t_cmd, store.serialize_ros1(cmd, dm.POSE))
                fb = bus.cycle(JointCommand(t_cmd, q, seq))
                js, body, imu = fb.joints, fb.body, fb.imu
                if js is None or body is None or imu is None:
                    raise RuntimeError("the loopback bus returned no joints, body or IMU")
                t = T0_NS + js.t_ns
                cur = js.effort * amps
                status = np.zeros(12, dtype=np.uint8) if js.fault_bits is None else js.fault_bits.astype(np.uint8)
                temp = np.full(12, np.nan) if js.temperature is None else js.temperature
                rev = [T[dm.REVOLUTE_STATE](position=float(js.position[k]), velocity=float(js.velocity[k]),
                                            current=float(cur[k]), voltage=SUPPLY_V, temperature=float(temp[k]),
                                            set_point=float(q[k]), error=float(js.position[k] - q[k]),
                                            status=int(status[k])) for k in to_servo]
                pri = [T[dm.PRISMATIC_STATE](position=float(p), set_point=float(p), error=0.0) for p in prismatic]
                state = T[dm.STATE](header=_header(T, t, "base_link", seq), revolute=rev, prismatic=pri)
                w.write(conn[dm.STATE_TOPIC], t, store.serialize_ros1(state, dm.STATE))
                imu_msg = T[dm.IMU_TYPE](
                    header=_header(T, T0_NS + imu.t_ns, "imu", seq),
                    orientation=_quat(T, dm.body_quat_to_dyret(imu.orientation, world_too=False)[0]),
                    orientation_covariance=np.diag(IMU_COV["orientation"]).ravel(),
                    angular_velocity=_vec(T, dm.vector_to_dyret(imu.angular_velocity)),
                    angular_velocity_covariance=np.diag(IMU_COV["angular_velocity"]).ravel(),
                    linear_acceleration=_vec(T, dm.vector_to_dyret(imu.linear_acceleration)),
                    linear_acceleration_covariance=np.diag(IMU_COV["linear_acceleration"]).ravel())
                w.write(conn[dm.IMU_TOPIC], t, store.serialize_ros1(imu_msg, dm.IMU_TYPE))
                seen_p = body.position + rng.normal(0.0, MOCAP_NOISE_M, 3)
                seen_q = dm.quat_mul(body.quaternion[None], _small_rotation(rng, MOCAP_NOISE_RAD)[None])
                pose = T[dm.MOCAP_TYPE](header=_header(T, t, "world", seq), pose=T["geometry_msgs/msg/Pose"](
                    position=_vec(T, dm.vector_to_dyret(seen_p), "geometry_msgs/msg/Point"),
                    orientation=_quat(T, dm.body_quat_to_dyret(seen_q, world_too=True)[0])))
                w.write(conn[dm.MOCAP_TOPIC], t, store.serialize_ros1(pose, dm.MOCAP_TYPE))
                if rec is not None:
                    rec.setpoints(t_cmd, q)
                    js.t_ns = t
                    rec.joint_state(t, js)
                    body.t_ns = t
                    rec.body(t, body)
        finally:
            w.close()
            if rec is not None:
                rec.close()
    return bag


def main(argv: list[str] | None = None) -> int:
    """Write the example bag (and optionally the same run's MCAP)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=0, help="seeds the IMU and motion-capture noise")
    ap.add_argument("--mcap", type=Path, default=None, metavar="DIR", help="also write DIR/run.mcap")
    ap.add_argument("--femur-mm", type=float, default=0.0)
    ap.add_argument("--tibia-mm", type=float, default=0.0)
    args = ap.parse_args(argv)
    try:
        out = generate(args.bag, seconds=args.seconds, seed=args.seed, mcap_dir=args.mcap,
                       femur_mm=args.femur_mm, tibia_mm=args.tibia_mm)
    except UserError as exc:
        sys.stderr.write(f"dyretbag: {exc}\n")
        return 2
    sys.stdout.write(f"wrote {out} ({out.stat().st_size} bytes)\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
