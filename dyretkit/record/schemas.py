"""ROS 2 message definitions (the `.msg` text a `ros2` MCAP embeds) and the topic table of a run log.

The definitions are the standard ROS 2 interfaces (std_msgs, sensor_msgs, geometry_msgs as in Humble), written
out with their dependencies the way `ros2 bag` embeds them, so Foxglove, `rosbags` and Rerun decode our files
with no extra package. Only the raw CAN frame has no standard ROS 2 type that holds CAN-FD: it gets a small
`dyret_msgs/msg/CanFrame` whose definition travels in the file like every other one.
"""

from __future__ import annotations

from dyretkit.robot.frames import BASE_LINK, ODOM, WORLD

_SEP = "=" * 80 + "\n"

_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POINT = _VECTOR3
_QUATERNION = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"


def _msgdef(top: str, deps: list[tuple[str, str]]) -> str:
    return top + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


_HEADER_DEPS = [("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME)]

MSGDEFS: dict[str, str] = {
    "std_msgs/msg/String": "string data\n",
    "sensor_msgs/msg/JointState": _msgdef(
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        _HEADER_DEPS,
    ),
    "geometry_msgs/msg/PoseStamped": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
        [*_HEADER_DEPS,
         ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
         ("geometry_msgs/Point", _POINT), ("geometry_msgs/Quaternion", _QUATERNION)],
    ),
    "geometry_msgs/msg/TwistStamped": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
        [*_HEADER_DEPS,
         ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
         ("geometry_msgs/Vector3", _VECTOR3)],
    ),
    "std_msgs/msg/Float32MultiArray": _msgdef(
        "std_msgs/MultiArrayLayout layout\nfloat32[] data\n",
        [("std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n"),
         ("std_msgs/MultiArrayDimension", "string label\nuint32 size\nuint32 stride\n")],
    ),
    "tf2_msgs/msg/TFMessage": _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        [("geometry_msgs/TransformStamped",
          "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"),
         *_HEADER_DEPS,
         ("geometry_msgs/Transform", "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
         ("geometry_msgs/Vector3", _VECTOR3), ("geometry_msgs/Quaternion", _QUATERNION)],
    ),
    "diagnostic_msgs/msg/DiagnosticArray": _msgdef(
        "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
        [*_HEADER_DEPS,
         ("diagnostic_msgs/DiagnosticStatus",
          "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n"
          "string hardware_id\ndiagnostic_msgs/KeyValue[] values\n"),
         ("diagnostic_msgs/KeyValue", "string key\nstring value\n")],
    ),
    "sensor_msgs/msg/Imu": _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
        "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
        "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
        [*_HEADER_DEPS, ("geometry_msgs/Quaternion", _QUATERNION), ("geometry_msgs/Vector3", _VECTOR3)],
    ),
    "nav_msgs/msg/Odometry": _msgdef(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist\n",
        [*_HEADER_DEPS,
         ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance\n"),
         ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"),
         ("geometry_msgs/Point", _POINT), ("geometry_msgs/Quaternion", _QUATERNION),
         ("geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance\n"),
         ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"),
         ("geometry_msgs/Vector3", _VECTOR3)],
    ),
    "dyret_msgs/msg/CanFrame": _msgdef(
        "# One CAN or CAN-FD frame as seen by the host. frame_id: the bus channel.\n"
        "std_msgs/Header header\nuint32 arbitration_id\nbool is_rx\nbool is_fd\nuint8[] data\n",
        _HEADER_DEPS,
    ),
}

# Topic -> message type of a run log (run.mcap). Replay and the tests read this table, so a new channel is one
# line here plus its writer method.
RUN_TOPICS: dict[str, str] = {
    "/command": "geometry_msgs/msg/TwistStamped",         # linear.x = speed (m/s), angular.z = turn rate (rad/s)
    "/achieved": "geometry_msgs/msg/TwistStamped",        # the same, measured
    "/primitive/switch": "std_msgs/msg/String",           # JSON {"from", "to", ...info}
    "/joint_setpoints": "sensor_msgs/msg/JointState",     # position only, after safety
    "/joint_states": "sensor_msgs/msg/JointState",        # measured position, velocity, effort
    "/servo_status": "std_msgs/msg/String",               # JSON {"temperature", "fault_bits"} where known
    "/body/pose": "geometry_msgs/msg/PoseStamped",        # world frame, simulator only
    "/body/twist": "geometry_msgs/msg/TwistStamped",      # world frame, simulator only
    "/imu": "sensor_msgs/msg/Imu",                        # each IMU sample the runtime was handed (base_link)
    "/mocap/pose": "geometry_msgs/msg/PoseStamped",       # each motion-capture pose handed on (frame `mocap`)
    "/ground_truth/odom": "nav_msgs/msg/Odometry",        # simulator truth: world -> base_link, twist in base_link
    "/odom": "nav_msgs/msg/Odometry",                     # the robot's estimate: odom -> base_link (REP 105)
    "/events": "std_msgs/msg/String",                     # JSON {"kind", ...info}: clamp, fault, estop, ...
    "/loop_timing": "std_msgs/msg/String",                # JSON {"period_ns", "jitter_ns", "overrun"}
    "/can/frames": "dyret_msgs/msg/CanFrame",
    # For viewers that know ROS but not dyretkit (Foxglove, Rerun's MCAP loader, RViz); docs/logging.md.
    "/robot_description": "std_msgs/msg/String",          # URDF of the run's model, once, before the first tick
    "/tf_static": "tf2_msgs/msg/TFMessage",               # fixed frames (sites), once, before the first tick
    "/tf": "tf2_msgs/msg/TFMessage",                      # joints per measured state; odom -> base per estimate
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",  # loop, bus and runtime health, once a second
    "/adaptation": "std_msgs/msg/String",                 # JSON posterior summary per update (runtime/adaptation.py)
}

# Written once before the first message; a ROS 2 player re-publishes them as latched (transient local).
LATCHED_TOPICS = ("/robot_description", "/tf_static")

EVOLVE_TOPICS: dict[str, str] = {
    "/evolve/generation": "std_msgs/msg/String",          # JSON {"gen", "evals", "stage", "metrics", "extent"}
    "/evolve/archive": "std_msgs/msg/Float32MultiArray",  # (turn_rate, speed) normalised fitness, NaN = empty
}

RUN_METADATA = "dyret_run"          # MCAP metadata record name for the run's key/values
MODEL_ATTACHMENT = "model.mjb"      # the exact MuJoCo model of the run (binary MJB), when the recorder had it
WORLD_FRAME = WORLD  # the simulator's fixed frame (dyretkit/robot/frames.py)
BASE_FRAME = BASE_LINK  # the chassis; every stamped message of the robot itself is in it
CAN_FRAME = "can"  # /can/frames: the bus, not a place (a header must name something)
CLOCK_METADATA = "dyret_clock"  # the MCAP metadata record of the stamps' offset (docs/reference/logs.md)
MOCAP_FRAME = "mocap"  # the motion-capture system's fixed frame (its own origin, not REP 105's odom or map)
ODOM_FRAME = ODOM  # REP 105: the robot's dead-reckoned frame, continuous, drifting
