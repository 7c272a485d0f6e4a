"""`g1talk render`: videos with sound and contact sheets of the G1, rendered offscreen.

Public API (what `--video OUT.mp4` on say / run / demo calls):

    render_recording(rrd_path, out_path, options=RenderOptions()) -> RenderResult
        A g1talk recording (.rrd) to an MP4 with the turn's audio (out ends in .mp4) or to a
        contact sheet (out ends in .png). The robot comes from world/robot/pelvis and
        joints/<joint>/sim, the ghost from world/reference/pelvis and joints/<joint>/reference,
        the audio from audio/** (AssetAudio WAV), captions from speech/words, gesture labels
        from events/gesture* TextLogs (their time is the stroke), alerts from events/fall and
        events/sim.
    render_motion(motion_or_npz, out_path, options) -> RenderResult
        A G1Motion, kinematically, or tracked through the sim with options.controller.
    render_dialogue(dialogue_path, out_path, options) -> RenderResult
        Runs the dialogue with agent.app.session.run_dialogue(dialogue_path, rrd_path) into
        <out>.rrd first, then renders that recording.
    render_file(input_path, out_path, options) -> RenderResult
        Dispatches on the input's suffix: .npz, .rrd, .yaml / .yml.

All user-fixable problems raise a UserError subclass (the CLI prints one line, exit code 2).
Video frame k shows the pose at t0 + k/fps and audio sample n plays at t0 + n/rate, where t0 is
the first time in the input: the pose and the sound of the same instant coincide in the file
(`g1talk bench render` measures it from the decoded MP4).
"""

from __future__ import annotations

import functools
import importlib
import io
import math
import os
import time
import wave
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.joints import G1_JOINTS
from control.robot import RobotConfig
from control.motion import G1Motion
from control.motion.rotations import yaw_of
CAMERAS = ("front", "side", "three-quarter", "follow")
GHOST_ROOTS = ("robot", "reference")
VIDEO_SUFFIX = ".mp4"
SHEET_SUFFIX = ".png"
MOTION_SUFFIXES = (".npz",)
RECORDING_SUFFIXES = (".rrd",)
DIALOGUE_SUFFIXES = (".yaml", ".yml")

VIDEO_SIZE = (640, 480)
SHEET_CELL = (320, 240)
GESTURE_HOLD_S = 1.5  # a gesture label stays this long after its stroke
GESTURE_LEAD_S = 0.6  # contact sheets also name a gesture this long before its stroke
FLASH_S = 0.25  # the label is drawn highlighted this long from the stroke
PHRASE_GAP_S = 1.0  # a pause this long between word starts begins a new caption
CAPTION_HOLD_S = 1.6  # a caption stays this long after its last word starts
ALERT_HOLD_S = 2.5
VIEW_HEIGHT_M = 2.0  # what a camera frames vertically around the robot
VIEW_WIDTH_M = 1.6
LOOKAT_Z = 0.62  # m: the robot sits a little high in the frame, over the captions
HOME_PELVIS_Z = 0.78


class RenderError(UserError):
    """An input, output or option that g1talk render cannot use."""


class DialogueUnavailable(RenderError):
    """Rendering a dialogue needs the agent's dialogue runner, which is not installed."""


# ----------------------------------------------------------------------------- options, results


