"""The pieces a composed bootstrap motion is built from.

- `keyframe_track`: minimum-jerk interpolation through keyframes, so every segment starts and
  ends at zero velocity (a sum of such tracks has no velocity jumps);
- `drift_keyframes`: the keyframes of a slow hold-and-move signal (weight shifts, waist drift);
- `Gesture`: one placed gesture (beat unit or library clip): its active span and the offsets
  and event rows it gives at a scale, so the composer can shrink or drop it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from control.motion.keyframes import minimum_jerk


def keyframe_track(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Minimum-jerk interpolation through keyframes (K,) x (K,D), held before and after."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(t), values.shape[1])).copy()
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[seg + 1] - times[seg], 1e-9)
    s = minimum_jerk((t - times[seg]) / span)[:, None]
    return values[seg] + (values[seg + 1] - values[seg]) * s


def drift_keyframes(rng: np.random.Generator, duration: float, hold: tuple[float, float],
                    move: tuple[float, float],
                    sample: Callable[[float], float]) -> tuple[list, list]:  # fmt: skip
    """Keyframes of a slow hold-and-move signal; `sample(previous)` draws the next value."""
    times, values = [0.0], [sample(0.0)]
    t = 0.0
    while t < duration:
        t += rng.uniform(*hold)
        times.append(t)
        values.append(values[-1])
        t += rng.uniform(*move)
        times.append(t)
        values.append(sample(values[-1]))
    return times, values


@dataclass
class Gesture:
    """One gesture of a take: its offsets come from `build(scale)` on the frames [a, b)."""

    kind: str  # beat | semantic
    start: float  # s, active span (rest outside)
    end: float
    build: Callable[[float], tuple[int, np.ndarray]]
    events: Callable[[float], list[dict]]
    scale: float = 1.0
