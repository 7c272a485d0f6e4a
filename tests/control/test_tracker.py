import re

import numpy as np
import pytest
import torch

from control.baseline import BaselineController
from control.joints import G1_JOINTS, JOINT_INDEX
from control.reference import ReferenceStream
from control.sim import G1Sim
from control.tracker.clips import Clip, random_gesture
from control.tracker.envs import Randomization, RewardConfig, TrackingEnvs
from control.tracker.policy import (
    OBS_DIM,
    ActorCritic,
    PolicyConfig,
    TrackerController,
    TrackerError,
    action_scale,
    load_checkpoint,
    save_checkpoint,
)
from control.tracker.trainer import TrainConfig, Trainer


@pytest.fixture(scope="module")
def clips():
    return [Clip(f"random/{s}", random_gesture(s, seconds=3.0), "random") for s in range(2)]


def test_observation_and_action_follow_joint_order():
    sim = G1Sim()
    ctl = TrackerController(sim, model=ActorCritic())
    ref = ReferenceStream.of(random_gesture(3, seconds=2.0), 1.0 / sim.control_dt)
    frame = ref.frame(10)
    obs = ctl._inputs(frame)
    from control.tracker.policy import observe

    o = observe(obs)
    assert o.shape == (1, OBS_DIM)
    # The q - q_ref block sits at a documented offset, in G1_JOINTS order.
    start = 12 + 29 * 4
    elbow = JOINT_INDEX["right_elbow"]
    assert o[0, start + elbow] == pytest.approx(sim.joint_pos[elbow] - frame.joint_pos[elbow],
                                                abs=1e-5)
    assert ctl.action(frame).shape == (len(G1_JOINTS),)
    alpha = action_scale()
    assert alpha.shape == (29,) and np.all(alpha > 0) and np.all(alpha <= 0.3)
    assert alpha[JOINT_INDEX["left_wrist_roll"]] == pytest.approx(0.1)  # the arm cap
    assert alpha[JOINT_INDEX["left_ankle_roll"]] == pytest.approx(0.3)


def _mirrored_inputs(x):
    """The same robot and reference reflected in the x-z plane (what G1Motion.mirrored does)."""
    from control.joints import mirror_joints as joints
    from control.tracker.policy import ObsInputs

    vec, quat, pseudo = np.array([1, -1, 1.0]), np.array([1, -1, 1, -1.0]), np.array([-1, 1, -1.0])
    qpos = np.concatenate([x.qpos[:, :3] * vec, x.qpos[:, 3:7] * quat, joints(x.qpos[:, 7:])], 1)
    qvel = np.concatenate([x.qvel[:, :3] * vec, x.qvel[:, 3:6] * pseudo, joints(x.qvel[:, 6:])], 1)
    return ObsInputs(qpos, qvel, joints(x.joint_pos), joints(x.joint_vel), x.torso_pos * vec,
                     x.torso_quat * quat, joints(x.ref_joint_pos), joints(x.ref_joint_vel),
                     joints(x.ref_future), x.ref_torso_pos * vec, x.ref_torso_quat * quat,
                     joints(x.last_action))  # fmt: skip