@dataclass(frozen=True)
class RenderOptions:
    """What to render and how. width/height None: 640x480 videos, 320x240 sheet cells."""

    width: int | None = None
    height: int | None = None
    fps: float = 25.0  # 25 divides the 50 Hz reference rate: every frame is a recorded pose
    camera: str = "three-quarter"
    ghost: bool | None = None  # None: when the input has a reference pose
    # "robot": the ghost stands on the robot's pelvis, so it shows the joint tracking error (what
    # gestures are judged by) instead of covering the robot whenever the pelvis sways a few cm;
    # "reference": the ghost at the reference's own root (shows drift and falls).
    ghost_root: str = "robot"
    captions: bool = True
    frames: int = 12  # contact sheet cells
    columns: int | None = None  # contact sheet columns; None: a sheet about 3:2
    controller: str | None = None  # .npz only: track through the sim with this controller
    shadows: bool = False
    robot: RobotConfig = RobotConfig()

    def size(self, sheet: bool) -> tuple[int, int]:
        dw, dh = SHEET_CELL if sheet else VIDEO_SIZE
        return (self.width or dw, self.height or dh)

    def check(self, sheet: bool) -> None:
        w, h = self.size(sheet)
        for flag, v in (("--width", w), ("--height", h)):
            if not 16 <= v <= 4096 or v % 2:
                raise RenderError(f"{flag} must be an even number of pixels in 16..4096, got {v}")
        if not 1.0 <= self.fps <= 120.0:
            raise RenderError(f"--fps must be in 1..120, got {self.fps:g}")
        if self.ghost_root not in GHOST_ROOTS:
            raise RenderError(
                f"--ghost-root must be one of {', '.join(GHOST_ROOTS)}, got {self.ghost_root!r}"
            )
        if self.camera not in CAMERAS:
            raise RenderError(f"--camera must be one of {', '.join(CAMERAS)}, got {self.camera!r}")
        if not 1 <= self.frames <= 200:
            raise RenderError(f"--frames must be in 1..200, got {self.frames}")
        if self.columns is not None and not 1 <= self.columns <= self.frames:
            raise RenderError(f"--columns must be in 1..{self.frames}, got {self.columns}")


@dataclass
class RenderResult:
    path: Path
    kind: str  # "video" or "sheet"
    frames: int
    duration_s: float
    width: int
    height: int
    fps: float
    backend: str
    camera: str
    ghost: bool
    audio: bool
    render_s: float  # wall time of the frame loop (render, overlay, encode)
    setup_s: float  # reading the input and starting the renderer
    notes: list[str] = field(default_factory=list)

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.render_s if self.render_s > 0 else float("inf")


# ----------------------------------------------------------------------------- the timeline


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


# ----------------------------------------------------------------------------- sources


def timeline_from_motion(
    motion: G1Motion, controller: str | None = None, robot: RobotConfig = RobotConfig()
) -> Timeline:
    """A motion as it is (kinematic), or tracked through the sim (the motion is the ghost)."""
    title = Path(motion.source).name if motion.source else "motion"
    if controller is None:
        return Timeline(robot=PoseTrack(motion.times, motion.qpos()), title=title)
    from control.rollout import make_controller, rollout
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
    from agent.media.rrd_writer import REFERENCE, ROBOT
    from agent.media.rrd_reader import read_recording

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


# ----------------------------------------------------------------------------- cameras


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


# ----------------------------------------------------------------------------- overlay


