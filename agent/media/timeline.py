"""The timeline a render draws: robot and reference poses, words, gestures, alerts, audio.

`Timeline` puts everything a frame shows on one time axis in seconds. `PoseTrack` interpolates
recorded poses (36 qpos values) at any time; `Audio` is one mono track placed on the axis. The
frame times start at the first time in the input (`Timeline.span`), and `audio_track` cuts the
sound from that same instant, so frame k and sample n of one instant coincide in the output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

GESTURE_HOLD_S = 1.5  # a gesture label stays this long after its stroke


@dataclass
class PoseTrack:
    """Robot poses (T, 36) qpos at increasing times (T,)."""

    times: np.ndarray
    qpos: np.ndarray

    def at(self, t: np.ndarray) -> np.ndarray:
        """qpos at times t (N,): joints and position linear, orientation normalized-linear."""
        t = np.asarray(t, dtype=np.float64)
        ts, q = self.times, self.qpos
        if len(ts) == 1:
            return np.repeat(q[:1], len(t), axis=0)
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        a = np.clip((t - ts[i]) / np.maximum(ts[i + 1] - ts[i], 1e-12), 0.0, 1.0)[:, None]
        out = q[i] * (1 - a) + q[i + 1] * a
        q0, q1 = q[i, 3:7], q[i + 1, 3:7]
        q1 = np.where(np.sum(q0 * q1, axis=1, keepdims=True) < 0, -q1, q1)
        quat = q0 * (1 - a) + q1 * a
        out[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        return out


@dataclass
class Audio:
    samples: np.ndarray  # float32 mono in [-1, 1]
    sample_rate: int
    start: float  # s, on the timeline

    @property
    def end(self) -> float:
        return self.start + len(self.samples) / self.sample_rate


@dataclass
class Timeline:
    """Everything a frame shows, on one time axis (s)."""

    robot: PoseTrack
    reference: PoseTrack | None = None
    words: list[tuple[float, str]] = field(default_factory=list)
    gestures: list[tuple[float, str]] = field(default_factory=list)  # (stroke time, label)
    alerts: list[tuple[float, str]] = field(default_factory=list)
    audio: Audio | None = None
    title: str = ""

    def span(self) -> tuple[float, float]:
        t0 = float(self.robot.times[0])
        t1 = float(self.robot.times[-1])
        if self.reference is not None:
            t0, t1 = (
                min(t0, float(self.reference.times[0])),
                max(t1, float(self.reference.times[-1])),
            )
        if self.audio is not None:
            t0, t1 = min(t0, self.audio.start), max(t1, self.audio.end)
        return t0, t1

    def frame_times(self, fps: float) -> np.ndarray:
        t0, t1 = self.span()
        n = max(1, math.ceil((t1 - t0) * fps - 1e-3))  # a stray millisecond adds no frame
        return t0 + np.arange(n) / fps

    def gesture_at(self, t: float, lead: float = 0.0) -> tuple[float, str] | None:
        """The gesture whose window [stroke - lead, stroke + hold) holds t (the latest stroke)."""
        active = [g for g in self.gestures if g[0] - lead <= t < g[0] + GESTURE_HOLD_S]
        return max(active) if active else None

    def audio_track(self, t0: float, seconds: float) -> np.ndarray | None:
        """The audio from t0 for `seconds`, silence-padded (None when there is no audio)."""
        if self.audio is None:
            return None
        a = self.audio
        out = np.zeros(round(seconds * a.sample_rate), dtype=np.float32)
        offset = round((a.start - t0) * a.sample_rate)
        src = a.samples[max(0, -offset) :]
        dst = max(0, offset)
        n = max(0, min(len(src), len(out) - dst))
        out[dst : dst + n] = src[:n]
        return out
