"""Motion capture: BVH files read and written, and retargeted onto the G1 (GMR method, mink IK).

Modules: bvh.py (the file format, forward kinematics), presets.py (which joint plays which
role; built-in presets in data/presets/*.toml), skeleton.py (the human side: T-pose, scale,
heading, contacts), ik_model.py (the G1 side: the IK model, key bodies, T-pose geometry),
targets.py (key-body targets), ik.py (two-stage mink IK), postprocess.py (to G1Motion,
smoothing, ground correction), metrics.py (quality metrics), config.py (settings and error),
retarget.py (the pipeline). Other packages import from here.
"""

from gesture.mocap.bvh import (
    BVH,
    BVHError,
    Skeleton,
    format_bvh,
    load_bvh,
    parse_bvh,
    pose_to_values,
    write_bvh,
)
from gesture.mocap.config import RetargetConfig, RetargetError
from gesture.mocap.ik import warm_up_ik
from gesture.mocap.metrics import RetargetMetrics
from gesture.mocap.presets import BUILTIN_PRESETS, SkeletonPreset, detect_preset, load_preset
from gesture.mocap.retarget import RetargetResult, retarget_bvh, retarget_skeleton_motion

__all__ = [
    "BUILTIN_PRESETS",
    "BVH",
    "BVHError",
    "RetargetConfig",
    "RetargetError",
    "RetargetMetrics",
    "RetargetResult",
    "Skeleton",
    "SkeletonPreset",
    "detect_preset",
    "format_bvh",
    "load_bvh",
    "load_preset",
    "parse_bvh",
    "pose_to_values",
    "retarget_bvh",
    "retarget_skeleton_motion",
    "warm_up_ik",
    "write_bvh",
]
