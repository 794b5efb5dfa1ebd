"""The ROS 2 messages of hapticlog bags: the message types and their concatenated definitions as\nrosbag2 stores them in MCAP schemas, the 10 ms frame grid and the\nquaternion and clock tolerances (the plausibility limits of a reading: hapticlog.plausibility)."""

from __future__ import annotations

from hapticlog.episode import (
    EXPLORATION_FRAMES,
    FPS,
)

WRENCH_TYPE = "geometry_msgs/msg/WrenchStamped"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
STRING_TYPE = "std_msgs/msg/String"
TF_TYPE = "tf2_msgs/msg/TFMessage"

FRAME_NS = 1_000_000_000 // FPS  # 10 ms
# How far from 1 a quaternion's norm may be (float32 round trips, 4-digit printouts) before it is
# refused as not a rotation (an all-zero or unnormalised orientation).
QUATERNION_TOLERANCE = 1e-3
# A message stamped more than this before one that arrived earlier on its topic: a clock step.
MAX_STEP_BACK_NS = FRAME_NS
# ROS 2 builtin_interfaces/Time holds the seconds in an int32: the last representable stamp.
MAX_STAMP_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
# --max-gap above a whole exploration (4 s) would interpolate across more than an episode.
MAX_GAP_LIMIT_S = EXPLORATION_FRAMES / FPS
KINDS = ("auto", "exploration", "demo")
# A kind hapticlog chose (`--kind auto`, or the kind of the dataset at --root) is an exploration
# only while fewer frames than this follow the exploration: a recording holding 4 s or more after
# it is not an exploration with some slack but something else (most often a demonstration whose
# start the contact rule put late, or a cut one), and it is refused naming the options, not cut.
MAX_UNSAID_TAIL_FRAMES = EXPLORATION_FRAMES

# ROS 2 (Humble/Jazzy) concatenated message definitions, as rosbag2 stores them in MCAP schemas.
_SEP = "=" * 80 + "\n"
_HEADER_DEFS = (
    _SEP
    + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    + _SEP
    + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
WRENCH_MSGDEF = (
    "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"
    + _HEADER_DEFS
    + _SEP
    + "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
    + _SEP
    + "MSG: geometry_msgs/Vector3\n"
    + _VECTOR3
)
POSE_MSGDEF = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    + _HEADER_DEFS
    + _SEP
    + "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
    + _SEP
    + "MSG: geometry_msgs/Point\n"
    + _VECTOR3
    + _SEP
    + "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
)
STRING_MSGDEF = "string data\n"