_FONT_FILES = {
    True: ("/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf", "DejaVuSans-Bold.ttf"),
    False: ("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "DejaVuSans.ttf"),
}


@functools.lru_cache(maxsize=32)
def _font(size: int, bold: bool = False):
    """DejaVu from the system or from matplotlib's wheel, else Pillow's own font; never fetched."""
    from PIL import ImageFont

    system, bundled = _FONT_FILES[bold]
    candidates = [system]
    try:
        from importlib import resources

        candidates.append(
            str(resources.files("matplotlib") / "mpl-data" / "fonts" / "ttf" / bundled)
        )
    except ModuleNotFoundError:
        pass
    for path in candidates:
        if os.path.isfile(path):
            return ImageFont.truetype(path, size)
    return ImageFont.load_default(size=size)


@dataclass(frozen=True)
class _Phrase:
    start: float
    end: float
    words: tuple[tuple[float, str], ...]


def _phrases(words: list[tuple[float, str]]) -> list[_Phrase]:
    """Words grouped into captions: a new one after a pause or a sentence end."""
    groups: list[list[tuple[float, str]]] = []
    for t, w in sorted(words):
        if (
            not groups
            or t - groups[-1][-1][0] > PHRASE_GAP_S
            or groups[-1][-1][1].rstrip()[-1:] in ".?!"
        ):
            groups.append([])
        groups[-1].append((t, w.strip()))
    out = []
    for i, g in enumerate(groups):
        end = g[-1][0] + CAPTION_HOLD_S
        if i + 1 < len(groups):
            end = min(end, groups[i + 1][0][0])
        out.append(_Phrase(g[0][0], end, tuple(g)))
    return out


@dataclass(frozen=True)
class Bands:
    """Rows the overlay may draw on: `top` rows at the top, `bottom` rows at the bottom."""

    top: int
    bottom: int


def overlay_bands(height: int) -> Bands:
    """The frame's overlay rows; everything between them is the robot's."""
    s = _scale(height)
    return Bands(top=int(s * 46), bottom=int(s * 78))


def _scale(height: int) -> float:
    return height / 480.0


class Overlay:
    """Draws captions, gesture labels, alerts and the time into frames."""

    def __init__(self, timeline: Timeline, width: int, height: int, *, sheet: bool = False):
        self.timeline = timeline
        self.width, self.height = width, height
        self.sheet = sheet
        s = _scale(height)
        self.pad = max(2, int(8 * s))
        self.caption_font = _font(max(8, int(22 * s)), bold=True)
        self.label_font = _font(max(8, int(19 * s)), bold=True)
        self.small_font = _font(max(7, int(15 * s)))
        self.bands = overlay_bands(height)
        self.phrases = _phrases(timeline.words)
        self.lead = GESTURE_LEAD_S if sheet else 0.0

    def draw(self, frame: np.ndarray, t: float) -> np.ndarray:
        from PIL import Image, ImageDraw

        boxes: list[tuple[int, int, int, int, float]] = []  # x0, y0, x1, y1, darkness
        texts: list[tuple[tuple[int, int], str, object, tuple[int, int, int]]] = []
        self._time_stamp(t, boxes, texts)
        y = self._gesture(t, boxes, texts)
        self._alerts(t, y, boxes, texts)
        self._caption(t, boxes, texts)
        for x0, y0, x1, y1, dark in boxes:
            x0, y0, x1, y1 = max(0, x0), max(0, y0), min(self.width, x1), min(self.height, y1)
            if dark < 0:  # a filled highlight box (the stroke flash)
                frame[y0:y1, x0:x1] = (255, 196, 40)
            else:
                frame[y0:y1, x0:x1] = (frame[y0:y1, x0:x1] * dark).astype(np.uint8)
        img = Image.fromarray(frame)
        d = ImageDraw.Draw(img)
        for xy, s, font, color in texts:
            d.text(xy, s, font=font, fill=color)
        return np.asarray(img)

    def _text_box(
        self,
        x: int,
        y: int,
        s: str,
        font,
        color,
        boxes,
        texts,
        dark: float = 0.35,
        right: bool = False,
    ) -> int:
        """A text with a dark box behind it at (x, y) (x is the right edge if right); its bottom."""
        _, _, w, h = font.getbbox(s)
        if right:
            x = x - w - 2 * self.pad
        boxes.append((x, y, x + w + 2 * self.pad, y + h + self.pad, dark))
        texts.append(((x + self.pad, y + self.pad // 2), s, font, color))
        return y + h + self.pad

    def _time_stamp(self, t: float, boxes, texts) -> None:
        s = f"t = {t:.2f} s" if self.sheet else f"{t:5.2f} s"
        self._text_box(
            self.width - self.pad,
            self.pad,
            s,
            self.small_font,
            (235, 235, 235),
            boxes,
            texts,
            right=True,
        )

    def _gesture(self, t: float, boxes, texts) -> int:
        g = self.timeline.gesture_at(t, self.lead)
        if g is None:
            return self.pad
        stroke, label = g
        if not self.sheet and 0.0 <= t - stroke < FLASH_S:
            _, _, x1, y1 = self.label_font.getbbox(label)
            boxes.append(
                (self.pad, self.pad, self.pad + x1 + 2 * self.pad, self.pad + y1 + self.pad, -1.0)
            )
            texts.append(
                ((2 * self.pad, self.pad + self.pad // 2), label, self.label_font, (20, 20, 20))
            )
            return self.pad + y1 + self.pad
        return self._text_box(
            self.pad, self.pad, label, self.label_font, (255, 196, 40), boxes, texts
        )

    def _alerts(self, t: float, y: int, boxes, texts) -> None:
        for ta, s in self.timeline.alerts:
            if ta <= t < ta + ALERT_HOLD_S:
                y = self._text_box(
                    self.pad, y + self.pad // 2, s, self.small_font, (255, 110, 100), boxes, texts
                )

    def _caption(self, t: float, boxes, texts) -> None:
        phrase = next((p for p in self.phrases if p.start <= t < p.end), None)
        if phrase is None:
            return
        said = [w for tw, w in phrase.words if tw <= t]
        font = self.caption_font
        space = font.getlength(" ")
        max_w = self.width - 4 * self.pad
        lines: list[list[str]] = [[]]
        width = 0.0
        for w in said:
            lw = font.getlength(w)
            if lines[-1] and width + space + lw > max_w:
                lines.append([])
                width = 0.0
            width += (space if lines[-1] else 0.0) + lw
            lines[-1].append(w)
        lines = lines[-2:]  # the newest words stay on screen
        line_h = font.getbbox("Hg")[3] + self.pad // 2
        y0 = self.height - self.pad - len(lines) * line_h - self.pad
        widest = max(sum(font.getlength(w) for w in ln) + space * (len(ln) - 1) for ln in lines)
        x0 = int((self.width - widest) / 2)
        boxes.append((x0 - self.pad, y0, int(x0 + widest + self.pad), self.height - self.pad, 0.35))
        y = y0 + self.pad // 2
        for li, ln in enumerate(lines):
            x = x0
            for wi, w in enumerate(ln):
                newest = li == len(lines) - 1 and wi == len(ln) - 1
                texts.append(((int(x), y), w, font, (255, 220, 70) if newest else (245, 245, 245)))
                x += font.getlength(w) + space
            y += line_h


# ----------------------------------------------------------------------------- video and sheet


def _ghost(options: RenderOptions, timeline: Timeline, notes: list[str]) -> bool:
    if options.ghost is False:
        return False
    if timeline.reference is None:
        if options.ghost:
            notes.append("the input has no reference pose: no ghost drawn")
        return False
    return True


def _ghost_poses(
    timeline: Timeline, t: np.ndarray, robot_qpos: np.ndarray, options: RenderOptions
) -> np.ndarray:
    ref = timeline.reference.at(t)
    if options.ghost_root == "robot":
        ref[:, :7] = robot_qpos[:, :7]
    return ref


def _out_kind(out: Path) -> str:
    suffix = out.suffix.lower()
    if suffix == VIDEO_SUFFIX:
        return "video"
    if suffix == SHEET_SUFFIX:
        return "sheet"
    raise RenderError(
        f"output {out} must end in {VIDEO_SUFFIX} (a video) or {SHEET_SUFFIX} (a contact sheet)"
    )


def render_timeline(
    timeline: Timeline,
    out: str | Path,
    options: RenderOptions = RenderOptions(),
    setup_s: float = 0.0,
) -> RenderResult:
    """Render a timeline to an MP4 (with its audio) or a contact-sheet PNG, by out's suffix."""
    out = Path(out)
    kind = _out_kind(out)
    options.check(kind == "sheet")
    if kind == "sheet":
        return _render_sheet(timeline, out, options, setup_s)
    return _render_video(timeline, out, options, setup_s)


def _look(options: RenderOptions):
    from agent.media.video import Look

    return Look(shadows=options.shadows)


def _temp_path(out: Path) -> Path:
    return out.with_name(f".{out.stem}.part{out.suffix}")


def _render_video(
    timeline: Timeline, out: Path, options: RenderOptions, setup_s: float
) -> RenderResult:
    from agent.media.video import Mp4Writer, OffscreenRenderer

    t_setup = time.perf_counter()
    w, h = options.size(sheet=False)
    notes: list[str] = []
    ghost = _ghost(options, timeline, notes)
    ft = timeline.frame_times(options.fps)
    qpos = timeline.robot.at(ft)
    ref = _ghost_poses(timeline, ft, qpos, options) if ghost else None
    duration = len(ft) / options.fps
    audio = timeline.audio_track(float(ft[0]), duration)
    overlay = Overlay(timeline, w, h) if options.captions else None
    part = _temp_path(out)
    with OffscreenRenderer(w, h, _look(options), options.robot) as renderer:
        cams = camera_path(
            options.camera, qpos, w, h, options.fps, float(renderer.model.vis.global_.fovy)
        )
        setup_s += time.perf_counter() - t_setup
        t_loop = time.perf_counter()
        try:
            with Mp4Writer(
                part,
                w,
                h,
                options.fps,
                audio,
                timeline.audio.sample_rate if timeline.audio else 22050,
            ) as writer:
                for k, t in enumerate(ft):
                    frame = renderer.render(qpos[k], cams[k], None if ref is None else ref[k])
                    if overlay is not None:
                        frame = overlay.draw(frame, float(t))
                    writer.write(frame)
            os.replace(part, out)
        finally:
            if part.exists():
                part.unlink()
        render_s = time.perf_counter() - t_loop
    return RenderResult(
        out,
        "video",
        len(ft),
        duration,
        w,
        h,
        options.fps,
        renderer.backend,
        options.camera,
        ghost,
        audio is not None,
        render_s,
        setup_s,
        notes,
    )


@dataclass(frozen=True)
class SheetLayout:
    """A contact sheet: a title bar, then rows x columns cells with gaps around them."""

    columns: int
    rows: int
    cell_width: int
    cell_height: int
    gap: int
    header: int

    @property
    def width(self) -> int:
        return self.columns * self.cell_width + (self.columns + 1) * self.gap

    @property
    def height(self) -> int:
        return self.header + self.rows * self.cell_height + (self.rows + 1) * self.gap

    def origin(self, i: int) -> tuple[int, int]:
        r, c = divmod(i, self.columns)
        return (
            self.gap + c * (self.cell_width + self.gap),
            self.header + self.gap + r * (self.cell_height + self.gap),
        )


def sheet_layout(
    n: int, cell_width: int, cell_height: int, columns: int | None = None
) -> SheetLayout:
    """Grid of n cells; by default as many columns as make the sheet about 3:2."""
    if columns is None:
        columns = max(1, min(n, math.ceil(math.sqrt(n * 1.5 * cell_height / cell_width) - 1e-9)))
    rows = math.ceil(n / columns)
    gap = max(2, cell_height // 40)
    header = max(16, int(cell_height * 0.14))
    return SheetLayout(columns, rows, cell_width, cell_height, gap, header)


def sheet_times(timeline: Timeline, n: int) -> np.ndarray:
    """n times at the centres of n equal slices of the timeline."""
    t0, t1 = timeline.span()
    return t0 + (np.arange(n) + 0.5) * (t1 - t0) / n


def _render_sheet(
    timeline: Timeline, out: Path, options: RenderOptions, setup_s: float
) -> RenderResult:
    from PIL import Image, ImageDraw

    from agent.media.video import OffscreenRenderer

    t_setup = time.perf_counter()
    w, h = options.size(sheet=True)
    notes: list[str] = []
    ghost = _ghost(options, timeline, notes)
    n = options.frames
    layout = sheet_layout(n, w, h, options.columns)
    ts = sheet_times(timeline, n)
    qpos = timeline.robot.at(ts)
    ref = _ghost_poses(timeline, ts, qpos, options) if ghost else None
    overlay = Overlay(timeline, w, h, sheet=True) if options.captions else None
    sheet = Image.new("RGB", (layout.width, layout.height), (24, 26, 30))
    with OffscreenRenderer(w, h, _look(options), options.robot) as renderer:
        # A follow camera on a sheet: each cell centred on its own pose, smoothed over the clip.
        all_q = timeline.robot.at(timeline.frame_times(options.fps))
        cams_all = camera_path(
            options.camera, all_q, w, h, options.fps, float(renderer.model.vis.global_.fovy)
        )
        idx = np.clip(
            np.round((ts - timeline.span()[0]) * options.fps).astype(int),
            0,
            len(cams_all) - 1,
        )
        setup_s += time.perf_counter() - t_setup
        t_loop = time.perf_counter()
        for i, t in enumerate(ts):
            frame = renderer.render(qpos[i], cams_all[idx[i]], None if ref is None else ref[i])
            if overlay is not None:
                frame = overlay.draw(frame, float(t))
            sheet.paste(Image.fromarray(frame), layout.origin(i))
        render_s = time.perf_counter() - t_loop
    t0, t1 = timeline.span()
    title = f"{timeline.title}   {t1 - t0:.1f} s   {n} frames   camera {options.camera}"
    if ghost:
        title += "   blue: reference"
    font = _font(max(8, int(layout.header * 0.6)), bold=True)
    ImageDraw.Draw(sheet).text(
        (layout.gap + 2, max(1, (layout.header - font.size) // 2 + 1)),
        title,
        font=font,
        fill=(235, 235, 235),
    )
    part = _temp_path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        sheet.save(part, format="PNG")
        os.replace(part, out)
    except OSError as exc:
        raise RenderError(f"cannot write {out}: {exc}") from None
    finally:
        if part.exists():
            part.unlink()
    return RenderResult(
        out,
        "sheet",
        n,
        t1 - t0,
        layout.width,
        layout.height,
        options.fps,
        renderer.backend,
        options.camera,
        ghost,
        False,
        render_s,
        setup_s,
        notes,
    )


# ----------------------------------------------------------------------------- entry points


def _start_backend() -> None:
    """Fail fast (before reading or simulating anything) when no GL backend works."""
    from agent.media.video import select_backend

    select_backend()


def render_recording(
    rrd_path: str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """A g1talk recording to an MP4 with its audio (.mp4) or a contact sheet (.png)."""
    out = Path(out_path)
    options.check(_out_kind(out) == "sheet")
    _start_backend()
    t = time.perf_counter()
    timeline = timeline_from_recording(rrd_path)
    return render_timeline(timeline, out, options, time.perf_counter() - t)


def render_motion(
    motion: G1Motion | str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """A G1Motion (or .npz) kinematically, or tracked with options.controller, to .mp4/.png."""
    out = Path(out_path)
    options.check(_out_kind(out) == "sheet")
    _start_backend()
    t = time.perf_counter()
    m = motion if isinstance(motion, G1Motion) else G1Motion.load(motion)
    timeline = timeline_from_motion(m, options.controller, options.robot)
    return render_timeline(timeline, out, options, time.perf_counter() - t)


def render_dialogue(
    dialogue_path: str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """Run a dialogue file into <out>.rrd with the agent's runner, then render that recording."""
    dialogue, out = Path(dialogue_path), Path(out_path)
    options.check(_out_kind(out) == "sheet")
    if not dialogue.is_file():
        raise RenderError(f"dialogue file not found: {dialogue}")
    try:
        session = importlib.import_module("agent.app.session")
    except ModuleNotFoundError as exc:
        if exc.name not in ("agent.app.session", "agent"):
            raise
        session = None
    run = getattr(session, "run_dialogue", None)
    if run is None:
        raise DialogueUnavailable(
            f"cannot render {dialogue}: this g1talk has no dialogue runner (agent.app.session."
            "run_dialogue); record it with `g1talk run` and render the .rrd instead"
        )
    _start_backend()
    rrd = out.with_suffix(".rrd")
    run(dialogue, rrd)
    return render_recording(rrd, out, options)


def render_file(
    input_path: str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """Render a .npz motion, a .rrd recording or a .yaml dialogue to .mp4 or .png."""
    src, out = Path(input_path), Path(out_path)
    _out_kind(out)
    if not src.is_file():
        raise RenderError(f"input not found: {src}")
    suffix = src.suffix.lower()
    if options.controller is not None and suffix not in MOTION_SUFFIXES:
        raise RenderError("--controller applies to a .npz motion only")
    if suffix in MOTION_SUFFIXES:
        return render_motion(src, out, options)
    if suffix in RECORDING_SUFFIXES:
        return render_recording(src, out, options)
    if suffix in DIALOGUE_SUFFIXES:
        return render_dialogue(src, out, options)
    kinds = ", ".join((*MOTION_SUFFIXES, *RECORDING_SUFFIXES, *DIALOGUE_SUFFIXES))
    raise RenderError(
        f"cannot render {src}: expected a G1Motion .npz, a g1talk recording .rrd or "
        f"a dialogue .yaml ({kinds})"
    )


# ----------------------------------------------------------------------------- the sync check


@dataclass(frozen=True)
class SyncTurn:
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
    from control.robot import load_model
    from control.motion.keyframes import minimum_jerk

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
