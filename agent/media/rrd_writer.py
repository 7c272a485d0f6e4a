"""Write rerun `.rrd` recordings of a g1talk session: the G1 meshes, joints, audio, words, events.

`Recorder` writes one file (read back by agent.media.rrd_reader, rendered by agent.media.render).

Entity layout (one "time" timeline in seconds):
    world/robot/<body>            Transform3D per frame (simulated robot)
    world/robot/<body>/<geom>     Mesh3D, static (the model's visual meshes)
    world/reference/<body>...     the same for the reference pose (a translucent ghost)
    joints/<joint>/reference|sim  Scalars per frame
    tracking/error                mean |reference - sim| joint error (rad)
    audio/speech                  AssetAudio logged at the time it starts
    speech/words                  TextLog per word at its start time
    events                        TextLog of turns, gestures, falls
The file is finalized (flushed and closed) on normal exit, exceptions and Ctrl-C: use it as a
context manager, or call `close()`. The viewer layout (a blueprint: the 3D eye on the whole robot
from its front left, plots without legends over the curves) is written beside it as `.rbl`:
`rerun say.rrd say.rbl`, or `rerun --serve-web say.rrd say.rbl` for the web viewer.
"""

from __future__ import annotations

import io
import signal
import threading
import wave
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from control.joints import G1_JOINTS
from control.robot import RobotIndex

TIMELINE = "time"
ROBOT = "world/robot"
REFERENCE = "world/reference"
_VISUAL_GROUP = 2  # the menagerie puts visual meshes in geom group 2
_ROBOT_COLOR = (190, 190, 200, 255)
# The 3D eye: the whole standing G1 (1.3 m) from its front left, a three-quarter view.
_EYE_POSITION = (1.7, 1.2, 1.25)
_EYE_TARGET = (0.0, 0.0, 0.72)
_GHOST_COLOR = (80, 170, 255, 70)


def wav_bytes(audio: np.ndarray, sample_rate: int) -> bytes:
    """Mono float audio in [-1, 1] as 16-bit WAV file bytes."""
    pcm = (np.clip(np.asarray(audio, dtype=np.float64), -1.0, 1.0) * 32767).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(pcm.tobytes())
    return buf.getvalue()


@dataclass
class _Track:
    """Per-frame samples buffered until flush (send_columns is far faster than log per frame)."""

    times: list[float] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)


def layout_path(recording: str | Path) -> Path:
    """The viewer layout (blueprint) written beside a recording: `say.rrd` -> `say.rbl`."""
    return Path(recording).with_suffix(".rbl")


