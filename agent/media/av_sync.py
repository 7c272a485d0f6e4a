"""The audio/video sync check behind `g1talk bench render`.

`write_sync_turn` records a turn-like recording whose right arm strikes at known times while a
click sounds; `measure_av_offset` finds each stroke again in the decoded MP4 (the motion peak
between frames, the click's onset in the audio) and reports video minus audio per stroke.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.media.overlay import overlay_bands
from agent.media.render_options import RenderError
from control.motion import G1Motion


@dataclass(frozen=True)
class SyncTurn:
    """A sync-check recording and the times of its strokes."""

    path: Path
    strokes: tuple[float, ...]  # s: the hand's velocity peak and the click, both


def write_sync_turn(
    path: str | Path, seconds: float = 10.0, strokes: tuple[float, ...] | None = None
) -> SyncTurn:
    """A recording made like a turn: the right arm strikes at each stroke and a click sounds.

    The strike is a minimum-jerk raise whose velocity peaks at the stroke; the arm holds, then
    lowers slowly (its velocity peak far from the stroke). Strokes fall between video frames on
    purpose (x.5 frames at 25 fps), so the measurement has to resolve sub-frame timing.
    """
    import mujoco

    from agent.media.rrd_writer import Recorder
    from control.joints import HOME_PELVIS_HEIGHT, JOINT_INDEX, home_pose
    from control.motion import minimum_jerk
    from control.robot import load_model

    if strokes is None:
        strokes = tuple(s for s in (1.5, 4.3, 7.1, 9.06) if s + 0.4 < seconds)
    fps = 50.0
    t = np.arange(round(seconds * fps) + 1) / fps
    q = np.tile(home_pose(), (len(t), 1))
    raised = {"right_shoulder_pitch": -1.3, "right_shoulder_roll": -0.25, "right_elbow": 0.35}
    rise, hold, fall = 0.24, 0.7, 1.0
    for s in strokes:
        up = minimum_jerk((t - (s - rise / 2)) / rise) - minimum_jerk(
            (t - (s + rise / 2 + hold)) / fall
        )
        for name, value in raised.items():
            j = JOINT_INDEX[name]
            q[:, j] += up * (value - home_pose()[j])
    root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (len(t), 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    motion = G1Motion(fps, root, quat, q, source="sync_turn")
    rate = 22050
    n = round(seconds * rate)
    audio = 0.02 * np.sin(2 * np.pi * 140.0 * np.arange(n) / rate)  # a quiet hum, not silence
    click = 0.8 * np.exp(-np.arange(int(0.012 * rate)) / (0.003 * rate))
    click *= np.sign(np.sin(2 * np.pi * 1800.0 * np.arange(len(click)) / rate) + 1e-9)
    for s in strokes:
        i = round(s * rate)
        audio[i : i + len(click)] += click[: n - i]
    model = load_model()
    data = mujoco.MjData(model)
    path = Path(path)
    qpos = motion.qpos()
    # The reference differs from the robot only in a still left arm: the ghost costs what a
    # turn's ghost costs, while everything that moves at the strokes moves in both at once.
    ref = qpos.copy()
    ref[:, 7 + JOINT_INDEX["left_shoulder_roll"]] += 0.25
    ref[:, 7 + JOINT_INDEX["left_elbow"]] -= 0.3
    with Recorder(path, model, ghost=True) as rec:
        rec.log_audio(0.0, audio, rate)
        for k, ti in enumerate(t):
            data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(model, data)
            rec.log_frame(float(ti), data, ref[k])
        for i, s in enumerate(strokes):
            rec.log_word(s, ("one", "two", "three", "four", "five")[i % 5])
            rec.log_event(s, "BEAT", kind="gesture")
    return SyncTurn(path, tuple(strokes))


@dataclass(frozen=True)
class SyncMeasurement:
    """Per-stroke offsets of the video's motion peak from the audio's click onset."""

    offsets_ms: tuple[float, ...]  # video stroke minus audio onset, per stroke

    @property
    def mean_ms(self) -> float:
        return float(np.mean(self.offsets_ms)) if self.offsets_ms else float("nan")

    @property
    def max_abs_ms(self) -> float:
        return float(np.max(np.abs(self.offsets_ms))) if self.offsets_ms else float("nan")


def measure_av_offset(
    mp4: str | Path, strokes: tuple[float, ...], window_s: float = 0.35
) -> SyncMeasurement:
    """Find each stroke in the decoded video (motion peak) and audio (click onset); compare.

    Video: the mean absolute change between consecutive decoded frames, in the rows between
    the overlay bands, peaks while the arm moves fastest; its centroid above half the peak (each
    difference placed between its two frames' presentation times) is the stroke's time.
    Audio: the first decoded sample whose magnitude reaches half the click's peak.
    """
    from agent.media.video import decode_audio, decode_frames

    times, frames = decode_frames(mp4)
    if len(frames) < 3:
        raise RenderError(f"{mp4} has too few frames to measure")
    h = frames[0].shape[0]
    bands = overlay_bands(h)
    gray = np.stack(
        [f[bands.top : h - bands.bottom].astype(np.float32).mean(axis=2) for f in frames]
    )
    diff = np.abs(np.diff(gray, axis=0)).mean(axis=(1, 2))
    mid = 0.5 * (times[1:] + times[:-1])
    a_start, samples, rate = decode_audio(mp4)
    env = np.abs(samples)
    offsets = []
    for s in strokes:
        sel = np.flatnonzero(np.abs(mid - s) <= window_s)
        if len(sel) < 3:
            continue
        d = diff[sel]
        peak = int(np.argmax(d))
        lo, hi = peak, peak
        while lo > 0 and d[lo - 1] >= 0.5 * d[peak]:
            lo -= 1
        while hi < len(d) - 1 and d[hi + 1] >= 0.5 * d[peak]:
            hi += 1
        wts = d[lo : hi + 1] - 0.5 * d[peak] + 1e-9
        video_t = float(np.sum(mid[sel][lo : hi + 1] * wts) / np.sum(wts))
        i0 = max(0, int((s - window_s - a_start) * rate))
        i1 = min(len(env), int((s + window_s - a_start) * rate))
        seg = env[i0:i1]
        if len(seg) == 0 or seg.max() <= 0:
            continue
        onset = i0 + int(np.argmax(seg >= 0.5 * seg.max()))
        audio_t = a_start + onset / rate
        offsets.append(1e3 * (video_t - audio_t))
    return SyncMeasurement(tuple(offsets))
