import numpy as np
import pytest
import torch

from control.tracker.clips import random_gesture
from gesture.models.rvq import (
    CHECKPOINT,
    MotionTokenizer,
    RVQConfig,
    RVQError,
    features_to_motion,
    motion_features,
)
from gesture.models.rvq_training import (
    RVQTrainConfig,
    WindowSampler,
    evaluate,
    fit_normalizer,
    share_weights,
    time_warped,
    train_rvq,
)

TINY = RVQConfig(width=32, code_dim=16, levels=4, codes=32, res_blocks=1)


@pytest.fixture(scope="module")
def clips():
    return [random_gesture(s, seconds=4.0) for s in range(3)]


def test_features_round_trip_the_motion(clips):
    m = clips[0]
    f = motion_features(m)
    back = features_to_motion(f["body"], f["arms"], start_pos=m.root_pos[0],
                              start_quat=m.root_quat[0])
    assert np.allclose(back.joint_pos, m.joint_pos, atol=1e-5)
    assert np.allclose(back.root_pos, m.root_pos, atol=1e-4)


@pytest.mark.parametrize("frames", [1, 7, 37, 130, 1203, 4501])
def test_encode_decode_keeps_shapes_for_any_length(clips, frames):
    torch.manual_seed(0)
    model = MotionTokenizer(TINY, fit_normalizer(clips))
    long = random_gesture(9, seconds=95.0)
    m = long.slice(0, frames)
    codes = model.encode(m)
    for part in ("body", "arms"):
        assert codes[part].shape == (4, -(-frames // 4))
        assert codes[part].min() >= 0 and codes[part].max() < 32
    out = model.decode(codes, frames=frames)
    assert out.num_frames == frames and out.joint_pos.shape == (frames, 29)


@pytest.mark.slow
def test_tiny_model_overfits_one_clip_and_levels_refine_it(tmp_path, clips):
    torch.manual_seed(0)
    one = [clips[1]]
    cfg = RVQTrainConfig(steps=150, batch=8, window=64, lr=3e-3, mirror=False)
    model = train_rvq(one, tmp_path / "tiny.safetensors", cfg, model_cfg=TINY)
    log = (tmp_path / "tiny.log.jsonl").read_text().splitlines()
    import json

    first, last = json.loads(log[0]), json.loads(log[-1])
    assert last["arms_recon"] < 0.5 * first["arms_recon"]
    # Decoding with more residual levels is never worse on the clip.
    errs = []
    for k in range(1, 5):
        rec = model.reconstruct(one[0], levels=k)
        errs.append(float(np.sqrt(((rec.joint_pos - one[0].joint_pos) ** 2).mean())))
    assert all(b <= a + 1e-4 for a, b in zip(errs, errs[1:])), errs
    metrics = evaluate(model, one)
    assert np.allclose(metrics["rmse_by_levels"], [np.sqrt(np.mean(
        (model.reconstruct(one[0], levels=k).joint_pos - one[0].joint_pos) ** 2, 0)).mean()
        for k in range(1, 5)], atol=1e-5)  # fmt: skip
    assert metrics["rmse_by_levels"][-1] == pytest.approx(metrics["rmse_mean"], abs=1e-5)
    assert set(metrics) >= {"rmse_mean", "rmse_per_joint", "perplexity_per_level",
                            "dead_codes_pct", "rtf", "root_height_rmse", "rmse_per_clip"}
    # One clip: its own figure is the mean figure.
    assert list(metrics["rmse_per_clip"].values()) == [pytest.approx(metrics["rmse_mean"], abs=1e-5)]


def test_checkpoint_loads_weights_only_and_identically(tmp_path, clips):
    torch.manual_seed(0)
    model = MotionTokenizer(TINY, fit_normalizer(clips))
    path = model.save(tmp_path / "m.safetensors", {"step": 7})
    back, meta = MotionTokenizer.load(path)
    assert meta["step"] == 7
    a, b = model.encode(clips[0]), back.encode(clips[0])
    assert all(np.array_equal(a[p], b[p]) for p in a)
    # The optimizer state is a plain tensor dict that loads with weights_only=True.
    torch.save({"optimizer": torch.optim.Adam(model.parameters()).state_dict()},
               tmp_path / "s.pt")
    torch.load(tmp_path / "s.pt", weights_only=True)


def test_missing_checkpoint_is_a_user_error(tmp_path):
    with pytest.raises(RVQError, match="not found"):
        MotionTokenizer.load(tmp_path / "nope.safetensors")
    assert CHECKPOINT.name == "rvq.safetensors"


@pytest.mark.slow  # several seconds: the full suite runs it
def test_ctrl_c_saves_the_step_it_stopped_at(tmp_path, clips):
    import os
    import signal

    cfg = RVQTrainConfig(steps=50, batch=4, window=32)
    out = tmp_path / "tiny.safetensors"

    def press_ctrl_c(rec):
        if rec["step"] == 3:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        train_rvq(clips, out, cfg, model_cfg=TINY, progress=press_ctrl_c)
    assert MotionTokenizer.load(out)[1]["step"] == 3


def test_share_weights_give_each_group_its_share_of_windows(clips):
    long = random_gesture(5, seconds=12.0)
    motions, weights = share_weights([([long], 0.25), (clips, 0.75), ([], 0.5)])
    assert len(motions) == 1 + len(clips)
    mass = np.array([m.num_frames * w for m, w in zip(motions, weights)])
    assert mass[0] == pytest.approx(0.25) and mass[1:].sum() == pytest.approx(0.75)
    only_real, _ = share_weights([([long], 1.0), (clips, 0.0)])
    assert only_real == [long]
    with pytest.raises(ValueError):
        share_weights([([long], 0.0), ([], 1.0)])


def test_sampler_draws_by_weight_and_mirrors(clips):
    norm = fit_normalizer(clips, mirror=True)
    weights = [1.0, 0.0, 0.0]
    plain = WindowSampler(clips, 32, norm, seed=0, weights=weights, mirror=False)
    assert set(plain.rng.choice(3, size=50, p=plain.p)) == {0}
    flips = WindowSampler(clips, 32, norm, seed=0, weights=weights, mirror=True)
    mirrored = motion_features(clips[0].mirrored())["arms"]
    target = norm.norm("arms", mirrored).T
    batch = flips.batch(40)["arms"].numpy()
    # Some windows are slices of the mirrored clip's features.
    found = any(np.allclose(w, target[:, s : s + 32], atol=1e-5)
                for w in batch for s in range(target.shape[1] - 31))
    assert found and batch.shape == (40, 14, 32)


def test_time_warp_plays_the_motion_faster_at_the_same_frame_rate(clips):
    m = clips[0]
    fast = time_warped(m, 2.0)
    assert fast.fps == m.fps
    assert fast.num_frames == (m.num_frames - 1) // 2 + 1
    # Frame k of the 2x motion is frame 2k of the original.
    assert np.allclose(fast.joint_pos[5], m.joint_pos[10], atol=1e-9)
    assert np.allclose(fast.root_lin_vel[5:-5], 2 * m.root_lin_vel[10:-10:2], atol=1e-6)
    with pytest.raises(ValueError):
        time_warped(m, 0.0)


def test_sampler_adds_speed_variants_with_their_motions_weight(clips):
    norm = fit_normalizer(clips)
    weights = [1.0, 0.0, 0.0]
    s = WindowSampler(clips, 32, norm, seed=0, weights=weights, speeds=(0.5, 2.0))
    # The original and its two variants; the unweighted clips' variants draw nothing.
    assert len(s.feats) == 9
    drawn = {int(k) for k in s.rng.choice(len(s.feats), size=200, p=s.p)}
    assert drawn == {0, 3, 4}  # clip 0 and its 0.5x and 2x versions
    # A variant draws with its motion's per-frame weight: in proportion to its frames.
    frames = [len(f["body"]) for f in s.feats]
    assert s.p[3] / s.p[0] == pytest.approx(frames[3] / frames[0])
    assert s.p[4] / s.p[0] == pytest.approx(frames[4] / frames[0])
    slow = motion_features(time_warped(clips[0], 0.5))["arms"]
    assert np.allclose(s.feats[3]["arms"], norm.norm("arms", slow))


def _window_offset(w: np.ndarray, feats: np.ndarray) -> np.ndarray:
    """A sampled window minus the clip's frames it came from: where the difference is constant
    in time (normalized units, (D, window))."""
    n = w.shape[1]
    start = min(range(feats.shape[1] - n + 1),
                key=lambda k: (w - feats[:, k : k + n]).std(axis=1).sum())
    return w - feats[:, start : start + n]


def test_pose_jitter_shifts_each_windows_joints_by_a_constant(clips):
    norm = fit_normalizer(clips)
    s = WindowSampler(clips[:1], 32, norm, seed=0, pose_jitter=0.1)
    body = s.batch(20)["body"].numpy()  # (20, D, 32)
    feats = s.feats[0]["body"].T
    shifts = []
    for w in body:
        d = _window_offset(w, feats) * norm.std["body"][:, None]
        assert np.allclose(d[:7], 0, atol=1e-5)  # root terms untouched
        assert np.allclose(d[7:], d[7:, :1], atol=1e-5)  # one offset per joint and window
        shifts.append(d[7:, 0])
    assert 0.05 < np.std(shifts) < 0.2
    # The arms: every column is a joint, each shifted by one constant per window.
    arms = s.batch(5)["arms"].numpy()
    feats = s.feats[0]["arms"].T
    for w in arms:
        d = _window_offset(w, feats) * norm.std["arms"][:, None]
        assert np.allclose(d, d[:, :1], atol=1e-5) and np.abs(d[:, 0]).max() > 1e-3


def test_fewer_levels_of_codes_decode_as_the_coarse_levels(clips):
    torch.manual_seed(0)
    model = MotionTokenizer(TINY, fit_normalizer(clips))
    codes = model.encode(clips[0])
    coarse = {p: c[:2] for p, c in codes.items()}
    a = model.decode(coarse)
    b = model.decode(codes, levels=2)
    assert np.allclose(a.joint_pos, b.joint_pos)
    too_many = {p: np.concatenate([c, c[:1]]) for p, c in codes.items()}
    with pytest.raises(RVQError, match="5 levels"):
        model.decode(too_many)


def test_chunk_seams_do_not_change_the_output(clips):
    """The overlap covers the receptive field of the default network: chunked and
    whole-motion coding give the same codes and the same decoded motion."""
    from dataclasses import replace

    torch.manual_seed(0)
    m = random_gesture(4, seconds=30.0)
    whole_model = MotionTokenizer(replace(RVQConfig(), chunk=100_000), fit_normalizer(clips))
    chunked_model = MotionTokenizer(replace(RVQConfig(), chunk=256), fit_normalizer(clips))
    chunked_model.load_state_dict(whole_model.state_dict())
    whole, chunked = whole_model.eval().encode(m), chunked_model.eval().encode(m)
    for part in ("body", "arms"):
        assert np.array_equal(chunked[part], whole[part])
    a = whole_model.decode(whole, frames=m.num_frames).joint_pos
    b = chunked_model.decode(whole, frames=m.num_frames).joint_pos
    assert np.allclose(a, b, atol=1e-5)


@pytest.mark.slow
def test_resuming_with_other_settings_is_refused(tmp_path, clips):
    from dataclasses import replace

    out = tmp_path / "r.safetensors"
    cfg = RVQTrainConfig(steps=2, batch=4, window=64, mirror=False)
    train_rvq(clips, out, cfg, model_cfg=TINY)
    with pytest.raises(RVQError, match="mirror False -> True"):
        train_rvq(clips, out, replace(cfg, steps=4, mirror=True), model_cfg=TINY)
    with pytest.raises(RVQError, match=r"speeds \(0.75, 1.33\) -> \(\)"):
        train_rvq(clips, out, replace(cfg, steps=4, speeds=()), model_cfg=TINY)
    with pytest.raises(RVQError, match="pose_jitter 0.05 -> 0.1"):
        train_rvq(clips, out, replace(cfg, steps=4, pose_jitter=0.1), model_cfg=TINY)
    with pytest.raises(RVQError, match="width 32 -> 48"):
        train_rvq(clips, out, replace(cfg, steps=4), model_cfg=replace(TINY, width=48))
    resumed = train_rvq(clips, out, replace(cfg, steps=4), model_cfg=TINY)
    assert MotionTokenizer.load(out)[1]["step"] == 4 and resumed.cfg.width == 32


def test_train_rvq_rejects_a_share_outside_zero_to_one(monkeypatch, capsys, tmp_path):
    import sys

    from agent.cli import main as cli

    monkeypatch.setattr(sys, "argv", ["g1talk", "train", "rvq", "--real-share", "1.5",
                                      "-o", str(tmp_path / "r.safetensors")])  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 2 and "--real-share" in capsys.readouterr().err
    assert not (tmp_path / "r.safetensors").exists()


@pytest.mark.parametrize("args, message", [(["--speeds", "1.2,x"], "--speeds"),
                                           (["--speeds", "nan"], "--speeds"),
                                           (["--pose-jitter", "-0.1"], "--pose-jitter")])
def test_train_rvq_rejects_bad_augmentation(monkeypatch, capsys, tmp_path, args, message):
    import sys

    from agent.cli import main as cli

    monkeypatch.setattr(sys, "argv", ["g1talk", "train", "rvq", *args,
                                      "-o", str(tmp_path / "r.safetensors")])  # fmt: skip
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 2 and message in capsys.readouterr().err
