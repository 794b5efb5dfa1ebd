"""Where things are in the wiping workspace: the table the sponge wipes, in world metres.

One definition for the simulator (hapticlog.robots.sim.scene), the safety box of replays
(hapticlog.replay.safety) and the Rerun views (hapticlog.viz); free of imports so none of them has to
load pybullet to know it."""

DEFAULT_TABLE_HEIGHT = 0.20  # world z of the table's top face
# The highest table top the arm can work on: its home configuration (sponge face down over the table
# centre) solves up to 0.78 m and fails at 0.80 m (the face-down reach over the table), so 0.75 m.
MAX_TABLE_HEIGHT = 0.75


def check_table_height(table_height: float) -> float:
    """The table height as a float, or one HapticlogError: above the floor the arm stands on and no
    higher than it can reach."""
    import math

    from hapticlog.errors import HapticlogError

    th = float(table_height)
    if not (math.isfinite(th) and 0 < th <= MAX_TABLE_HEIGHT):
        raise HapticlogError(
            f"table_height must be above 0 and at most {MAX_TABLE_HEIGHT} m (the arm's reach over the "
            f"table), got {table_height}"
        )
    return th


TABLE_CENTRE_XY = (0.60, 0.0)
TABLE_HALF_EXTENTS = (0.30, 0.40)  # footprint x in [0.30, 0.90], y in [-0.40, 0.40]