class Recorder:
    """Writes one `.rrd` file; buffered per frame, flushed in columns."""

    def __init__(self, path: str | Path, model: mujoco.MjModel, *, ghost: bool = True,
                 application_id: str = "g1talk"):  # fmt: skip
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.model = model
        self.index = RobotIndex.of(model)
        self.ghost = ghost
        self.rec = rr.RecordingStream(application_id)
        self.rec.set_log_time_enabled(False)  # everything lives on the speech timeline
        self.rec.save(str(self.path))
        self._closed = False
        self._body_names = [
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)
        ]
        self._ghost_data = mujoco.MjData(model) if ghost else None
        self._robot_track = _Track()
        self._ghost_track = _Track()
        self._joint_tracks: dict[str, _Track] = {"reference": _Track(), "sim": _Track()}
        self._error_track = _Track()
        # The layout goes beside the data: a blueprint store inside the .rrd keeps rerun 0.41's
        # web viewer (`rerun --serve-web`) from showing the recording at all.
        self.default_blueprint().save(application_id, str(layout_path(self.path)))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)  # MuJoCo's frame
        self._log_meshes(ROBOT, _ROBOT_COLOR)
        if ghost:
            self._log_meshes(REFERENCE, _GHOST_COLOR)
        self._log_series_styles()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Flush buffered frames and finalize the file; safe to call twice, also on Ctrl-C."""
        if self._closed:
            return
        self._closed = True
        # A second Ctrl-C while flushing must not leave a truncated file.
        old = None
        if threading.current_thread() is threading.main_thread():
            old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self.flush()
            self.rec.flush()
            self.rec.disconnect()
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)

    # ------------------------------------------------------------------ static content
    def default_blueprint(self) -> rrb.Blueprint:
        arm_joints = [j for j in G1_JOINTS if "shoulder" in j or "elbow" in j]
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(name="G1", origin="world", eye_controls=rrb.EyeControls3D(
                    kind=rrb.Eye3DKind.Orbital, position=_EYE_POSITION,
                    look_target=_EYE_TARGET, eye_up=(0.0, 0.0, 1.0))),  # fmt: skip
                rrb.Vertical(
                    rrb.AudioView(name="Speech", origin="audio"),
                    rrb.TextLogView(name="Words & events", contents=["speech/**", "events/**"]),
                    # 16 series in two colours: the title is the legend, the lines keep the room.
                    rrb.TimeSeriesView(
                        name="Arm joints (rad): reference blue, sim orange",
                        contents=[f"joints/{j}/**" for j in arm_joints],
                        plot_legend=rrb.PlotLegend(visible=False),
                    ),
                    rrb.TimeSeriesView(name="Tracking error (rad, mean over joints)",
                                       origin="tracking",
                                       plot_legend=rrb.PlotLegend(visible=False)),  # fmt: skip
                    row_shares=[1, 2, 3, 1],
                ),
                column_shares=[3, 2],
            ),
            rrb.TimePanel(timeline=TIMELINE, state="expanded"),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
        )

    def _log_meshes(self, root: str, color: tuple[int, int, int, int]) -> None:
        m = self.model
        for g in range(m.ngeom):
            if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or m.geom_group[g] != _VISUAL_GROUP:
                continue
            mesh = m.geom_dataid[g]
            v0, nv = m.mesh_vertadr[mesh], m.mesh_vertnum[mesh]
            f0, nf = m.mesh_faceadr[mesh], m.mesh_facenum[mesh]
            rgba = m.geom_rgba[g]
            c = color if root == REFERENCE else tuple(int(255 * x) for x in rgba)
            entity = f"{root}/{self._body_names[m.geom_bodyid[g]]}/geom_{g}"
            self.rec.log(
                entity,
                rr.Transform3D(
                    translation=m.geom_pos[g], quaternion=rr.Quaternion(xyzw=_xyzw(m.geom_quat[g]))
                ),
                rr.Mesh3D(
                    vertex_positions=m.mesh_vert[v0 : v0 + nv],
                    triangle_indices=m.mesh_face[f0 : f0 + nf],
                    vertex_normals=_vertex_normals(m.mesh_vert[v0 : v0 + nv],
                                                   m.mesh_face[f0 : f0 + nf]),  # fmt: skip
                    albedo_factor=c,
                ),
                static=True,
            )

    def _log_series_styles(self) -> None:
        for j in G1_JOINTS:
            self.rec.log(f"joints/{j}/reference", rr.SeriesLines(colors=[80, 170, 255],
                         names=f"{j} ref"), static=True)  # fmt: skip
            self.rec.log(f"joints/{j}/sim", rr.SeriesLines(colors=[255, 140, 60],
                         names=f"{j} sim"), static=True)  # fmt: skip

    # ------------------------------------------------------------------ per-frame data
    def log_frame(self, t: float, data: mujoco.MjData, ref_qpos: np.ndarray | None = None) -> None:
        """Buffer the simulated robot's body poses and joints at time t (and the reference)."""
        self._robot_track.times.append(t)
        self._robot_track.values.append(np.hstack([data.xpos, data.xquat]).copy())
        q_sim = data.qpos[self.index.qpos_adr].copy()
        self._joint_tracks["sim"].times.append(t)
        self._joint_tracks["sim"].values.append(q_sim)
        if ref_qpos is not None:
            self.log_reference(t, ref_qpos)
            err = float(np.mean(np.abs(ref_qpos[7:] - q_sim)))
            self._error_track.times.append(t)
            self._error_track.values.append(np.array([err]))

    def log_reference(self, t: float, ref_qpos: np.ndarray) -> None:
        """Buffer the reference pose (36 qpos values) at time t: joint scalars and the ghost."""
        self._joint_tracks["reference"].times.append(t)
        self._joint_tracks["reference"].values.append(np.asarray(ref_qpos[7:], dtype=float).copy())
        if self._ghost_data is not None:
            self._ghost_data.qpos[:] = ref_qpos
            mujoco.mj_kinematics(self.model, self._ghost_data)
            self._ghost_track.times.append(t)
            self._ghost_track.values.append(
                np.hstack([self._ghost_data.xpos, self._ghost_data.xquat]).copy()
            )

    def flush(self) -> None:
        """Send buffered frames as columns."""
        self._send_bodies(ROBOT, self._robot_track)
        self._send_bodies(REFERENCE, self._ghost_track)
        for kind, track in self._joint_tracks.items():
            if track.times:
                values = np.stack(track.values)
                times = rr.TimeColumn(TIMELINE, duration=np.array(track.times))
                for j, name in enumerate(G1_JOINTS):
                    self.rec.send_columns(
                        f"joints/{name}/{kind}",
                        indexes=[times],
                        columns=rr.Scalars.columns(scalars=values[:, j]),
                    )
            self._joint_tracks[kind] = _Track()
        if self._error_track.times:
            self.rec.send_columns(
                "tracking/error",
                indexes=[rr.TimeColumn(TIMELINE, duration=np.array(self._error_track.times))],
                columns=rr.Scalars.columns(scalars=np.stack(self._error_track.values)[:, 0]),
            )
            self._error_track = _Track()

    def _send_bodies(self, root: str, track: _Track) -> None:
        if not track.times:
            return
        frames = np.stack(track.values)  # (T, nbody, 7)
        times = rr.TimeColumn(TIMELINE, duration=np.array(track.times))
        for b in range(1, self.model.nbody):
            self.rec.send_columns(
                f"{root}/{self._body_names[b]}",
                indexes=[times],
                columns=rr.Transform3D.columns(
                    translation=frames[:, b, :3], quaternion=_xyzw(frames[:, b, 3:7])
                ),
            )
        track.times.clear()
        track.values.clear()

    # ------------------------------------------------------------------ speech and events
    def log_audio(self, t_start: float, audio: np.ndarray, sample_rate: int,
                  entity: str = "audio/speech") -> None:  # fmt: skip
        """The waveform as a WAV asset that starts playing at t_start."""
        self.rec.set_time(TIMELINE, duration=t_start)
        self.rec.log(entity, rr.AssetAudio(contents=wav_bytes(audio, sample_rate),
                                           media_type="audio/wav"))  # fmt: skip

    def log_word(self, t: float, word: str) -> None:
        self.rec.set_time(TIMELINE, duration=t)
        self.rec.log("speech/words", rr.TextLog(word, level="INFO"))

    def log_event(self, t: float, text: str, level: str = "INFO", kind: str = "info") -> None:
        self.rec.set_time(TIMELINE, duration=t)
        self.rec.log(f"events/{kind}", rr.TextLog(text, level=level))


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    return np.asarray(wxyz)[..., [1, 2, 3, 0]]


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, so the meshes shade smoothly."""
    v = verts.astype(np.float64)
    tri = v[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, faces[:, k], n)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return (out / np.maximum(norm, 1e-12)).astype(np.float32)
