"""The LeRobot robot type `franka_fr3`: a Franka Research 3 through franky (docs/robots.md), laid out
as LeRobot lays out a robot: config_franka_fr3 (FrankaFR3Config, registered with RobotConfig when
imported, and its validation), franka_fr3 (the driver, its guiding mode included), frames (the
end effector, the sponge face and a wrist sensor's axes) and faults (franky's exceptions as one
ArmFault line)."""

from hapticlog.robots.franka_fr3.config_franka_fr3 import REFLEX_MARGIN, FrankaFR3Config
from hapticlog.robots.franka_fr3.faults import ArmFault
from hapticlog.robots.franka_fr3.frames import FACE_DOWN
from hapticlog.robots.franka_fr3.franka_fr3 import PERIOD, FrankaFR3

__all__ = ["FACE_DOWN", "PERIOD", "REFLEX_MARGIN", "ArmFault", "FrankaFR3", "FrankaFR3Config"]
