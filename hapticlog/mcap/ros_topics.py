"""Default ROS 2 topics and conversion thresholds of hapticlog's MCAP import/export.

Kept free of imports so the CLI can show them as option defaults without loading numpy or mcap;
hapticlog.mcap uses the same names."""

DEFAULT_WRENCH_TOPIC = "/ft_sensor/wrench"
DEFAULT_POSE_TOPIC = "/ee_pose"
DEFAULT_COMMAND_TOPIC = "/ee_pose_command"
NO_COMMAND_TOPIC = ""  # as a command topic: do not read one, even when the bag has the default
PHASE_TOPIC = "/hapticlog/phase"
TF_STATIC_TOPIC = "/tf_static"  # where the sensor's mount on the tool is looked up (hapticlog.mcap.frames)
DEFAULT_FRAME_ID = "world"
DEFAULT_CONTACT_THRESHOLD_N = 1.0
DEFAULT_MAX_GAP_S = 0.1