def test_mirror_observation_is_the_observation_of_the_mirrored_robot():
    from control.tracker.policy import ObsInputs, mirror_action, mirror_observation, observe

    rng = np.random.default_rng(0)
    b = 5

    def unit(n: int) -> np.ndarray:  # random unit quaternions
        q = rng.normal(size=(n, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    qpos = np.concatenate([rng.normal(size=(b, 3)), unit(b), rng.normal(size=(b, 29))], 1)
    x = ObsInputs(qpos, rng.normal(size=(b, 35)), qpos[:, 7:], rng.normal(size=(b, 29)),
                  rng.normal(size=(b, 3)), unit(b), rng.normal(size=(b, 29)),
                  rng.normal(size=(b, 29)), rng.normal(size=(b, 2, 29)), rng.normal(size=(b, 3)),
                  unit(b), rng.normal(size=(b, 29)))  # fmt: skip
    o = observe(x)
    np.testing.assert_allclose(observe(_mirrored_inputs(x)), mirror_observation(o), atol=1e-5)
    np.testing.assert_array_equal(mirror_observation(mirror_observation(o)), o)
    a = torch.randn(3, 29)
    assert torch.equal(mirror_action(mirror_action(a)), a)
    left, right = JOINT_INDEX["left_hip_roll"], JOINT_INDEX["right_hip_roll"]
    assert mirror_action(a)[0, left] == -a[0, right]  # a roll joint swaps sides and flips


def test_checkpoints_without_an_arm_cap_load_with_the_legacy_one(tmp_path):
    from dataclasses import asdict

    from control.checkpoint_io import save_tensors
    from control.tracker.policy import (
        LEGACY_ARM_ALPHA_MAX,
        PolicyConfig,
        load_checkpoint,
        save_checkpoint,
    )

    path = save_checkpoint(ActorCritic(), tmp_path / "p.safetensors")
    assert load_checkpoint(path)[0].config.arm_alpha_max == pytest.approx(0.1)
    old = asdict(PolicyConfig())
    del old["arm_alpha_max"]
    save_tensors(ActorCritic().state_dict(), path, {"policy_config": old})
    assert load_checkpoint(path)[0].config.arm_alpha_max == LEGACY_ARM_ALPHA_MAX


def test_zero_policy_output_is_exactly_the_baseline():
    sim = G1Sim()
    policy = TrackerController(sim, model=ActorCritic())  # output layer starts at zero
    baseline = BaselineController(sim)
    ref = ReferenceStream.of(random_gesture(4, seconds=2.0), 1.0 / sim.control_dt)
    for k in (0, 20, 60):
        frame = ref.frame(k)
        assert np.array_equal(policy.targets(frame), baseline.targets(frame))
        sim.step(baseline.targets(frame))


def test_saved_policy_reloads_to_identical_actions(tmp_path):
    torch.manual_seed(0)
    model = ActorCritic()
    for p in model.actor.parameters():
        p.data.normal_(0, 0.1)
    model.normalizer.update(torch.randn(64, OBS_DIM))
    path = save_checkpoint(model, tmp_path / "t.safetensors", {"iteration": 3})
    back, meta = load_checkpoint(path)
    x = torch.randn(5, OBS_DIM)
    assert torch.equal(model.act_mean(x), back.act_mean(x))
    assert meta["iteration"] == 3


def test_missing_or_bad_checkpoint_is_a_user_error(tmp_path):
    with pytest.raises(TrackerError, match="not found"):
        load_checkpoint(tmp_path / "none.safetensors")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(TrackerError, match="not a tracker checkpoint"):
        load_checkpoint(bad)


@pytest.mark.slow
def test_environments_are_deterministic_per_seed(clips):
    def run(seed):
        envs = TrackingEnvs(clips, num_envs=4, seed=seed, nthread=1, model_pool=2)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(5):
            r, done, timeout, info, ended = envs.step(rng.normal(size=(4, 29)) * 0.1)
            envs.reset(ended)
            out.append(r)
        return np.array(out), envs.observe(noisy=True)

    (r1, o1), (r2, o2), (r3, _) = run(1), run(1), run(2)
    assert np.array_equal(r1, r2) and np.array_equal(o1, o2)
    assert not np.array_equal(r1, r3)


def test_batched_baseline_matches_the_single_controller(clips):
    envs = TrackingEnvs(clips, num_envs=3, seed=0, nthread=1, model_pool=1,
                        randomization=Randomization.none())
    frames = envs._ref(1)
    ctrl = envs.baseline_ctrl(frames)
    assert ctrl.shape == (3, 29) and np.all(np.isfinite(ctrl))
    # The same state through the single-robot path gives the same torques.
    from control.baseline import ReferenceFrame

    b = envs.bank
    f = frames[0]
    ref = ReferenceFrame(b.joint_pos[f], b.joint_vel[f], b.joint_acc[f],
                         b.root_pos[f] + envs.s.root_offset[0], b.root_quat[f])
    touch = envs._touch()[0] > 1.0
    tau = envs.id.torques(envs.qpos()[0], envs.qvel()[0], ref, (bool(touch[0]), bool(touch[1])))
    single = b.joint_pos[f] + (envs.kd / envs.kp) * b.joint_vel[f] + tau / envs.kp
    assert np.allclose(single, ctrl[0], atol=1e-9)


class ToyTracking:
    """A point on a line chasing a moving target: PPO must learn to follow it."""

    def __init__(self, n=64, seed=0):
        self.rng = np.random.default_rng(seed)
        self.n = n
        self.x = np.zeros(n)
        self.t = self.rng.uniform(0, 6, n)
        self.steps = np.zeros(n, int)
        self.reward_cfg = RewardConfig()
        self.clip_fail = np.zeros(1)

        class Bank:
            names = ["toy"]

        self.bank = Bank()

    def target(self):
        return np.sin(self.t)

    def observe(self, noisy=True, privileged=False):
        return np.stack([self.x - self.target(), np.cos(self.t)], 1).astype(np.float32)

    def step(self, a):
        self.x = self.x + 0.2 * np.tanh(a[:, 0])
        self.t = self.t + 0.1
        self.steps += 1
        err = self.x - self.target()
        reward = np.exp(-(err**2) / 0.05)
        done = np.abs(err) > 2.0
        timeout = (self.steps >= 40) & ~done
        ended = np.flatnonzero(done | timeout)
        return reward, done, timeout, {"episode_return": reward, "fell": done}, ended

    def reset(self, ended):
        self.x[ended] = 0.0
        self.t[ended] = self.rng.uniform(0, 6, len(ended))
        self.steps[ended] = 0


@pytest.mark.slow
def test_ppo_improves_return_on_a_toy_tracking_task(tmp_path):
    torch.manual_seed(0)
    cfg = TrainConfig(num_envs=64, steps_per_iter=40, total_samples=64 * 40 * 12, lr=3e-3,
                      policy=PolicyConfig(actor_hidden=(32, 32), critic_hidden=(32, 32),
                                          init_log_std=-0.5, obs_dim=2, action_dim=1))
    trainer = Trainer(cfg, tmp_path / "toy.safetensors", envs=ToyTracking(), log=lambda *_: None)
    trainer.train()
    rewards = [r["reward_mean"] for r in trainer.history]
    assert np.mean(rewards[-3:]) > np.mean(rewards[:2]) + 0.1


def test_motor_demand_tells_executable_from_too_fast():
    from control.motion import G1Motion
    from control.tracker.clips import motor_demand, split_executable

    calm = random_gesture(3, seconds=4.0)
    demand = motor_demand(calm)
    assert demand.executable and 0.0 < demand.torque < 1.0 and 0.0 < demand.speed < 1.0
    # The same keyframes played five times faster: 25x the accelerations, 5x the speeds.
    fast = G1Motion(calm.fps * 5, calm.root_pos, calm.root_quat, calm.joint_pos).resample(calm.fps)
    too_fast = motor_demand(fast)
    assert not too_fast.executable and too_fast.torque > 5 * demand.torque
    ok, rejected = split_executable([Clip("calm", calm, "random"), Clip("fast", fast, "random")])
    assert [c.name for c in ok] == ["calm"] and [c.name for c, _ in rejected] == ["fast"]


def _tiny_toy_config(iterations: int) -> TrainConfig:
    """16 toy envs, 8 steps an iteration, a one-layer policy."""
    return TrainConfig(num_envs=16, steps_per_iter=8, total_samples=16 * 8 * iterations,
                       policy=PolicyConfig(actor_hidden=(8,), critic_hidden=(8,), obs_dim=2,
                                           action_dim=1))  # fmt: skip


@pytest.mark.slow
def test_training_resumes_from_its_checkpoint_and_log(tmp_path):
    import json

    cfg = _tiny_toy_config(iterations=3)
    out = tmp_path / "toy.safetensors"
    first = Trainer(cfg, out, envs=ToyTracking(n=16), log=lambda *_: None)
    first.train()
    assert first.iteration == 3 and out.is_file()
    # Iterations logged after the last checkpoint (a run killed between saves) are redone.
    with first.log_path.open("a") as f:
        f.write(json.dumps({**first.history[-1], "iteration": 4}) + "\n")
    cfg.total_samples = 16 * 8 * 5
    second = Trainer(cfg, out, envs=ToyTracking(n=16), log=lambda *_: None)
    assert second.iteration == 3 and second.samples == 16 * 8 * 3
    second.train()
    logged = [json.loads(line)["iteration"] for line in second.log_path.read_text().splitlines()]
    assert logged == [1, 2, 3, 4, 5]


def test_kernel_schedule_narrows_geometrically_between_its_knots():
    from control.tracker.trainer import RewardSchedule

    k = RewardSchedule("leg_sigma", ((1_000, 0.04), (3_000, 0.01), (5_000, 0.01), (6_000, 0.0025)))
    assert k.value(0) == pytest.approx(0.04)
    assert k.value(2_000) == pytest.approx(0.02)  # the geometric mean halfway
    assert k.value(4_000) == pytest.approx(0.01)
    assert k.value(5_500) == pytest.approx(0.005)
    assert k.value(10_000) == pytest.approx(0.0025)


@pytest.mark.slow  # several seconds: the full suite runs it
def test_exploration_std_is_capped_by_its_schedule(tmp_path):
    cfg = _tiny_toy_config(iterations=1)
    cfg.policy.init_log_std = 0.0  # std 1
    cfg.action_std_cap = ((0, 0.5), (10**9, 0.5))
    trainer = Trainer(cfg, tmp_path / "toy.safetensors", envs=ToyTracking(n=16), log=lambda *_: None)
    trainer._curriculum()
    assert torch.exp(trainer.model.log_std).max().item() == pytest.approx(0.5)


@pytest.mark.slow
def test_ctrl_c_finishes_the_iteration_saves_and_resumes_there(tmp_path):
    import json
    import os
    import signal

    from control.tracker.policy import load_checkpoint

    cfg = _tiny_toy_config(iterations=6)
    out = tmp_path / "toy.safetensors"
    trainer = Trainer(cfg, out, envs=ToyTracking(n=16), log=lambda *_: None)

    def press_ctrl_c(rec):
        if rec["iteration"] == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        trainer.train(progress=press_ctrl_c)
    assert load_checkpoint(out)[1]["iteration"] == 2
    assert [json.loads(x)["iteration"] for x in trainer.log_path.read_text().splitlines()] == [1, 2]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_bench_summary_pools_rmse_and_offset_over_frames():
    from control.tracker.bench import _summarize

    def cond(err: float, frames: int, fell: bool = False) -> dict:
        e = np.full(29, err)
        return {"fell": fell, "sq": (frames * e**2).tolist(), "err": (frames * e).tolist(),
                "root_sq": [0.0, 0.0, 0.0], "frames": frames, "ms_per_step": 1.0}  # fmt: skip

    keys = [f"{c}/{k}" for c in ("nominal", "randomized", "push") for k in ("policy", "baseline")]
    # A clip held 0.03 rad off for 100 frames and one 0.01 rad for 300 frames: pooled over
    # frames the offset is 0.015 (a mean over clips would say 0.02).
    hand_in_hip = {"depth": 0.03, "bodies": ("left_hip_roll_link", "left_wrist_yaw_link"),
                   "time": 3.2}  # fmt: skip
    results = [{"index": 0, "policy_ms": 0.3, "self_contact": None,
                "conditions": {k: cond(0.03, 100) for k in keys}},
               {"index": 1, "policy_ms": 0.5, "self_contact": hand_in_hip,
                "conditions": {k: cond(0.01, 300, fell=True) for k in keys}}]  # fmt: skip
    m = _summarize(results, ["a", "b"])
    per_controller = {"rmse_mean", "rmse_per_joint", "offset_per_joint", "fall_rate",
                      "randomized_rmse_mean", "randomized_fall_rate", "push_survival"}
    assert set(m) == per_controller | {f"baseline_{k}" for k in per_controller} | {
        "clips", "root_pos_rmse", "policy_ms", "policy_fell_on", "self_contact_clips",
        "self_contact", "both_upright_clips", "both_upright_rmse_mean",
        "baseline_both_upright_rmse_mean", "randomized_both_upright_clips",
        "randomized_both_upright_rmse_mean", "baseline_randomized_both_upright_rmse_mean",
        "rmse_mean_with_baseline_where_both_upright",
        "randomized_rmse_mean_with_baseline_where_both_upright"}
    assert m["rmse_mean"] == pytest.approx(np.sqrt((100 * 0.03**2 + 300 * 0.01**2) / 400), abs=1e-5)
    assert m["offset_per_joint"]["left_knee"] == pytest.approx(0.015, abs=1e-6)
    assert m["baseline_offset_per_joint"]["right_elbow"] == pytest.approx(0.015, abs=1e-6)
    assert m["fall_rate"] == 0.5 and m["policy_fell_on"] == ["b"] and m["push_survival"] == 0.5
    assert m["policy_ms"] == pytest.approx(0.4)
    assert m["self_contact_clips"] == 1 and m["self_contact"] == {"b": hand_in_hip}
    # Clip b ends in a fall for both, so only clip a is compared like for like.
    assert m["both_upright_clips"] == 1 and m["randomized_both_upright_clips"] == 1
    assert m["both_upright_rmse_mean"] == pytest.approx(0.03, abs=1e-6)
    assert m["baseline_randomized_both_upright_rmse_mean"] == pytest.approx(0.03, abs=1e-6)
    # Policy and baseline err alike here, so putting one's errors in for the other's changes
    # nothing; see the next test for a case where it does.
    assert m["rmse_mean_with_baseline_where_both_upright"] == pytest.approx(m["rmse_mean"])


def test_the_bar_puts_the_baselines_errors_where_both_stay_up():
    from control.tracker.bench import _summarize

    def cond(err: float, frames: int, fell: bool = False) -> dict:
        e = np.full(29, err)
        return {"fell": fell, "sq": (frames * e**2).tolist(), "err": (frames * e).tolist(),
                "root_sq": [0.0, 0.0, 0.0], "frames": frames, "ms_per_step": 1.0}  # fmt: skip

    def clip(i: int, policy: dict, baseline: dict) -> dict:
        conds = {f"{c}/{k}": v for c in ("nominal", "randomized", "push")
                 for k, v in (("policy", policy), ("baseline", baseline))}  # fmt: skip
        return {"index": i, "policy_ms": 0.3, "self_contact": None, "conditions": conds}

    # Easy clip: policy 0.03, baseline 0.01. Hard clip: the baseline falls after 10 frames.
    results = [clip(0, cond(0.03, 100), cond(0.01, 100)),
               clip(1, cond(0.05, 100), cond(0.02, 10, fell=True))]  # fmt: skip
    m = _summarize(results, ["easy", "hard"])
    bar = np.sqrt((100 * 0.01**2 + 100 * 0.05**2) / 200)
    bar_key = "randomized_rmse_mean_with_baseline_where_both_upright"
    assert m[bar_key] == pytest.approx(bar, abs=1e-5)
    assert m["randomized_rmse_mean"] == pytest.approx(np.sqrt((0.03**2 + 0.05**2) / 2), abs=1e-5)


def test_a_symmetric_policy_mirrors_exactly(tmp_path):
    from control.tracker.policy import NumpyActor, mirror_action, mirror_observation

    torch.manual_seed(0)
    model = ActorCritic(PolicyConfig(symmetric=True))
    with torch.no_grad():  # a lopsided network (the real one starts at zero)
        model.actor[-1].weight.normal_(0.0, 0.3)
    obs = torch.randn(4, OBS_DIM)
    mean = model.act_mean(obs)
    assert mean.abs().max() > 0.1
    assert torch.allclose(model.act_mean(mirror_observation(obs)), mirror_action(mean), atol=1e-5)
    fast = NumpyActor(model)(obs[0].numpy().astype(np.float64))
    np.testing.assert_allclose(fast, mean[0].detach().numpy(), atol=1e-5)
    save_checkpoint(model, tmp_path / "sym.safetensors")
    assert load_checkpoint(tmp_path / "sym.safetensors")[0].config.symmetric


def test_training_keeps_the_resumed_networks_settings_unless_told(tmp_path):
    from control.joints import ARM_JOINTS
    from control.tracker.trainer import policy_to_train

    path = save_checkpoint(ActorCritic(PolicyConfig(symmetric=True, arm_alpha_max=0.3)),
                           tmp_path / "p.safetensors")  # fmt: skip
    kept = policy_to_train(path, symmetric=None, arm_alpha_max=None)
    assert kept.symmetric and kept.arm_alpha_max == 0.3
    narrowed = policy_to_train(path, arm_alpha_max=0.03)
    assert narrowed.symmetric
    assert np.allclose(narrowed.alpha()[list(ARM_JOINTS)], 0.03)
    assert np.array_equal(narrowed.alpha()[:12], kept.alpha()[:12])  # legs untouched
    assert policy_to_train(tmp_path / "new.safetensors") == PolicyConfig()


@pytest.mark.slow
def test_track_records_the_clip_and_names_a_self_contact(tmp_path, monkeypatch, capsys):
    import sys

    from agent.cli import main as cli

    clip = tmp_path / "hand_in_hip.npz"
    random_gesture(100039, seconds=3.5, tempo=1.3).save(clip)
    out = tmp_path / "t.rrd"
    monkeypatch.setattr(sys, "argv", ["g1talk", "track", str(clip), "-o", str(out),
                                      "--controller", "baseline"])  # fmt: skip
    cli.main()
    err = " ".join(capsys.readouterr().err.split())  # the console wraps long lines
    assert "robot stayed up" in err and out.is_file() and out.stat().st_size > 0
    assert re.search(r"puts \w+_hip_roll_link and \w+_wrist_yaw_link \d+ mm into each other", err), err


def test_validation_clips_are_new_cuts_and_new_seeds_never_the_held_out_ones(tmp_path):
    from control.motion.csv_io import save_csv
    from control.tracker.clips import (
        VALIDATION_SEED0,
        g1_moves_clips,
        held_out_clips,
        validation_clips,
    )

    # A G1 Moves-like tree: five 16 s files, of which the third (sorted) is held out.
    (tmp_path / "moves").mkdir()
    for k in range(5):
        save_csv(random_gesture(k, seconds=16.0), tmp_path / "moves" / f"m{k}.csv")
    training = g1_moves_clips(tmp_path, held_out=False)
    validation = validation_clips(n_random=2, g1_moves=tmp_path)
    held_out = held_out_clips(n_random=2, g1_moves=tmp_path)
    names = lambda cs: {c.name for c in cs}
    assert not names(validation) & names(held_out) and not names(validation) & names(training)
    assert [c.name for c in validation[:2]] == [f"random/{VALIDATION_SEED0}",
                                                f"random/{VALIDATION_SEED0 + 1}"]  # fmt: skip
    moves = [c for c in validation if c.source == "g1-moves"]
    # The training files only (m2 is held out), each cut from 5 s on (one window: the CSV
    # reads as 60 fps, so a file is 13.3 s long).
    assert [c.name for c in moves] == [f"g1moves/m{k}@5s#0" for k in (0, 1, 3, 4)]
    first = next(c for c in training if c.name == "g1moves/m0#0")
    blend = 30  # both clips start with a 0.6 s move in from home
    np.testing.assert_allclose(moves[0].motion.joint_pos[blend],
                               first.motion.joint_pos[blend + 250], atol=1e-6)  # fmt: skip


def test_bench_summary_without_baseline_runs_reports_the_policy_only():
    from control.tracker.bench import _summarize

    frames, e = 50, np.full(29, 0.02)
    cond = {"fell": False, "sq": (frames * e**2).tolist(), "err": (frames * e).tolist(),
            "root_sq": [0.0, 0.0, 0.0], "frames": frames, "ms_per_step": 1.0}  # fmt: skip
    results = [{"index": 0, "policy_ms": 0.3, "self_contact": None,
                "conditions": {f"{c}/policy": cond for c in ("nominal", "randomized", "push")}}]
    m = _summarize(results, ["a"], with_baseline=False)
    assert m["rmse_mean"] == pytest.approx(0.02)
    assert m["randomized_rmse_mean"] == pytest.approx(0.02)
    assert m["fall_rate"] == 0.0 and m["push_survival"] == 1.0
    assert not [k for k in m if "baseline" in k or "both_upright" in k]


@pytest.mark.slow
def test_bench_tracker_scores_a_users_clips_policy_only(tmp_path, monkeypatch, capsys):
    import json
    import sys

    from agent.cli import main as cli
    from control.motion import G1Motion

    calm = random_gesture(7, seconds=2.0)
    calm.save(tmp_path / "calm.npz")
    # The same keyframes five times faster: more than the motors can give, so it is skipped.
    fast = G1Motion(calm.fps * 5, calm.root_pos, calm.root_quat, calm.joint_pos).resample(calm.fps)
    fast.save(tmp_path / "fast.npz")
    monkeypatch.setattr(sys, "argv", ["g1talk", "bench", "tracker", "--motions", str(tmp_path),
                                      "--policy-only", "--workers", "1", "--json",
                                      "--per-clip", str(tmp_path / "clips.json")])  # fmt: skip
    cli.main()
    m = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = json.loads((tmp_path / "clips.json").read_text())
    assert [r["name"] for r in rows] == ["user/calm"] and rows[0]["scored"]
    assert set(rows[0]) == {"name", "scored", "self_contact", "nominal/policy",
                            "randomized/policy", "push/policy"}  # fmt: skip
    assert rows[0]["nominal/policy"]["rmse_mean"] == pytest.approx(m["rmse_mean"], abs=1e-5)
    assert m["clips"] == 1 and m["not_executable_clips"] == 1 and list(m["not_executable"]) == [
        "user/fast"]
    assert m["fall_rate"] == 0.0 and 0.0 < m["rmse_mean"] < 0.05
    assert "baseline_rmse_mean" not in m and "all_clips_clips" not in m
    for bad, says in ((["--split", "test"], "--split 'test'"),
                      (["--motions", str(tmp_path), "--split", "validation"], "leave out --split")):
        monkeypatch.setattr(sys, "argv", ["g1talk", "bench", "tracker", *bad])
        with pytest.raises(SystemExit) as exit_:
            cli.main()
        assert exit_.value.code == 2 and says in capsys.readouterr().err


@pytest.mark.slow
def test_policy_only_pushes_the_policy_as_the_full_benchmark_does(monkeypatch):
    from types import SimpleNamespace

    import control.tracker.bench
    from control.tracker.bench import _evaluate_clip

    pushes = []

    def fake_rollout(motion, sim, ctl, push=None, follow=None):
        if push is not None:
            pushes.append((ctl.name, push.start, tuple(push.force)))
        q = np.zeros((5, 29))
        return SimpleNamespace(fell=False, sim_joint_pos=q, ref_joint_pos=q, times=np.arange(5),
                               ref_root_pos=np.zeros((5, 3)), sim_root_pos=np.zeros((5, 3)))

    monkeypatch.setattr(control.tracker.bench, "rollout", fake_rollout)
    motion = random_gesture(5, seconds=2.0)
    _evaluate_clip((0, motion, None, 11, ("policy", "baseline"), "estimated", False))
    both = list(pushes)
    pushes.clear()
    _evaluate_clip((0, motion, None, 11, ("policy",), "estimated", False))
    assert [p[0] for p in both] == ["policy", "baseline"] and pushes == both[:1]


def test_estimated_envs_read_the_filter_and_the_critic_the_truth(clips):
    envs = TrackingEnvs(clips, num_envs=3, seed=0, nthread=1, model_pool=1,
                        randomization=Randomization.none(), state="estimated")  # fmt: skip
    for _ in range(30):  # past the bounce of an episode's start at the clip's velocities
        envs.step(np.zeros((3, 29)))
    true_pelvis = envs.qpos()[:, :3]
    assert np.abs(envs.estimator.position - true_pelvis).max() < 0.01
    qpos, _, loaded = envs.known_state()
    assert np.array_equal(qpos[:, :3], envs.estimator.position) and loaded.shape == (3, 2)
    assert np.array_equal(envs.observe(noisy=False, privileged=True)[:, 3:],
                          envs.observe(noisy=False)[:, 3:])  # only the anchor offset differs
    assert not np.array_equal(envs.observe(noisy=False, privileged=True),
                              envs.observe(noisy=False))  # fmt: skip


def test_a_robot_placed_on_its_reference_observes_no_anchor_offset(clips):
    # The anchor is the torso's frame, as the deployed controller computes it (not its centre
    # of mass, which sits 0.185 m above it).
    envs = TrackingEnvs(clips, num_envs=2, seed=0, nthread=1, model_pool=1,
                        randomization=Randomization.none())  # fmt: skip
    obs = envs.observe(noisy=False)
    assert np.abs(obs[:, :6]).max() < 1e-6
