"""LeRobot policy plugin `haptic_lfd`."""
