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


@pytest.mark.slow
def test_one_filter_for_many_robots_equals_one_filter_each():
    from control.estimation import BaseEstimator, RobotMeasurement

    sim = G1Sim()
    ctl = make_controller("baseline", sim, state="privileged")
    motion = G1Motion.load(BUNDLED_MOTION)
    reports = []
    rollout(motion, sim, ctl, on_frame=lambda t, s, q: reports.append(s.measurement()))
    a, b = reports[:40], reports[60:100]  # two robots, different moments
    both = BaseEstimator(sim.model, count=2)
    single = [BaseEstimator(sim.model), BaseEstimator(sim.model)]

    def stack(pair):
        return RobotMeasurement(*(np.stack([getattr(m, f) for m in pair]) for f in
                                  ("quat", "gyro", "accel", "joint_pos", "joint_vel")))  # fmt: skip

    both.reset(stack((a[0], b[0])), xy=[[0.0, 0.0], [1.0, 2.0]])
    single[0].reset(a[0])
    single[1].reset(b[0], xy=(1.0, 2.0))
    for ma, mb in zip(a[1:], b[1:]):
        both.update(stack((ma, mb)), 0.02)
        single[0].update(ma, 0.02)
        single[1].update(mb, 0.02)
    assert np.allclose(both.x, np.concatenate([single[0].x, single[1].x]), atol=1e-12)
    assert np.array_equal(both.in_stance, np.concatenate([s.in_stance for s in single]))


def test_batched_filter_latches_per_robot_and_resets_only_the_rows_asked():
    from control.estimation import BaseEstimator, RobotMeasurement
    from control.joints import JOINT_INDEX

    sim = G1Sim()
    standing = sim.measurement()
    lifted_q = standing.joint_pos.copy()
    lifted_q[JOINT_INDEX["left_hip_pitch"]] -= 0.6  # the left foot swings forward and up
    lifted_q[JOINT_INDEX["left_knee"]] += 1.0

    def rows(*qs):
        n = len(qs)
        return RobotMeasurement(np.tile(standing.quat, (n, 1)), np.zeros((n, 3)),
                                np.tile([0.0, 0.0, 9.81], (n, 1)), np.stack(qs),
                                np.zeros((n, 29)))  # fmt: skip

    est = BaseEstimator(sim.model, count=2)
    est.reset(rows(standing.joint_pos, standing.joint_pos))
    est.update(rows(standing.joint_pos, lifted_q), 0.02)
    assert est.in_stance[0].all() and est.in_stance[1].tolist() == [False, True]
    before = est.x[0].copy(), est.latched[0].copy()
    est.reset(rows(standing.joint_pos, standing.joint_pos), xy=(1.0, 2.0), rows=[1])
    assert np.array_equal(est.x[0], before[0]) and np.array_equal(est.latched[0], before[1])
    assert np.allclose(est.x[1, :2], [1.0, 2.0]) and est.in_stance[1].all()
