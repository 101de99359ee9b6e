"""DyRET's own ROS 1 messages and conventions, so that `dyret replay` and the sensor-log reader open the lab's
bags (`dyret_common`'s State and Pose, the Xsens `sensor_msgs/Imu`, the OptiTrack `geometry_msgs/PoseStamped`).

The message definitions below are written here from the public `.msg` files of dyret_common 0.2.0
(github.com/dyret-robot/dyret_common, msg/State.msg, RevoluteState.msg, PrismaticState.msg, Pose.msg, commit
f33e4d4, GPL-3.0): field types, names and constants only, which fix the wire format and the md5sum a ROS 1
bag checks. The topic names are those of dyret_hardware's hardware_manager.cpp and launch/labSetup.launch.
docs/replay-ros1.md gives the mapping to this toolkit's joint order, units and frames, and the evidence.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from dyretkit.record.robot_topics import quat_mul

__all__ = ["quat_mul"]  # re-exported for writers of DyRET frames
from dyretkit.robot import load_meta

# -- message definitions (ROS 1 .msg text) ----------------------------------------------------------------
REVOLUTE_STATE = "dyret_common/msg/RevoluteState"
PRISMATIC_STATE = "dyret_common/msg/PrismaticState"
STATE = "dyret_common/msg/State"
POSE = "dyret_common/msg/Pose"

MSG_TEXT: dict[str, str] = {
    REVOLUTE_STATE: (
        "float32 position\nfloat32 velocity\nfloat32 current\nfloat32 voltage\nfloat32 temperature\n"
        "float32 set_point\nfloat32 error\nuint8 status\n"
        "uint8 STATUS_NOERROR=0\nuint8 STATUS_INSTRUCTION=1\nuint8 STATUS_OVERLOAD=2\nuint8 STATUS_CHECKSUM=3\n"
        "uint8 STATUS_RANGE=4\nuint8 STATUS_OVERHEATING=5\nuint8 STATUS_ANGLE_LIMIT=6\n"
        "uint8 STATUS_INPUT_VOLTAGE=7\n"),
    PRISMATIC_STATE: "float32 position\nfloat32 set_point\nfloat32 error\n",
    STATE: ("std_msgs/Header header\ndyret_common/RevoluteState[12] revolute\n"
            "dyret_common/PrismaticState[8] prismatic\n"),
    POSE: "std_msgs/Header header\nfloat32[] revolute\nfloat32[] prismatic\n",
}

# RevoluteState.status: what each code means (drawn as a servo event when it is not 0)
STATUS_NAMES = {0: "no error", 1: "instruction", 2: "overload", 3: "checksum", 4: "range", 5: "overheating",
                6: "angle limit", 7: "input voltage"}

# -- topics ------------------------------------------------------------------------------------------------
STATE_TOPIC = "/dyret/state"
COMMAND_TOPIC = "/dyret/command"
IMU_TOPIC = "/dyret/sensor/imu"
MOCAP_TOPIC = "/dyret/sensor/pose"
IMU_TYPE = "sensor_msgs/msg/Imu"
MOCAP_TYPE = "geometry_msgs/msg/PoseStamped"
TOPICS = {STATE_TOPIC: STATE, COMMAND_TOPIC: POSE, IMU_TOPIC: IMU_TYPE, MOCAP_TOPIC: MOCAP_TYPE}
DYRET_TYPES = frozenset(MSG_TEXT)


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """ROS 1 Noetic's standard types plus DyRET's: what a DyRET bag is written and read with."""
    store = get_typestore(Stores.ROS1_NOETIC)
    types: dict = {}
    for name, text in MSG_TEXT.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


# -- joints: servo-id order and units ----------------------------------------------------------------------
def servo_to_canonical() -> np.ndarray:
    """Index array: `canonical = servo_order_values[servo_to_canonical()]`. State.revolute[i] is servo id i
    (hardware_manager reads ids 0..11 in order; joints.h names them fl, fr, br, bl), the same map as the CAN
    bus's (models/dyret.yaml servo_ids)."""
    meta = load_meta()
    return np.array([meta.servo_ids[j] for j in meta.joints])


def canonical_to_servo() -> np.ndarray:
    """Index array: `servo_order_values = canonical_values[canonical_to_servo()]`."""
    return np.asarray(load_meta().servo_order())


# Joint angles: DyRET's and ours have the same zero and sign per joint (the Gazebo model's default pose,
# dyret_simulation/dyret_gazebo/cfg/default_pose.yaml, is our rest pose joint for joint), so only the order
# changes. Prismatic: State.prismatic[2k] is leg k's femur extension and [2k+1] its tibia extension, in mm, legs
# in servo order (joints.h EXT_NAMES; dyret_controller adds them to its link lengths in mm).
PRISMATIC_LEGS = ("fl", "fr", "br", "bl")

# Current <-> torque: the MX servos' stall torque over stall current at 12 V (ROBOTIS e-manual, docs/model.md:
# MX-64 6.0 N*m at 4.1 A, MX-106 8.4 N*m at 5.2 A), a linear motor model with the no-load current left out.
NM_PER_AMP = {"j0": 6.0 / 4.1, "j1": 8.4 / 5.2, "j2": 8.4 / 5.2}


def nm_per_amp() -> np.ndarray:
    """(12,) canonical order: effort (N*m) = current (A) * this."""
    return np.array([NM_PER_AMP[j.split("_")[1]] for j in load_meta().joints])


# -- frames ------------------------------------------------------------------------------------------------
# DyRET's body frame (its URDF, dyret_simulation/dyret_description: legs fl at -x +y, the chassis 0.259 m wide
# along x and 0.475 m long along y; imu_link fixed to the chassis with no rotation) is x right, y forward, z
# up; the lab's motion capture has the robot walk along +y (dyret_controller's gaitEvaluator takes the forward
# distance from y). Ours (REP 103) is x forward, y left, z up: a yaw of -90 degrees takes theirs to ours.
R_OURS_FROM_DYRET = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
Q_OURS_FROM_DYRET = np.array([np.sqrt(0.5), 0.0, 0.0, -np.sqrt(0.5)])  # w x y z of that rotation


def _conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def vector_to_ours(v: np.ndarray) -> np.ndarray:
    """(..., 3) a vector in DyRET's body (or lab) frame -> ours."""
    return np.asarray(v, dtype=np.float64) @ R_OURS_FROM_DYRET.T


def vector_to_dyret(v: np.ndarray) -> np.ndarray:
    """(..., 3) the inverse of `vector_to_ours`."""
    return np.asarray(v, dtype=np.float64) @ R_OURS_FROM_DYRET


def body_quat_to_ours(q: np.ndarray, world_too: bool) -> np.ndarray:
    """(..., 4) w x y z: DyRET's body in some fixed frame -> our base_link in it. `world_too`: the fixed frame is
    the lab's (motion capture: its forward +y becomes our +x too); False for the IMU, whose frame stays ENU."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    r = np.broadcast_to(Q_OURS_FROM_DYRET, q.shape)
    out = quat_mul(q, _conj(r))
    if world_too:
        out = quat_mul(r, out)
    return out


def body_quat_to_dyret(q: np.ndarray, world_too: bool) -> np.ndarray:
    """(..., 4) the inverse of `body_quat_to_ours`."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    r = np.broadcast_to(Q_OURS_FROM_DYRET, q.shape)
    out = quat_mul(q, r)
    if world_too:
        out = quat_mul(_conj(r), out)
    return out
