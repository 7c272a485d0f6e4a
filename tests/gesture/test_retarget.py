"""Retargeting BVH motion onto the G1, on skeletons and motions the tests write themselves."""

from __future__ import annotations

import json
import math
import sys

import mujoco
import numpy as np
import pytest
from bvh_fixtures import (
    arm_rotations,
    gesture_clip,
    lafan_spec,
    renamed,
    rot_y,
    seg_spec,
    standing_root,
    write_motion,
)

from control.joints import G1_JOINTS, HOME_PELVIS_HEIGHT, JOINT_INDEX, home_pose
from control.motion import G1Motion
from control.motion.csv_io import save_csv
from gesture.mocap import (
    RetargetConfig,
    RetargetError,
    detect_preset,
    retarget_bvh,
)

SPECS = {"seg": seg_spec, "lafan": lafan_spec}
FRAMES = 24


def _q(result, joint: str) -> float:
    return float(result.motion.joint_pos[-1, JOINT_INDEX[joint]])


def _still(tmp_path, spec, rotations, name="clip.bvh", root=None):
    return write_motion(tmp_path / name, spec, standing_root(FRAMES) if root is None else root,
                        rotations)  # fmt: skip


# ----------------------------------------------------------------------------- expected angles


def _expected_shoulder(side: str, upper_arm_rotation: np.ndarray) -> np.ndarray:
    """G1 shoulder (pitch, roll, yaw) that turns its upper arm as the human's turned from the
    T-pose: solved on the G1 model itself, since its shoulder axes are not orthogonal."""
    from scipy.optimize import least_squares

    from control.robot import RobotConfig, load_model

    model = load_model(RobotConfig())
    data = mujoco.MjData(model)
    names = [f"{side}_shoulder_{a}" for a in ("pitch", "roll", "yaw")]
    adr = [model.jnt_qposadr[model.joint(f"{n}_joint").id] for n in names]
    body = model.body(f"{side}_shoulder_yaw_link").id
    torso = model.body("torso_link").id

    def upper_arm(q3: np.ndarray, tpose: bool = False) -> np.ndarray:
        data.qpos[:] = 0
        data.qpos[3] = 1
        if tpose:
            data.qpos[adr[1]] = math.pi / 2 if side == "left" else -math.pi / 2
        else:
            data.qpos[adr] = q3
        mujoco.mj_kinematics(model, data)
        return data.xmat[torso].reshape(3, 3).T @ data.xmat[body].reshape(3, 3)

    target = upper_arm_rotation @ upper_arm(None, tpose=True)
    sol = least_squares(lambda q3: (upper_arm(q3) - target).ravel(), np.zeros(3))
    return sol.x


# ----------------------------------------------------------------------------- presets


def test_presets_auto_detect():
    from bvh_fixtures import build

    cases = {
        "seg": seg_spec(),
        "lafan1": lafan_spec(),
        "mixamo": renamed(
            lafan_spec(),
            {"LeftToe": "LeftToeBase", "RightToe": "RightToeBase"},
            prefix="mixamorig:",
        ),
        "cmu": renamed(
            lafan_spec(),
            {
                "Spine": "LowerBack",
                "Spine1": "Spine",
                "Spine2": "Spine1",
                "LeftToe": "LeftToeBase",
                "RightToe": "RightToeBase",
            },
        ),
    }
    for want, spec in cases.items():
        preset, roles = detect_preset(build(spec).skeleton)
        assert preset.name == want
        assert {"hips", "chest", "l_hand", "r_foot"} <= set(roles)
    odd = renamed(seg_spec(), {"Hips": "root", "LeftWrist": "l_palm"})
    with pytest.raises(RetargetError, match="--preset"):
        detect_preset(build(odd).skeleton)


