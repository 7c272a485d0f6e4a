import mujoco
import numpy as np
import pytest

from control.joints import G1_JOINTS, GainSet, gains, home_pose
from control.robot import (
    PHYSICS_DT,
    RobotConfig,
    RobotIndex,
    RobotModelError,
    load_model,
    self_collision_pairs,
)


@pytest.mark.parametrize("gain_set", list(GainSet))
def test_actuators_follow_joint_order_with_published_gains(gain_set):
    model = load_model(RobotConfig(gain_set=gain_set))
    g = gains(gain_set)
    assert model.nu == 29
    assert model.opt.timestep == PHYSICS_DT
    for i, name in enumerate(G1_JOINTS):
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) == name
        joint = model.actuator_trnid[i, 0]
        assert mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) == f"{name}_joint"
        assert model.actuator_gainprm[i, 0] == pytest.approx(g.kp[i])
        assert model.actuator_biasprm[i, 1] == pytest.approx(-g.kp[i])
        assert model.actuator_biasprm[i, 2] == pytest.approx(-g.kd[i])
        assert model.actuator_forcerange[i, 1] == pytest.approx(g.effort_limit[i])
        assert model.dof_armature[model.jnt_dofadr[joint]] == pytest.approx(g.armature[i])


def test_any2track_values_from_facts():
    g = gains(GainSet.ANY2TRACK)
    i = G1_JOINTS.index
    assert g.kp[i("left_knee")] == 200 and g.kd[i("left_knee")] == 4
    assert g.kp[i("waist_pitch")] == 300 and g.effort_limit[i("waist_roll")] == 50
    assert g.kp[i("right_shoulder_roll")] == 60 and g.effort_limit[i("right_wrist_yaw")] == 5
    b = gains(GainSet.BEYONDMIMIC)
    assert b.kp[i("left_hip_roll")] == pytest.approx(99.10)
    assert b.armature[i("left_wrist_pitch")] == pytest.approx(0.00425)


def test_self_collision_between_arms_and_torso_is_modelled():
    pairs = self_collision_pairs(load_model())
    assert ("left_wrist_yaw_link", "torso_link") in pairs
    assert ("left_wrist_yaw_link", "right_wrist_yaw_link") in pairs
    # The home pose touches nothing.
    model = load_model()
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    data.qpos[2] = 0.8
    data.qpos[3] = 1.0
    data.qpos[idx.qpos_adr] = home_pose()
    mujoco.mj_forward(model, data)
    robot_robot = [c for c in data.contact[: data.ncon]
                   if model.geom_bodyid[c.geom1] and model.geom_bodyid[c.geom2]]
    assert robot_robot == []


def test_hands_clasped_register_a_self_collision():
    model = load_model()
    data = mujoco.MjData(model)
    idx = RobotIndex.of(model)
    q = home_pose()
    for side, sign in (("left", 1), ("right", -1)):
        q[G1_JOINTS.index(f"{side}_shoulder_pitch")] = -0.6
        q[G1_JOINTS.index(f"{side}_shoulder_roll")] = -0.25 * sign
        q[G1_JOINTS.index(f"{side}_shoulder_yaw")] = -0.9 * sign
        q[G1_JOINTS.index(f"{side}_elbow")] = 0.9
    data.qpos[2], data.qpos[3] = 0.8, 1.0
    data.qpos[idx.qpos_adr] = q
    mujoco.mj_forward(model, data)
    from control.robot import robot_contacts

    assert robot_contacts(model, data), "crossing the forearms must be detected as a collision"


def test_missing_robot_xml_is_a_clear_error(tmp_path):
    with pytest.raises(RobotModelError, match="not found"):
        load_model(RobotConfig(robot_xml=tmp_path / "nope.xml"))
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body><geom size='0.1'/></body></worldbody></mujoco>")
    with pytest.raises(RobotModelError, match="not a 29-DoF G1"):
        load_model(RobotConfig(robot_xml=bad))


def test_joint_limits_are_in_g1_order():
    idx = RobotIndex.of(load_model())
    assert idx.joint_limits.shape == (29, 2)
    knee = G1_JOINTS.index("left_knee")
    assert idx.joint_limits[knee, 0] == pytest.approx(-0.087267, abs=1e-5)
    assert np.all(idx.joint_limits[:, 0] < idx.joint_limits[:, 1])
