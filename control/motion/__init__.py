"""Motion: the reference motion type every layer exchanges and the maths on it.

`G1Motion` (g1motion.py) is the type; rotations.py holds every rotation formula, keyframes.py the
keyframe animation with minimum-jerk timing, csv_io.py the G1 Moves CSV format.
"""

from control.motion.g1motion import REFERENCE_FPS, G1Motion, MotionError
from control.motion.keyframes import Keyframe, animate, minimum_jerk

__all__ = ["REFERENCE_FPS", "G1Motion", "Keyframe", "MotionError", "animate", "minimum_jerk"]