def test_user_toml_preset(tmp_path):
    mapping = {"Hips": "pelvis_j", "Chest2": "upper_spine", "LeftShoulder": "arm_l",
               "LeftElbow": "forearm_l", "LeftWrist": "hand_l", "RightShoulder": "arm_r",
               "RightElbow": "forearm_r", "RightWrist": "hand_r", "LeftHip": "thigh_l",
               "LeftKnee": "shin_l", "LeftAnkle": "foot_l", "RightHip": "thigh_r",
               "RightKnee": "shin_r", "RightAnkle": "foot_r"}  # fmt: skip
    spec = renamed(seg_spec(), mapping)
    path = _still(tmp_path, spec, arm_rotations(spec, "l", elbow_deg=60.0, frames=FRAMES))
    toml = tmp_path / "rig.toml"
    roles = {"hips": "pelvis_j", "chest": "upper_spine", "l_upper_arm": "arm_l",
             "l_forearm": "forearm_l", "l_hand": "hand_l", "r_upper_arm": "arm_r",
             "r_forearm": "forearm_r", "r_hand": "hand_r", "l_thigh": "thigh_l",
             "l_shank": "shin_l", "l_foot": "foot_l", "r_thigh": "thigh_r", "r_shank": "shin_r",
             "r_foot": "foot_r", "neck": "Neck", "l_toe": ["toe_l", "LeftToe"],
             "r_toe": "RightToe"}  # fmt: skip
    toml.write_text('name = "my_rig"\nup = "y"\nunits = "cm"\n[joints]\n'
                    + "".join(f"{k} = {json.dumps(v)}\n" for k, v in roles.items()))  # fmt: skip
    result = retarget_bvh(path, RetargetConfig(preset=str(toml), output_fps=None))
    assert result.preset == "my_rig"
    assert abs(_q(result, "left_elbow") - (math.pi / 2 - math.radians(60))) < 0.05
    bad = tmp_path / "bad.toml"
    bad.write_text('[joints]\nhips = "pelvis_j"\nwrist = "x"\n')
    with pytest.raises(RetargetError, match="unknown role"):
        retarget_bvh(path, RetargetConfig(preset=str(bad)))
    with pytest.raises(RetargetError, match="unknown preset"):
        retarget_bvh(path, RetargetConfig(preset="no-such-rig"))


# ----------------------------------------------------------------------------- known motions


@pytest.mark.parametrize("skeleton", ["seg", "lafan"])
@pytest.mark.parametrize("upper_body", [False, True])
def test_elbow_bend_gives_g1_elbow(tmp_path, skeleton, upper_body):
    spec = SPECS[skeleton]()
    rot = arm_rotations(spec, "l", elbow_deg=60.0, frames=FRAMES)
    rot.update(arm_rotations(spec, "r", elbow_deg=100.0, frames=FRAMES))
    result = retarget_bvh(_still(tmp_path, spec, rot), RetargetConfig(upper_body=upper_body))
    assert result.preset == ("seg" if skeleton == "seg" else "lafan1")
    # G1 elbow 0 is a right angle and pi/2 a straight arm
    assert abs(_q(result, "left_elbow") - (math.pi / 2 - math.radians(60))) < 0.05
    assert abs(_q(result, "right_elbow") - (math.pi / 2 - math.radians(100))) < 0.05
    assert result.metrics.limit_violations == 0


@pytest.mark.parametrize("skeleton", ["seg", "lafan"])
def test_arm_raise_gives_shoulder_pitch(tmp_path, skeleton):
    spec = SPECS[skeleton]()
    rot = arm_rotations(spec, "r", flexion_deg=60.0, frames=FRAMES)  # straight, to the front
    rot.update(arm_rotations(spec, "l", abduction_deg=45.0, elbow_deg=30.0, frames=FRAMES))
    result = retarget_bvh(_still(tmp_path, spec, rot), RetargetConfig())
    raised = rot_y(-60.0) @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # from the T-pose
    want = _expected_shoulder("right", raised)
    assert want[0] == pytest.approx(-math.radians(60), abs=0.05)
    assert abs(_q(result, "right_shoulder_pitch") - want[0]) < 0.05
    assert abs(_q(result, "right_shoulder_roll") - want[1]) < 0.05
    assert abs(_q(result, "right_elbow") - math.pi / 2) < 0.05
    # left arm out sideways by 45 degrees: shoulder roll 45 degrees less than the T-pose's 90
    assert abs(_q(result, "left_shoulder_roll") - math.radians(45)) < 0.05


