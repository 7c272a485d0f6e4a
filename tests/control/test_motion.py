import numpy as np
import pytest

from control.joints import G1_JOINTS
from control.motion import G1Motion, MotionError
from control.motion.keyframes import Keyframe, animate, demo_wave


def test_save_load_roundtrip_keeps_everything(tmp_path):
    m = demo_wave()
    path = m.save(tmp_path / "m.npz")
    back = G1Motion.load(path)
    assert back.allclose(m)
    data = np.load(path)
    assert tuple(data["joint_names"]) == G1_JOINTS
    for key in ("root_lin_vel", "root_ang_vel", "joint_vel"):
        assert data[key].shape[0] == m.num_frames


def test_resample_to_50_fps_keeps_duration_and_values():
    t = np.arange(121) / 60.0
    q = np.zeros((121, 29))
    q[:, 18] = np.sin(t)
    m = G1Motion(60.0, np.zeros((121, 3)), np.tile([1.0, 0, 0, 0], (121, 1)), q)
    r = m.resample(50.0)
    assert r.fps == 50.0
    assert r.duration == pytest.approx(2.0)
    assert np.allclose(r.joint_pos[:, 18], np.sin(r.times), atol=2e-4)


def test_velocities_are_derived():
    m = animate([Keyframe(0.0), Keyframe(1.0, {"left_elbow": 0.3})])
    assert m.joint_vel.shape == (51, 29)
    assert abs(m.joint_vel[0, 18]) < 0.01  # minimum jerk starts at rest (one-sided difference)
    assert m.joint_vel[25, 18] == pytest.approx(1.875 * (0.3 - 1.28), rel=0.02)


def test_root_angular_velocity_of_a_turn():
    n = 51
    yaw = np.linspace(0, 1.0, n)  # 1 rad/s for 1 s
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    m = G1Motion(50.0, np.zeros((n, 3)), quat, np.zeros((n, 29)))
    assert np.allclose(m.root_ang_vel[:, 2], 1.0, atol=1e-6)


def test_validation_reports_limit_violations():
    m = demo_wave()
    assert m.validate() == []
    m.joint_pos[10, G1_JOINTS.index("left_knee")] = 3.5
    problems = m.validate()
    assert len(problems) == 1 and "left_knee" in problems[0] and "frame 10" in problems[0]


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.pop("joint_pos"), "lacks the key"),
        (lambda d: d.update(joint_pos=np.zeros((5, 12))), r"\(T, 29\)"),
        (lambda d: d.update(root_pos=np.full((d["joint_pos"].shape[0], 3), np.nan)),
         "non-finite"),
        (lambda d: d.update(fps=np.float64(-1)), "fps must be positive"),
    ],
)
def test_malformed_files_raise_motion_error(tmp_path, mutate, message):
    m = demo_wave()
    d = {"fps": m.fps, "root_pos": m.root_pos, "root_quat": m.root_quat,
         "joint_pos": m.joint_pos}
    mutate(d)
    path = tmp_path / "bad.npz"
    np.savez(path, **d)
    with pytest.raises(MotionError, match=message):
        G1Motion.load(path)


def test_not_an_npz(tmp_path):
    path = tmp_path / "x.npz"
    path.write_text("hello")
    with pytest.raises(MotionError, match="not a readable"):
        G1Motion.load(path)


def test_mirror_swaps_sides_and_reflects_the_root():
    from control.joints import JOINT_INDEX as J
    from control.tracker.clips import random_gesture

    m = random_gesture(3, seconds=2.0)
    m.root_pos[:, 1] += 0.3
    mm = m.mirrored()
    assert np.allclose(mm.joint_pos[:, J["right_shoulder_pitch"]],
                       m.joint_pos[:, J["left_shoulder_pitch"]])
    assert np.allclose(mm.joint_pos[:, J["right_shoulder_roll"]],
                       -m.joint_pos[:, J["left_shoulder_roll"]])
    assert np.allclose(mm.joint_pos[:, J["waist_yaw"]], -m.joint_pos[:, J["waist_yaw"]])
    assert np.allclose(mm.root_pos[:, 1], -m.root_pos[:, 1])
    assert mm.mirrored().allclose(m)
    # The G1's limits are mirror images: a mirrored motion within them stays within them.
    from control.joints import MIRROR_INDEX, MIRROR_SIGN
    from control.robot import joint_limits

    lim = joint_limits()
    for i, (j, sign) in enumerate(zip(MIRROR_INDEX, MIRROR_SIGN)):
        expected = lim[j] if sign > 0 else -lim[j][::-1]
        assert np.allclose(lim[i], expected, atol=1e-4), G1_JOINTS[i]
    # A yaw to the left becomes the same yaw to the right.
    turn = G1Motion(50, np.zeros((1, 3)), [[np.cos(0.2), 0, 0, np.sin(0.2)]], np.zeros((1, 29)))
    assert np.allclose(turn.mirrored().root_quat, [[np.cos(0.2), 0, 0, -np.sin(0.2)]])
