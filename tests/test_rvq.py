import numpy as np
import pytest
import torch

from control.clips import random_gesture
from gesture.rvq import (
    CHECKPOINT,
    MotionTokenizer,
    RVQConfig,
    RVQError,
    features_to_motion,
    motion_features,
)
from gesture.train_rvq import RVQTrainConfig, evaluate, fit_normalizer, train_rvq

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


@pytest.mark.parametrize("frames", [1, 7, 37, 130, 1203])
def test_encode_decode_keeps_shapes_for_any_length(clips, frames):
    torch.manual_seed(0)
    model = MotionTokenizer(TINY, fit_normalizer(clips))
    long = random_gesture(9, seconds=25.0)
    m = long.slice(0, frames)
    codes = model.encode(m)
    for part in ("body", "arms"):
        assert codes[part].shape == (4, -(-frames // 4))
        assert codes[part].min() >= 0 and codes[part].max() < 32
    out = model.decode(codes, frames=frames)
    assert out.num_frames == frames and out.joint_pos.shape == (frames, 29)


def test_tiny_model_overfits_one_clip_and_levels_refine_it(tmp_path, clips):
    torch.manual_seed(0)
    one = [clips[1]]
    cfg = RVQTrainConfig(steps=150, batch=8, window=64, lr=3e-3)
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
    assert set(metrics) >= {"rmse_mean", "rmse_per_joint", "perplexity_per_level",
                            "dead_codes_pct", "rtf", "root_height_rmse"}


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
