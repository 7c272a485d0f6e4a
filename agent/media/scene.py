"""What the renderer is given per frame besides the robot: the camera path, the ghost, the look.

`camera_path` frames the robot from the front, the side, three-quarter, or following the pelvis
(smoothed so the view does not shake). `ghost_shown` decides whether the reference ghost is
drawn (and notes why not when it was asked for), `ghost_poses` places it on the robot's pelvis
or at the reference's own root, and `renderer_look` turns the options into the renderer's Look.
"""

from __future__ import annotations

import math

import numpy as np

from agent.media.render_options import RenderOptions
from agent.media.timeline import Timeline
from control.motion.rotations import yaw_of

VIEW_HEIGHT_M = 2.0  # what a camera frames vertically around the robot
VIEW_WIDTH_M = 1.6
LOOKAT_Z = 0.62  # m: the robot sits a little high in the frame, over the captions
HOME_PELVIS_Z = 0.78


def _smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing along axis 0 (edges held), so a follow cam does not shake."""
    if len(x) < 2 or sigma_frames <= 0:
        return x.copy()
    r = int(3 * sigma_frames) + 1
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    padded = np.concatenate([np.repeat(x[:1], r, axis=0), x, np.repeat(x[-1:], r, axis=0)])
    return np.stack([np.convolve(padded[:, c], k, mode="valid") for c in range(x.shape[1])], axis=1)


def camera_path(
    name: str, qpos: np.ndarray, width: int, height: int, fps: float, fovy_deg: float = 45.0
) -> list:
    """A CameraPose per frame for qpos (N, 36): front, side, three-quarter, or follow (pelvis)."""
    from agent.media.video import CameraPose

    heading = math.degrees(yaw_of(qpos[0, 3:7]))
    half_v = math.radians(fovy_deg) / 2
    half_h = math.atan(math.tan(half_v) * width / height)
    base = max(0.5 * VIEW_HEIGHT_M / math.tan(half_v), 0.5 * VIEW_WIDTH_M / math.tan(half_h))
    azimuth = {"front": 180.0, "side": 90.0, "three-quarter": 145.0, "follow": 145.0}[name]
    azimuth += heading
    pelvis = qpos[:, :3]
    if name == "follow":
        path = _smooth(pelvis, 0.3 * fps)
        z = np.clip(path[:, 2] - (HOME_PELVIS_Z - LOOKAT_Z), 0.3, None)
        return [
            CameraPose((float(p[0]), float(p[1]), float(zz)), 0.92 * base, azimuth, -10.0)
            for p, zz in zip(path, z)
        ]
    center = pelvis[:, :2].mean(axis=0)
    spread = float(np.max(np.linalg.norm(pelvis[:, :2] - center, axis=1)))
    pose = CameraPose(
        (float(center[0]), float(center[1]), LOOKAT_Z), base + 1.6 * spread, azimuth, -8.0
    )
    return [pose] * len(qpos)


def ghost_shown(options: RenderOptions, timeline: Timeline, notes: list[str]) -> bool:
    """Whether the ghost is drawn: asked for (or by default) and the input has a reference."""
    if options.ghost is False:
        return False
    if timeline.reference is None:
        if options.ghost:
            notes.append("the input has no reference pose: no ghost drawn")
        return False
    return True


def ghost_poses(
    timeline: Timeline, t: np.ndarray, robot_qpos: np.ndarray, options: RenderOptions
) -> np.ndarray:
    """The reference poses at t, on the robot's root when options.ghost_root is "robot"."""
    ref = timeline.reference.at(t)
    if options.ghost_root == "robot":
        ref[:, :7] = robot_qpos[:, :7]
    return ref


def renderer_look(options: RenderOptions):
    """The renderer's Look for these options (shadows on or off)."""
    from agent.media.video import Look

    return Look(shadows=options.shadows)
