"""Retargeting settings and the error a bad clip, preset or setting raises.

`RetargetConfig` is the one place a caller sets how a clip is retargeted; it validates its
fields on construction and raises `RetargetError` (a `UserError`, so the CLI prints it as one
line) naming the flag to change. Every other module of the package reads it, none writes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from control.errors import UserError
from control.motion import REFERENCE_FPS


class RetargetError(UserError, ValueError):
    """A clip or preset that cannot be retargeted; the message says what to pass instead."""


@dataclass(frozen=True)
class RetargetConfig:
    """How to retarget a clip. Defaults follow GMR where it gives a number."""

    preset: str | None = None  # built-in name, TOML path, or None to auto-detect
    upper_body: bool = False  # legs at home, pelvis fixed; waist and arms retargeted
    height: float | None = None  # performer's stature (m); sets the file's unit scale
    smooth: float = 0.0  # Gaussian sigma (s) on the solved trajectories; 0 = off
    ground_blend: float = 0.1  # window (s) over which the ground offset blends between phases
    output_fps: float | None = REFERENCE_FPS  # None keeps the source frame rate
    up: str = "auto"  # file up axis: y, z or auto
    units: str | float = "auto"  # m, cm, mm, metres per unit, or auto
    align_heading: bool = True  # start at the origin facing +x
    max_iters: int = 1  # IK iterations per stage per frame (warm-started; see gesture.mocap.ik)
    first_frame_iters: int = 80  # the first frame starts from the home pose
    tol: float = 1e-3  # stop a stage when its error improves by less than this (m / rad)
    damping: float = 0.5  # mink solve_ik Levenberg-Marquardt damping
    velocity_limit: float = 3.0 * math.pi  # rad/s on every joint
    avoid_self_collision: bool = True

    def __post_init__(self) -> None:
        if self.height is not None and not (0.5 <= self.height <= 2.6):
            raise RetargetError(f"--height is the performer's stature in metres, got {self.height}")
        if self.smooth < 0:
            raise RetargetError(f"smooth must be >= 0 seconds, got {self.smooth}")
        if self.ground_blend < 0:
            raise RetargetError(f"ground_blend must be >= 0 seconds, got {self.ground_blend}")
        if self.output_fps is not None and not self.output_fps > 0:
            raise RetargetError(f"output fps must be positive, got {self.output_fps}")
        if self.up not in ("auto", "y", "z"):
            raise RetargetError(f"up must be auto, y or z, got {self.up!r}")
        if self.max_iters < 1 or self.first_frame_iters < 1:
            raise RetargetError("IK iteration counts must be >= 1")
