"""The state estimator against the simulator's truth, the safety filter, the ONNX policy."""

import numpy as np
import pytest

from control.command import MotorTargets
from control.controllers import make_controller
from control.estimation import EstimatedRobot
from control.joints import home_pose
from control.motion import G1Motion
from control.motion.keyframes import BUNDLED_MOTION
from control.robot import joint_limits
from control.rollout import rollout
from control.safety import SafetyConfig, TargetFilter, ramp_targets
from control.sim import G1Sim


@pytest.mark.slow
def test_estimate_follows_the_true_base_through_a_gesture():
    sim = G1Sim()
    ctl = make_controller("baseline", sim)  # reads the estimate by default
    assert isinstance(ctl.observer, EstimatedRobot)
    motion = G1Motion.load(BUNDLED_MOTION)
    errors = []
    rollout(motion, sim, ctl,
            on_frame=lambda t, s, q: errors.append(
                (np.abs(ctl.observer.root_pos - s.root_pos).max(),
                 np.abs(ctl.observer.root_lin_vel - s.root_lin_vel).max())))  # fmt: skip
    pos, vel = np.array(errors).max(axis=0)
    assert pos < 0.02 and vel < 0.05
    assert ctl.observer.feet_loaded() == (True, True)


@pytest.mark.slow
def test_privileged_and_estimated_track_alike():
    motion = G1Motion.load(BUNDLED_MOTION)
    rmse = {}
    for state in ("privileged", "estimated"):
        sim = G1Sim()
        r = rollout(motion, sim, make_controller("baseline", sim, state=state))
        assert not r.fell
        rmse[state] = float(r.joint_rmse.mean())
    assert rmse["estimated"] == pytest.approx(rmse["privileged"], rel=0.1)


def test_target_filter_clamps_and_limits_speed():
    f = TargetFilter(SafetyConfig(limit_margin=0.02, max_target_speed=10.0), dt=0.02)
    lim = joint_limits()
    z = np.zeros(29)
    out = f(MotorTargets(lim[:, 1] + 1.0, z, z))
    assert np.allclose(out.q, lim[:, 1] - 0.02)
    f.reset(home_pose())
    out = f(MotorTargets(home_pose() + 1.0, z, z))
    assert np.allclose(out.q - np.clip(home_pose(), f.lo, f.hi), 0.2)  # 10 rad/s x 20 ms


def test_ramp_goes_smoothly_from_start_to_goal():
    a, b = np.zeros(29), np.ones(29)
    assert np.allclose(ramp_targets(a, b, 0.0, 2.0), a)
    assert np.allclose(ramp_targets(a, b, 1.0, 2.0), 0.5)
    assert np.allclose(ramp_targets(a, b, 3.0, 2.0), b)


@pytest.mark.slow
def test_onnx_policy_equals_torch(tmp_path):
    from control.tracker.export import export_policy
    from control.tracker.policy import (
        DEFAULT_CHECKPOINT,
        OBS_DIM,
        NumpyActor,
        OnnxActor,
        load_checkpoint,
    )

    model, _ = load_checkpoint(DEFAULT_CHECKPOINT)
    obs = np.random.default_rng(0).normal(size=(32, OBS_DIM)).astype(np.float32)
    result = export_policy(model, tmp_path / "tracker.onnx", obs)
    assert result["max_abs_diff"] < 1e-5
    actor, reference = OnnxActor(tmp_path / "tracker.onnx"), NumpyActor(model)
    assert np.abs(actor(obs[0]) - reference(obs[0].astype(np.float64))).max() < 1e-5
