"""LeRobot robot plugin for hapticlog (docs/lerobot.md).

LeRobot's command-line tools call register_third_party_plugins(), which imports this package
(its distribution is named `lerobot_robot_*`). Importing it registers the robot types
`pybullet_iiwa`, `lab_iiwa` and `franka_fr3` (hapticlog.robots), so `--robot.type=pybullet_iiwa` works in
lerobot-record, -replay, -teleoperate, -calibrate with no other flag, and makes datasets that
LeRobot records from them use hapticlog's schema (dataset_features).
"""

from hapticlog.errors import install_one_line_refusals
from hapticlog.robots import FrankaFR3, FrankaFR3Config, LabIiwa, LabIiwaConfig, PyBulletIiwa, PyBulletIiwaConfig

from .dataset_features import HAPTICLOG_GROUPS, install_feature_groups

install_feature_groups()
install_one_line_refusals()  # a hapticlog refusal inside any lerobot-* command prints one line

__all__ = [
    "HAPTICLOG_GROUPS",
    "FrankaFR3",
    "FrankaFR3Config",
    "LabIiwa",
    "LabIiwaConfig",
    "PyBulletIiwa",
    "PyBulletIiwaConfig",
    "install_feature_groups",
]
