"""g1talk render: MP4s with sound, contact sheets, recordings as `say` writes them, clear errors."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from PIL import Image

from agent.media import (
    DialogueUnavailable,
    Recorder,
    RenderError,
    RenderOptions,
    render_dialogue,
    render_file,
    render_motion,
    render_recording,
    replay_to_recording,
    sheet_layout,
    timeline_from_recording,
    video,  # the module: its backend probe is patched below
)
from control.controllers import make_controller
from control.joints import JOINT_INDEX
from control.motion import G1Motion
from control.motion.keyframes import BUNDLED_MOTION
from control.rollout import rollout
from control.sim import G1Sim

RATE = 22050
SPEECH_START = 0.2  # s: the audio starts after the motion does, as in a turn
SPEECH_S = 0.9


def short_motion(seconds: float = 1.0) -> G1Motion:
    m = G1Motion.load(BUNDLED_MOTION)
    return m.slice(int(1.0 * m.fps), int((1.0 + seconds) * m.fps) + 1)


@pytest.fixture(scope="module")
def say_recording(tmp_path_factory) -> Path:
    """A recording laid out like `g1talk say` writes one: tracked motion, audio, words, gesture."""
    path = tmp_path_factory.mktemp("say") / "say.rrd"
    sim = G1Sim()
    ctl = make_controller("baseline", sim)
    t = np.arange(int(SPEECH_S * RATE)) / RATE
    speech = 0.3 * np.sin(2 * np.pi * 220.0 * t)  # starts at full loudness: a sharp onset
    with Recorder(path, sim.model) as rec:
        rollout(
            short_motion(),
            sim,
            ctl,
            on_frame=lambda ti, s, ref: rec.log_frame(ti, s.data, ref),
            stop_on_fall=False,
        )
        rec.log_audio(SPEECH_START, speech, RATE)
        for ti, w in ((0.2, "Hello"), (0.45, "there,"), (0.7, "friend.")):
            rec.log_word(ti, w)
        rec.log_event(0.5, "HAND WAVE", kind="gesture")
    return path


@pytest.mark.slow
def test_mp4_has_expected_frames_duration_and_audio(say_recording, tmp_path):
    out = tmp_path / "say.mp4"
    result = render_recording(say_recording, out, RenderOptions(width=160, height=120, fps=10))
    # The motion spans 0..1.0 s and the speech 0.2..1.1 s: the video covers both.
    expected_frames = int(np.ceil((SPEECH_START + SPEECH_S) * 10 - 1e-6))
    assert result.frames == expected_frames and result.ghost and result.audio
    info = video.probe_mp4(out)
    assert (info.width, info.height, info.frames) == (160, 120, expected_frames)
    assert info.duration_s == pytest.approx(expected_frames / 10, abs=0.05)
    assert info.audio_rate == RATE
    assert info.audio_duration_s == pytest.approx(expected_frames / 10, abs=0.05)
    # Decoded AAC carries at most one padded frame of 1024 samples beyond the content.
    assert expected_frames / 10 * RATE <= info.audio_samples <= expected_frames / 10 * RATE + 1024
    start, samples, rate = video.decode_audio(out)
    onset = start + np.argmax(np.abs(samples) > 0.1) / rate
    assert onset == pytest.approx(SPEECH_START, abs=0.01)  # the speech starts where it was logged


@pytest.mark.slow
def test_recording_timeline_has_words_gestures_and_audio(say_recording):
    tl = timeline_from_recording(say_recording)
    assert [w for _, w in tl.words] == ["Hello", "there,", "friend."]
    assert tl.gestures == [(pytest.approx(0.5), "HAND WAVE")]
    assert tl.audio.start == pytest.approx(SPEECH_START) and tl.audio.sample_rate == RATE
    assert tl.reference is not None and tl.robot.qpos.shape[1] == 36
    assert tl.span() == (pytest.approx(0.0), pytest.approx(SPEECH_START + SPEECH_S, abs=1e-3))


def test_the_viewer_layout_lies_beside_the_recording(say_recording):
    """The .rrd holds the data only (a blueprint inside keeps rerun's web viewer from showing
    it); the .rbl beside it holds the layout with the 3D eye on the whole robot."""
    from rerun.chunk import RrdReader

    from agent.media import layout_path

    data, layout = RrdReader(str(say_recording)), RrdReader(str(layout_path(say_recording)))
    assert data.blueprints() == [] and len(data.recordings()) == 1
    (bp,) = layout.blueprints()
    assert bp.application_id == data.recordings()[0].application_id == "g1talk"
    chunks = layout.store(store=bp).stream().to_chunks()
    eye = [c for c in chunks if str(c.entity_path).endswith("/EyeControls3D")]
    assert eye, "the 3D view has no eye set"
    legends = [c for c in chunks if str(c.entity_path).endswith("/PlotLegend")]
    assert len(legends) == 2  # both plots keep their legends off the curves


@pytest.mark.slow
def test_contact_sheet_has_the_grid_size(say_recording, tmp_path):
    out = tmp_path / "say.png"
    opts = RenderOptions(width=96, height=72, frames=5, columns=3, camera="follow")
    result = render_recording(say_recording, out, opts)
    layout = sheet_layout(5, 96, 72, 3)
    assert (layout.columns, layout.rows) == (3, 2)
    assert layout.width == 3 * 96 + 4 * layout.gap
    assert layout.height == layout.header + 2 * 72 + 3 * layout.gap
    img = np.asarray(Image.open(out))
    assert img.shape == (layout.height, layout.width, 3)
    assert (result.width, result.height, result.frames) == (layout.width, layout.height, 5)
    for i in range(5):  # every cell holds a rendered frame, not the sheet background
        x, y = layout.origin(i)
        assert img[y : y + 72, x : x + 96].std() > 10


@pytest.mark.slow
def test_replay_recording_renders(tmp_path):
    rrd = tmp_path / "replay.rrd"
    replay_to_recording(short_motion(0.5), rrd)
    result = render_recording(
        rrd, tmp_path / "replay.mp4", RenderOptions(width=96, height=72, fps=10, camera="side")
    )
    assert result.ghost and not result.audio and result.frames == 5
    assert video.probe_mp4(tmp_path / "replay.mp4").audio_rate is None


@pytest.mark.slow
def test_motion_npz_renders_kinematic_and_tracked(tmp_path):
    npz = short_motion(0.4).save(tmp_path / "m.npz")
    kin = render_file(
        npz, tmp_path / "kin.mp4", RenderOptions(width=64, height=48, fps=10, camera="front")
    )
    assert kin.frames == 4 and not kin.ghost
    tracked = render_motion(
        npz,
        tmp_path / "tracked.png",
        RenderOptions(width=64, height=48, frames=2, controller="baseline"),
    )
    assert tracked.ghost


@pytest.mark.slow
def test_ghost_parts_hide_where_the_robot_matches():
    q = short_motion().qpos()[10]
    with video.OffscreenRenderer(64, 48) as r:
        cam = video.CameraPose((0.0, 0.0, 0.62), 2.4, 145.0, -8.0)
        same = r.render(q, cam, q.copy())
        assert np.all(r.model.geom_rgba[r.render_model.ghost_geoms, 3] == 0)
        assert np.array_equal(same, r.render(q, cam))
        moved = q.copy()
        moved[7 + JOINT_INDEX["right_shoulder_pitch"]] -= 1.0
        r.render(q, cam, moved)
        shown = r.model.geom_rgba[r.render_model.ghost_geoms, 3] > 0
        assert 0 < shown.sum() < len(shown)  # the arm shows, the rest stays hidden


def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    from agent.cli.main import main

    monkeypatch.setattr(sys, "argv", ["g1talk", *args])
    with pytest.raises(SystemExit) as exc:
        main()
    return exc.value.code, capsys.readouterr().err


def test_missing_backend_is_one_clear_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(video, "_selected", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.delitem(sys.modules, "OpenGL", raising=False)  # as in a fresh process
    monkeypatch.setattr(video, "_probe", lambda name: f"lib{name} not found")
    with pytest.raises(video.RenderBackendError) as err:
        video.select_backend()
    msg = str(err.value)
    assert "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri" in msg and "libosmesa6" in msg
    npz = short_motion(0.2).save(tmp_path / "m.npz")
    code, stderr = run_cli(monkeypatch, capsys, "render", str(npz), "-o", str(tmp_path / "m.mp4"))
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "libosmesa6" in lines[0]
    monkeypatch.setenv("MUJOCO_GL", "off")
    with pytest.raises(video.RenderBackendError, match="MUJOCO_GL=off"):
        video.select_backend()


def test_unreadable_inputs_and_bad_outputs_exit_2(monkeypatch, capsys, tmp_path):
    bad = tmp_path / "broken.rrd"
    bad.write_bytes(b"this is not a rerun recording")
    code, err = run_cli(monkeypatch, capsys, "render", str(bad), "-o", str(tmp_path / "b.mp4"))
    assert code == 2 and "broken.rrd" in err and "readable" in err
    code, err = run_cli(monkeypatch, capsys, "render", str(tmp_path / "missing.npz"))
    assert code == 2 and "not found" in err
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    code, err = run_cli(monkeypatch, capsys, "render", str(notes), "-o", str(tmp_path / "n.mp4"))
    assert code == 2 and ".npz" in err and ".rrd" in err
    npz = short_motion(0.2).save(tmp_path / "m.npz")
    code, err = run_cli(monkeypatch, capsys, "render", str(npz), "-o", str(tmp_path / "m.gif"))
    assert code == 2 and ".mp4" in err and ".png" in err
    code, err = run_cli(monkeypatch, capsys, "render", str(npz), "--width", "101")
    assert code == 2 and "--width" in err
    assert not list(tmp_path.glob("*.part.*"))


@pytest.mark.slow
def test_dialogue_is_run_by_the_runner_the_caller_passes(say_recording, tmp_path):
    dialogue = tmp_path / "show.yaml"
    dialogue.write_text("- robot: Hello there.\n")
    calls = []

    def run(dialogue_path: Path, rrd_path: Path) -> None:
        calls.append((dialogue_path, rrd_path))
        shutil.copyfile(say_recording, rrd_path)  # what the agent would have recorded

    out = tmp_path / "show.png"
    opts = RenderOptions(width=64, height=48, frames=2, columns=2)
    result = render_file(dialogue, out, opts, run_dialogue=run)
    assert calls == [(dialogue, tmp_path / "show.rrd")]  # the recording lands beside the output
    assert result.kind == "sheet" and result.ghost and out.is_file()
    assert Image.open(out).size == (result.width, result.height)
    # Without a runner a dialogue cannot be rendered; a missing file is reported before running.
    with pytest.raises(DialogueUnavailable, match="g1talk run"):
        render_dialogue(dialogue, tmp_path / "show.mp4")
    with pytest.raises(RenderError, match="not found"):
        render_dialogue(tmp_path / "nope.yaml", tmp_path / "show.mp4", run_dialogue=run)
    assert len(calls) == 1


@pytest.mark.slow
def test_simplified_meshes_keep_their_shape():
    model = video.render_model().model
    base = __import__("control.robot", fromlist=["load_model"]).load_model()
    q = short_motion().qpos()[20]
    d, db = mujoco.MjData(model), mujoco.MjData(base)
    d.qpos[:36] = q
    db.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_kinematics(base, db)
    visual = [g for g in range(base.ngeom) if base.geom_group[g] == video.ROBOT_GROUP]
    rm = video.render_model()
    assert len(visual) == len(rm.robot_geoms)
    assert rm.triangles < 0.4 * sum(base.mesh_facenum[base.geom_dataid[g]] for g in visual)

    def extent(m, data, g):
        i = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[i] : m.mesh_vertadr[i] + m.mesh_vertnum[i]]
        w = v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        return np.concatenate([w.min(axis=0), w.max(axis=0)])

    for a, b in zip(visual, rm.robot_geoms):  # each part's world bounding box within 2 mm
        assert np.abs(extent(base, db, a) - extent(model, d, b)).max() < 0.002