def test_heading_units_and_height_do_not_change_the_motion(tmp_path):
    from bvh_fixtures import SkeletonSpec

    seg = seg_spec()
    rot = arm_rotations(seg, "l", flexion_deg=40.0, elbow_deg=50.0, frames=FRAMES)
    a = retarget_bvh(_still(tmp_path, seg, rot, "cm.bvh"), RetargetConfig())
    metres = SkeletonSpec(**{**seg.__dict__, "units": 1.0})
    b = retarget_bvh(_still(tmp_path, metres, rot, "m.bvh"), RetargetConfig())
    c = retarget_bvh(_still(tmp_path, seg, rot, "h.bvh"), RetargetConfig(height=1.85))
    np.testing.assert_allclose(a.motion.joint_pos, b.motion.joint_pos, atol=1e-6)
    np.testing.assert_allclose(a.motion.joint_pos, c.motion.joint_pos, atol=1e-6)
    assert a.human_height_m == pytest.approx(1.68, abs=0.01)  # toe joint to head top
    assert c.human_height_m == pytest.approx(1.85)
    # LAFAN1-style file facing another way: the robot still starts at the origin facing +x
    lafan = retarget_bvh(_still(tmp_path, lafan_spec(), {}, "l.bvh"), RetargetConfig())
    q = lafan.motion.root_quat[0]
    yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    assert abs(yaw) < 0.02
    np.testing.assert_allclose(lafan.motion.root_pos[0, :2], 0.0, atol=0.03)


