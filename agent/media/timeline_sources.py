"""Build a `Timeline` from a G1Motion or from a g1talk `.rrd` recording.

`timeline_from_motion` shows a motion as it is (kinematic) or tracked through the sim with a
named controller (the motion then is the ghost). `timeline_from_recording` reads the entities
that agent.media.rrd_writer lays out: robot poses from world/robot/pelvis and
joints/<joint>/sim, the ghost from world/reference/pelvis and joints/<joint>/reference, the audio
from audio/** (AssetAudio WAV, mixed into one track), words from speech/words, gesture labels
from events/gesture* (their time is the stroke) and alerts from events/fall and events/sim.
A recording without robot poses, or with unreadable audio, raises `RenderError`.
"""

from __future__ import annotations

import io
import wave
from pathlib import Path

import numpy as np

from agent.media.render_options import RenderError
from agent.media.timeline import Audio, PoseTrack, Timeline
from control.joints import G1_JOINTS
from control.motion import G1Motion
from control.robot import RobotConfig


def timeline_from_motion(
    motion: G1Motion, controller: str | None = None, robot: RobotConfig = RobotConfig()
) -> Timeline:
    """A motion as it is (kinematic), or tracked through the sim (the motion is the ghost)."""
    title = Path(motion.source).name if motion.source else "motion"
    if controller is None:
        return Timeline(robot=PoseTrack(motion.times, motion.qpos()), title=title)
    from control.controllers import make_controller
    from control.rollout import rollout
    from control.sim import G1Sim, SimConfig

    sim = G1Sim(SimConfig(robot=robot))
    ctl = make_controller(controller, sim)
    times, sim_q, ref_q = [], [], []

    def on_frame(t: float, s: G1Sim, ref_qpos: np.ndarray) -> None:
        times.append(t)
        sim_q.append(s.data.qpos.copy())
        ref_q.append(np.asarray(ref_qpos, dtype=np.float64).copy())

    result = rollout(motion, sim, ctl, on_frame=on_frame, stop_on_fall=False)
    ts = np.asarray(times)
    alerts = []
    if result.fell:
        alerts.append((float(result.fall_time), "the robot fell"))
    if result.unstable:
        alerts.append((float(ts[-1]), "simulation became unstable"))
    return Timeline(
        robot=PoseTrack(ts, np.stack(sim_q)),
        reference=PoseTrack(ts, np.stack(ref_q)),
        alerts=alerts,
        title=f"{title} ({controller} controller)",
    )


def _wav_samples(blob: bytes, where: str) -> tuple[np.ndarray, int]:
    try:
        with wave.open(io.BytesIO(blob), "rb") as w:
            rate, width, channels = w.getframerate(), w.getsampwidth(), w.getnchannels()
            raw = w.readframes(w.getnframes())
    except (wave.Error, EOFError) as exc:
        raise RenderError(f"{where}: the audio is not a readable WAV ({exc})") from None
    dtype = {1: np.uint8, 2: "<i2", 4: "<i4"}.get(width)
    if dtype is None:
        raise RenderError(f"{where}: {8 * width}-bit WAV audio is not supported")
    x = np.frombuffer(raw, dtype=dtype).astype(np.float64)
    x = (x - 128.0) / 128.0 if width == 1 else x / float(2 ** (8 * width - 1))
    if channels > 1:
        x = x.reshape(-1, channels).mean(axis=1)
    return x.astype(np.float32), int(rate)


def _mix(clips: list[tuple[float, np.ndarray, int]]) -> Audio | None:
    """Clips (start, samples, rate) into one track at the first clip's rate."""
    if not clips:
        return None
    rate = clips[0][2]
    start = min(c[0] for c in clips)
    placed = []
    for t, x, r in clips:
        if r != rate:  # linear resampling is plenty for speech on a preview video
            n = round(len(x) * rate / r)
            x = np.interp(np.arange(n) * (r / rate), np.arange(len(x)), x).astype(np.float32)
        placed.append((round((t - start) * rate), x))
    out = np.zeros(max(i + len(x) for i, x in placed), dtype=np.float32)
    for i, x in placed:
        out[i : i + len(x)] += x
    return Audio(np.clip(out, -1.0, 1.0), rate, start)


def _track(rec_joints, rec_root, kind: str, root_entity: str) -> PoseTrack | None:
    """Poses from joints/<joint>/<kind> scalars and a root Transform3D (None if absent)."""
    from agent.media.rrd_reader import RecordingError

    columns = []
    times = None
    for j in G1_JOINTS:
        try:
            t, v = rec_joints.scalars(f"joints/{j}/{kind}")
        except RecordingError:
            return None
        if times is None:
            times = t
        elif len(t) != len(times) or not np.allclose(t, times):
            v = np.interp(times, t, v)
        columns.append(v)
    if times is None or len(times) == 0:
        return None
    qpos = np.zeros((len(times), 36))
    qpos[:, 7:] = np.stack(columns, axis=1)
    try:
        rt, pos, quat_xyzw = rec_root.transforms(root_entity)
    except RecordingError:
        return None
    if len(rt) == 0:
        return None
    root = PoseTrack(
        rt, np.concatenate([pos, quat_xyzw[:, [3, 0, 1, 2]], np.zeros((len(rt), 29))], axis=1)
    )
    qpos[:, :7] = root.at(times)[:, :7]
    return PoseTrack(times, qpos)


def timeline_from_recording(path: str | Path) -> Timeline:
    """Read what a frame shows from a g1talk recording (entity layout: agent.media.rrd_writer)."""
    from agent.media.rrd_reader import read_recording
    from agent.media.rrd_writer import REFERENCE, ROBOT

    path = Path(path)
    # One read per part: a full read would also convert the static meshes (seconds).
    joints = read_recording(path, "joints")
    robot_root = read_recording(path, f"{ROBOT}/pelvis")
    robot = _track(joints, robot_root, "sim", f"{ROBOT}/pelvis")
    if robot is None:
        raise RenderError(
            f"{path} holds no robot poses (joints/<joint>/sim and {ROBOT}/pelvis); "
            "is it a g1talk recording?"
        )
    reference = _track(
        joints, read_recording(path, f"{REFERENCE}/pelvis"), "reference", f"{REFERENCE}/pelvis"
    )
    if reference is None:
        # Reference joints without the ghost's root: put them on the robot's root.
        ref_joints = _track(joints, robot_root, "reference", f"{ROBOT}/pelvis")
        reference = ref_joints
    text = read_recording(path, "speech")
    words = [(t, s) for t, _, s in text.texts("/speech/words")]
    events = read_recording(path, "events")
    gestures, alerts = [], []
    for t, entity, s in events.texts("/events"):
        kind = entity.rsplit("/", 1)[-1]
        if kind.startswith("gesture"):
            gestures.append((t, s))
        elif kind in ("fall", "sim"):
            alerts.append((t, s))
    clips = [
        (t, *_wav_samples(blob, f"{path} audio at {t:.2f} s"))
        for t, blob in read_recording(path, "audio").audio("/audio")
    ]
    return Timeline(
        robot=robot,
        reference=reference,
        words=words,
        gestures=gestures,
        alerts=alerts,
        audio=_mix(clips),
        title=path.name,
    )
