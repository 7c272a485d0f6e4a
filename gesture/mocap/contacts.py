"""Foot contacts of a retargeted clip and the ground correction that follows them.

Owns where the floor is under the G1: `detect_stance` marks per frame, for each foot on its
own, whether it stands (its sole near the local floor and its horizontal speed low);
`ground_offsets` turns the stance phases into a smooth vertical root offset that puts the
standing feet on z = 0 phase by phase; `ground_report` says which stance frames the offset
could not fix (a foot the IK left above the floor, or one pushed below it), so a bad foot is
reported instead of hidden by a clip-wide lift.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d, median_filter, minimum_filter1d

from gesture.mocap.skeleton import drop_short, true_runs

SIDES = ("left", "right")


@dataclass(frozen=True)
class StanceThresholds:
    """When a G1 foot counts as standing; heights in metres, speeds in m/s."""

    height: float = 0.03  # sole above the local floor (the lowest sole nearby in time)
    speed: float = 0.25  # horizontal foot speed
    floor_window_s: float = 1.0  # span of the local floor's running minimum
    min_frames: int = 4  # shorter stance blips are dropped
    float_tol: float = 0.02  # a stance sole higher than this after correction is reported
    sink_tol: float = 0.005  # a sole deeper than this below the floor is reported


@dataclass
class GroundReport:
    """What the per-phase ground correction did to one clip (source frame rate)."""

    stance: np.ndarray  # (T,2) bool, left/right foot standing
    offset: np.ndarray  # (T,) metres subtracted from the root height
    floating_frames: tuple[int, int] = (0, 0)  # stance frames left above float_tol, per foot
    sunk_frames: tuple[int, int] = (0, 0)  # frames with the sole below -sink_tol, per foot
    warnings: list[str] = field(default_factory=list)


def foot_speed(foot_xy: np.ndarray, fps: float) -> np.ndarray:
    """(T,2) horizontal speed of each foot from its positions (T,2,2)."""
    v = np.zeros(foot_xy.shape[:2])
    if len(foot_xy) > 1:
        v[1:] = np.linalg.norm(np.diff(foot_xy, axis=0), axis=-1) * fps
        v[0] = v[1]
    return v


def detect_stance(sole_z: np.ndarray, foot_xy: np.ndarray, fps: float,
                  planted: np.ndarray | None = None,
                  th: StanceThresholds = StanceThresholds()) -> np.ndarray:  # fmt: skip
    """(T,2) frames each G1 foot stands: low and slow, or planted by the performer.

    The floor under an uncorrected clip is unknown, so height is measured from a running
    minimum of both soles; `planted` (the source's own contacts) adds the frames where the
    performer stands, which is where a foot the IK lifted must be found and reported.
    """
    low = sole_z.min(axis=1)
    window = max(1, round(th.floor_window_s * fps))
    floor = minimum_filter1d(low, window, mode="nearest")
    stance = (sole_z - floor[:, None] < th.height) & (foot_speed(foot_xy, fps) < th.speed)
    for i in range(2):
        drop_short(stance[:, i], th.min_frames)
    if planted is not None:
        stance |= planted
    return stance


def _fill_gaps(raw: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Linear interpolation over frames with no standing foot (a jump keeps its arc)."""
    idx = np.flatnonzero(known)
    return np.interp(np.arange(len(raw)), idx, raw[idx])


def _lower_envelope(x: np.ndarray, width: int) -> np.ndarray:
    """A smooth curve at or under every low point of x: running minimum, then a Gaussian a
    quarter of the window wide (its weight past the window is under 5 %)."""
    return gaussian_filter1d(minimum_filter1d(x, width, mode="nearest"), width / 4.0,
                             mode="nearest")  # fmt: skip


def ground_offsets(sole_z: np.ndarray, stance: np.ndarray, fps: float,
                   blend_s: float) -> np.ndarray | None:  # fmt: skip
    """(T,) root height to subtract so the standing feet touch z = 0, or None without stance.

    In each contact phase the floor is the lowest sole of the frame (the standing foot, or a
    lower one that would otherwise go under the floor); frames where nothing stands are
    interpolated. A 5-frame median keeps single-frame glitches out of the root, and a Gaussian
    a quarter of the blend window wide blends between phases without a step while still
    following a sole that sinks or rises steadily (it keeps linear trends). Whatever that
    leaves under the floor, a glitch frame included, is taken up by a smooth lower envelope of
    the residual, so no sole goes through the floor.
    """
    known = stance.any(axis=1)
    if not known.any():
        return None
    lowest = _fill_gaps(sole_z.min(axis=1), known)
    raw = median_filter(lowest, size=5, mode="nearest") if len(lowest) >= 5 else lowest
    width = max(1, round(blend_s * fps))
    if width < 2:
        return raw
    offset = gaussian_filter1d(raw, width / 4.0, mode="nearest")
    # the smoothing and the median left these frames' lowest sole under z = 0
    below = np.minimum(lowest - offset, 0.0)
    return offset + _lower_envelope(below, width)


def ground_report(stance: np.ndarray, offset: np.ndarray, sole_z: np.ndarray,
                  th: StanceThresholds = StanceThresholds()) -> GroundReport:  # fmt: skip
    """The stance frames the correction could not fix; `sole_z` (T,2) is after correction."""
    floating = tuple(int(np.sum(stance[:, i] & (sole_z[:, i] > th.float_tol))) for i in range(2))
    sunk = tuple(int(np.sum(sole_z[:, i] < -th.sink_tol)) for i in range(2))
    warnings = []
    for i, side in enumerate(SIDES):
        if floating[i]:
            runs = [(a, b) for a, b in true_runs(stance[:, i] & (sole_z[:, i] > th.float_tol))]
            warnings.append(
                f"{side} foot: {floating[i]} stance frames more than {th.float_tol * 1e3:.0f} mm "
                f"above the floor (frames {_spans(runs)}): the IK cannot bring it down"
            )
        if sunk[i]:
            warnings.append(f"{side} foot: {sunk[i]} frames more than {th.sink_tol * 1e3:.0f} mm "
                            "below the floor")  # fmt: skip
    return GroundReport(stance, offset, floating, sunk, warnings)  # type: ignore[arg-type]


def _spans(runs: list[tuple[int, int]], most: int = 4) -> str:
    text = ", ".join(f"{a}-{b - 1}" for a, b in runs[:most])
    return text + (", ..." if len(runs) > most else "")