def test_upper_body_mode_keeps_legs_and_pelvis(tmp_path):
    spec = seg_spec()
    n = FRAMES
    root = standing_root(n) + np.linspace([0, 0, 0], [0.2, 0.1, -0.1], n)  # walks and squats
    rot = arm_rotations(spec, "l", flexion_deg=np.linspace(0, 80, n), elbow_deg=40.0, frames=n)
    result = retarget_bvh(_still(tmp_path, spec, rot, root=root), RetargetConfig(upper_body=True))
    m = result.motion
    np.testing.assert_allclose(m.joint_pos[:, :12], np.tile(home_pose()[:12], (m.num_frames, 1)))
    np.testing.assert_allclose(m.root_pos, np.tile([0, 0, HOME_PELVIS_HEIGHT], (m.num_frames, 1)),
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(m.root_quat, np.tile([1.0, 0, 0, 0], (m.num_frames, 1)), atol=1e-9)
    assert m.joint_pos[-1, JOINT_INDEX["left_shoulder_pitch"]] < -1.0


def test_ground_correction_from_the_feet(tmp_path):
    spec = seg_spec()
    high = standing_root(FRAMES) + np.array([0.0, 0.0, 0.35])  # a performer floating 35 cm up
    result = retarget_bvh(_still(tmp_path, spec, {}, root=high), RetargetConfig())
    assert result.metrics.penetration_mm <= 1.0
    # standing straight: pelvis at the G1's straight-leg height (0.793 m with soles on z=0)
    assert result.motion.root_pos[:, 2] == pytest.approx(0.793, abs=0.01)


@pytest.mark.slow  # seconds: the full suite runs it
def test_gesture_clip_quality(tmp_path):
    spec = seg_spec()
    root, rot = gesture_clip(spec, seconds=2.0, fps=60.0, seed=3)
    path = write_motion(tmp_path / "gesture.bvh", spec, root, rot)
    result = retarget_bvh(path, RetargetConfig())
    m = result.metrics
    assert result.motion.fps == 50.0 and result.source_fps == pytest.approx(60.0)
    assert result.motion.num_frames == 101
    assert m.limit_violations == 0 and not result.motion.validate()
    assert m.penetration_mm <= 5.0 and m.self_collision_frames_pct <= 1.0
    assert m.keybody_err_mm <= 40.0 and m.foot_slide_mm <= 2.0
    assert np.isfinite(m.jitter)
    smooth = retarget_bvh(path, RetargetConfig(smooth=0.05, output_fps=None))
    assert smooth.metrics.jitter < m.jitter and smooth.motion.fps == pytest.approx(60.0)


def test_hands_together_avoid_self_collision(tmp_path):
    spec = seg_spec()
    n = 40
    inward = np.linspace(0.0, 75.0, n)  # forearms swing in until the hands meet
    rot = {}
    for side in ("l", "r"):
        rot.update(arm_rotations(spec, side, flexion_deg=15.0, elbow_deg=95.0, frames=n,
                                 internal_deg=inward))  # fmt: skip
    path = write_motion(tmp_path / "clasp.bvh", spec, standing_root(n), rot)
    result = retarget_bvh(path, RetargetConfig(upper_body=True))
    assert result.metrics.self_collision_frames_pct <= 1.0
    loose = retarget_bvh(path, RetargetConfig(upper_body=True, avoid_self_collision=False))
    assert loose.metrics.self_collision_frames_pct > 10.0  # the test motion does collide


def test_csv_export(tmp_path):
    spec = seg_spec()
    result = retarget_bvh(
        _still(tmp_path, spec, arm_rotations(spec, "l", elbow_deg=30.0, frames=FRAMES)),
        RetargetConfig(),
    )
    path = save_csv(result.motion, tmp_path / "out.csv")
    rows = np.loadtxt(path, delimiter=",")
    m = result.motion
    assert rows.shape == (m.num_frames, 36)
    np.testing.assert_allclose(rows[:, :3], m.root_pos, atol=1e-6)
    np.testing.assert_allclose(rows[:, 3:7], m.root_quat[:, [1, 2, 3, 0]], atol=1e-6)
    np.testing.assert_allclose(rows[:, 7:], m.joint_pos, atol=1e-6)


# ----------------------------------------------------------------------------- CLI


def _cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    from agent.cli.main import main

    monkeypatch.setattr(sys, "argv", ["g1talk", *args])
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = exc.code or 0
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_cli_file_folder_and_bench(tmp_path, monkeypatch, capsys):
    spec = seg_spec()
    clips = tmp_path / "clips"
    (clips / "sub").mkdir(parents=True)
    _still(clips, spec, arm_rotations(spec, "l", elbow_deg=45.0, frames=FRAMES), "a.bvh")
    _still(clips / "sub", lafan_spec(), {}, "b.bvh")

    code, _, err = _cli(monkeypatch, capsys, "retarget", str(clips / "a.bvh"), "-o",
                        str(tmp_path / "one.npz"), "--upper-body")  # fmt: skip
    assert code == 0, err
    motion = G1Motion.load(tmp_path / "one.npz")
    assert motion.fps == 50.0 and motion.joint_pos.shape[1] == len(G1_JOINTS)

    code, _, err = _cli(monkeypatch, capsys, "retarget", str(clips), "-o", str(tmp_path / "out"),
                        "--csv", "--workers", "2")  # fmt: skip
    assert code == 0, err
    assert (tmp_path / "out" / "a.npz").is_file() and (tmp_path / "out" / "sub" / "b.npz").is_file()
    assert (tmp_path / "out" / "sub" / "b.csv").is_file()

    code, out, err = _cli(monkeypatch, capsys, "bench", "retarget", str(clips), "--json")
    assert code == 0, err
    metrics = json.loads(out.strip().splitlines()[-1])
    for key in (
        "clips",
        "frames",
        "fps",
        "foot_slide_mm",
        "penetration_mm",
        "self_collision_frames_pct",
        "limit_violations",
        "keybody_err_mm",
        "jitter",
    ):
        assert key in metrics  # fmt: skip
    assert metrics["clips"] == 2 and metrics["frames"] == 2 * FRAMES and metrics["fps"] > 0

    (clips / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    code, _, err = _cli(monkeypatch, capsys, "retarget", str(clips), "-o", str(tmp_path / "o2"))
    assert code == 2 and "broken.bvh" in err
    code, _, err = _cli(monkeypatch, capsys, "retarget", str(clips / "a.bvh"), "-o",
                        str(tmp_path / "x.npz"), "--height", "7")  # fmt: skip
    assert code == 2 and err.startswith("error: ") and "--height" in err
