"""Motion-GPT: causal mask, numpy step = torch forward, overfitting, seeds, any length, streaming,
checkpoints tied to their tokenizer, the trainer and its token cache, metrics, CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from control.tracker.clips import random_gesture
from gesture.audio_features import FEATURE_DIM, FEATURE_SLICES, FeatureNormalizer
from gesture.corpus import Corpus, TakeRecord, WindowSpec, finish_corpus, start_corpus, write_take
from gesture.models.gpt_training import (
    GPTTrainConfig,
    TokenData,
    TokenSplit,
    tokenize_corpus,
    train_gpt,
)
from gesture.models.metrics import (
    audio_onsets,
    beat_consistency,
    diversity,
    frechet_distance,
    motion_beats,
)
from gesture.models.motion_gpt import (
    AUDIO_TOKEN_DIM,
    BeatGenerator,
    FastRunner,
    GPTConfig,
    GPTError,
    MotionGPT,
    load_gpt,
    pool_audio,
    save_gpt,
    tokenizer_hash,
)
from gesture.models.rvq import MotionTokenizer, RVQConfig
from gesture.models.rvq_training import fit_normalizer

CODES = 16
TINY = GPTConfig(layers=2, width=32, heads=2, window=8, keep=4, mlp_ratio=2, head_rank=8,
                 levels=4, codes=CODES, dropout=0.0)  # fmt: skip
TINY_RVQ = RVQConfig(width=16, code_dim=8, levels=4, codes=CODES, res_blocks=1)
K = 8  # 2 parts x 4 levels


def _identity_norm() -> FeatureNormalizer:
    return FeatureNormalizer(np.zeros(FEATURE_DIM, np.float32), np.ones(FEATURE_DIM, np.float32), 1)


@pytest.fixture(scope="module")
def tok():
    torch.manual_seed(0)
    return MotionTokenizer(TINY_RVQ, fit_normalizer([random_gesture(1, seconds=4.0)])).eval()


@pytest.fixture(scope="module")
def generator(tok):
    torch.manual_seed(1)
    model = MotionGPT(TINY)
    with torch.no_grad():  # larger weights than the init: sampling then depends on the inputs
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.3)
    return BeatGenerator(model.eval(), _identity_norm(), tok, {"rvq_hash": tokenizer_hash(tok)})


def _audio(frames: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(frames, FEATURE_DIM)).astype(np.float32)


LA = TINY.lookahead


def _inputs(t: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    audio = torch.from_numpy(rng.normal(size=(1, t + LA, AUDIO_TOKEN_DIM)).astype(np.float32))
    codes = torch.from_numpy(rng.integers(0, CODES, (1, t, K)))
    prev = torch.full_like(codes, -1)
    prev[:, 1:] = codes[:, :-1]
    return audio, prev, codes


# ----------------------------------------------------------------------------- the network


def test_changing_a_future_step_leaves_past_logits_unchanged(generator):
    model = generator.model
    audio, prev, codes = _inputs(8)
    with torch.no_grad():
        base = model(audio, prev, codes)
        a2, p2, c2 = audio.clone(), prev.clone(), codes.clone()
        a2[:, 5 + LA] += 3.0  # step 5's farthest lookahead
        c2[:, 5] = (c2[:, 5] + 1) % CODES
        p2[:, 6] = c2[:, 5]
        changed = model(a2, p2, c2)
        codes_only = model(audio, p2, c2)
    assert torch.allclose(base[:, :5], changed[:, :5], atol=1e-6)
    assert not torch.allclose(base[:, 5:], changed[:, 5:], atol=1e-3)
    # Within step 5, head 0 sees no code of step 5; the later heads see the changed ones.
    assert torch.allclose(base[:, 5, 0], codes_only[:, 5, 0], atol=1e-6)
    assert not torch.allclose(base[:, 5, 1:], codes_only[:, 5, 1:], atol=1e-3)
    with pytest.raises(GPTError, match="audio steps"):
        model(audio[:, :-1], prev, codes)


def test_numpy_step_matches_torch_forward_also_after_the_window_slides(generator):
    model, run = generator.model, generator.runner
    w, keep = TINY.window, TINY.keep
    t = w + 3
    audio, prev, codes = _inputs(t, seed=4)
    state = run.new_state(0)
    emb = run.audio_embedding(audio[0].numpy())  # t + LA steps; the first t have real futures
    fast = np.zeros((t, K, CODES), np.float32)
    for s in range(t):
        u = run.head_inputs(run.hidden(state, run.step_input(emb[s], prev[0, s].numpy())))
        for i in range(K):
            fast[s, i] = run.head_logits(i, u)
            run.choose(u, i, int(codes[0, s, i]))
    with torch.no_grad():
        first = model(audio[:, : w + LA], prev[:, :w], codes[:, :w])[0].numpy()
        lo = w - keep  # after the slide the cache holds steps lo.. at positions 0..
        slid = model(audio[:, lo:], prev[:, lo:], codes[:, lo:])[0].numpy()
    assert np.allclose(fast[:w], first, atol=1e-4)
    assert np.allclose(fast[w:], slid[keep:], atol=1e-4)


def test_pool_audio_steps_and_errors():
    x = _audio(10)
    steps = pool_audio(x)
    assert steps.shape == (3, AUDIO_TOKEN_DIM)
    assert np.allclose(steps[0, :FEATURE_DIM], x[:4].mean(0), atol=1e-6)
    assert np.allclose(steps[2, :FEATURE_DIM], np.concatenate([x[8:], x[9:], x[9:]]).mean(0),
                       atol=1e-6)  # the last step is padded with the last frame
    on = FEATURE_SLICES["onset_strength"].start
    assert np.allclose(steps[1, FEATURE_DIM : FEATURE_DIM + 4], x[4:8, on])
    assert pool_audio(np.zeros((0, FEATURE_DIM))).shape == (0, AUDIO_TOKEN_DIM)
    with pytest.raises(GPTError, match="440"):
        pool_audio(np.zeros((8, 12)))


@pytest.mark.slow
def test_tiny_model_overfits_a_short_sequence(tmp_path):
    rng = np.random.default_rng(5)
    n = 16
    codes = rng.integers(0, CODES, (n, K))
    audio = rng.normal(size=(n, AUDIO_TOKEN_DIM)).astype(np.float32)  # raw = normalized here
    data = TokenData({"train": TokenSplit(["a"], [codes], [audio]),
                      "validation": TokenSplit([], [], [])}, _identity_norm(), "x", "y")  # fmt: skip
    cfg = GPTTrainConfig(steps=100, batch=8, lr=1e-2, warmup=10, weight_decay=0.0, eval_every=50)
    torch.manual_seed(0)
    model = train_gpt(data, tmp_path / "o.safetensors", {}, cfg, model_cfg=TINY)
    rows = [json.loads(x) for x in (tmp_path / "o.log.jsonl").read_text().splitlines()]
    assert rows[-1]["loss"] < 0.1 * rows[0]["loss"]
    # Greedy generation from nothing replays the sequence, also past the attention window.
    run = FastRunner(model)
    out = run.generate(run.new_state(0), audio, temperature=0.0)
    assert (out == codes).mean() > 0.9


# ----------------------------------------------------------------------------- generation


def test_a_temperature_per_level_samples_each_level_at_its_own(generator):
    run = generator.runner
    levels = [level for _, level in run.cfg.chain]
    assert run.chain_temperatures(0.7) == [0.7] * run.k
    per = run.chain_temperatures((0.9, 0.5))
    assert per == [0.9 if level == 0 else 0.5 for level in levels]
    x = _audio(40)
    # One per level, all 0, is greedy everywhere; greedy on level 0 only differs from it.
    greedy = generator.stream(seed=1, temperature=0.0).generate(x)
    np.testing.assert_array_equal(generator.stream(seed=1, temperature=(0.0,)).generate(x)["arms"],
                                  greedy["arms"])  # fmt: skip
    mixed = generator.stream(seed=1, temperature=(0.0, 1.0)).generate(x)
    assert (mixed["arms"][1:] != greedy["arms"][1:]).any()
    with pytest.raises(GPTError, match="at least one"):
        run.chain_temperatures(())


def test_same_seed_same_codes_other_seed_other_codes(generator):
    x = _audio(120)
    a = generator.stream(seed=3).generate(x)
    b = generator.stream(seed=3).generate(x)
    c = generator.stream(seed=4).generate(x)
    assert all(np.array_equal(a[p], b[p]) for p in ("body", "arms"))
    assert not np.array_equal(a["arms"], c["arms"])


@pytest.mark.parametrize("frames", [0, 1, 3, 4, 5, 29, 4 * TINY.window * 3 + 7])
def test_any_length_gives_ceil_t_over_4_steps(generator, frames):
    stream = generator.stream(seed=0)
    codes = stream.generate(_audio(frames))
    for p in ("body", "arms"):
        assert codes[p].shape == (4, -(-frames // 4)) and codes[p].dtype == np.int64
        if frames:
            assert codes[p].min() >= 0 and codes[p].max() < CODES
        assert np.array_equal(stream.codes[p], codes[p])


def test_streaming_two_halves_continues_the_one_shot_generation(generator, tok):
    x = _audio(4 * 21 + 2, seed=7)
    one = generator.stream(seed=2).generate(x)
    s = generator.stream(seed=2)
    s.generate(x[:44])  # a multiple of 4 frames: the same token grid as one shot
    s.generate(x[44:])
    for p in ("body", "arms"):
        assert s.codes[p].shape == one[p].shape
        # Identical until the first piece's end starts to look ahead past the seam.
        assert np.array_equal(s.codes[p][:, : 11 - LA], one[p][:, : 11 - LA])
    m = tok.decode(s.codes)
    step = np.abs(np.diff(m.joint_pos, axis=0)).max(1)
    assert step[43] <= np.delete(step, 43).max() + 1e-9
    # Any other split: ceil per piece, and decoding shows no jump at the seam beyond the largest
    # frame-to-frame step elsewhere in the motion (the stated bound).
    s = generator.stream(seed=2)
    a, b = s.generate(x[:30]), s.generate(x[30:])
    assert a["arms"].shape[1] == 8 and b["arms"].shape[1] == -(-(len(x) - 30) // 4)
    assert np.array_equal(a["arms"][:, : 7 - LA], one["arms"][:, : 7 - LA])
    m = tok.decode(s.codes)
    step = np.abs(np.diff(m.joint_pos, axis=0)).max(1)
    seam = 8 * 4 - 1  # frames seam-1 -> seam
    assert step[seam] <= np.delete(step, seam).max() + 1e-9


def test_checkpoint_loads_only_with_its_tokenizer(tmp_path, generator, tok):
    path = save_gpt(generator.model, generator.audio_norm, tmp_path / "g.safetensors",
                    {"rvq_hash": tokenizer_hash(tok), "rvq_step": 7})  # fmt: skip
    loaded = BeatGenerator.load(path, tok)
    x = _audio(50)
    assert np.array_equal(loaded.stream(1).generate(x)["body"],
                          generator.stream(1).generate(x)["body"])  # fmt: skip
    torch.manual_seed(9)
    other = MotionTokenizer(TINY_RVQ, tok.normalizer).eval()
    with pytest.raises(GPTError, match="trained against RVQ-VAE .* but the tokenizer is"):
        BeatGenerator.load(path, other)
    wide = MotionTokenizer(RVQConfig(width=16, code_dim=8, levels=4, codes=32, res_blocks=1))
    with pytest.raises(GPTError, match="levels x 16 codes"):
        BeatGenerator.load(path, wide)
    with pytest.raises(GPTError, match="not found"):
        BeatGenerator.load(tmp_path / "missing.safetensors", tok)
    shallow = MotionTokenizer(RVQConfig(width=16, code_dim=8, levels=2, codes=CODES, res_blocks=1))
    with pytest.raises(GPTError, match="predicts 4 levels"):
        BeatGenerator.load(path, shallow)


def test_a_gpt_may_speak_the_coarse_levels_of_a_deeper_tokenizer(tmp_path, tok):
    from dataclasses import replace

    torch.manual_seed(3)
    model = MotionGPT(replace(TINY, levels=2)).eval()
    path = save_gpt(model, _identity_norm(), tmp_path / "g2.safetensors",
                    {"rvq_hash": tokenizer_hash(tok)})  # fmt: skip
    gen = BeatGenerator.load(path, tok)
    codes = gen.stream(0).generate(_audio(41))
    assert codes["arms"].shape == (2, 11)
    motion = tok.decode(codes, frames=41)
    assert np.allclose(motion.joint_pos, tok.decode(
        {p: np.concatenate([c, np.zeros_like(c)]) for p, c in codes.items()}, levels=2,
        frames=41).joint_pos)  # fmt: skip


def test_classifier_free_guidance_mixes_the_null_audio_pass(generator):
    with pytest.raises(GPTError, match="trained with audio dropout"):
        generator.stream(0, guidance=2.0)
    generator = BeatGenerator(generator.model, generator.audio_norm, generator.tokenizer,
                              {**generator.meta, "train_config": {"audio_dropout": 0.2}})
    runner = generator.runner
    steps = generator.audio_steps(_audio(120, seed=4))  # longer than the window: it slides
    plain = runner.generate(runner.new_state(5), steps)
    assert np.array_equal(runner.generate(runner.new_state(5), steps, guidance=1.0), plain)
    # w = 0 samples the null-audio pass alone: the codes of the same run on null audio.
    null = runner.generate(runner.new_state(5), np.zeros_like(steps))
    assert np.array_equal(runner.generate(runner.new_state(5), steps, guidance=0.0), null)
    assert not np.array_equal(null, plain)
    guided = runner.generate(runner.new_state(5), steps, guidance=3.0)
    assert not np.array_equal(guided, plain)
    # A stream in pieces keeps both passes' caches: split at a token step it gives the same
    # codes as in one piece, up to the lookahead before the seam.
    audio = _audio(120, seed=4)
    stream = generator.stream(5, guidance=3.0)
    first = stream.generate(audio[:60])
    stream.generate(audio[60:])
    assert np.array_equal(first["arms"][:, : 15 - LA],
                          generator.stream(5, guidance=3.0).generate(audio)["arms"][:, : 15 - LA])


def test_energy_column_is_a_causal_loudness_average_carried_across_pieces(generator):
    import math

    from gesture.models.motion_gpt import add_energy, with_energy

    steps = np.zeros((50, AUDIO_TOKEN_DIM), np.float32)
    steps[:, FEATURE_SLICES["rms_db"].start] = 1.0
    e = add_energy(steps, tau_s=0.8)[:, -1]
    alpha = 1 - math.exp(-0.08 / 0.8)
    assert e[0] == pytest.approx(alpha) and e[9] == pytest.approx(1 - (1 - alpha) ** 10)
    assert np.all(np.diff(e) > 0)
    # A network widened to read it generates exactly as before until trained.
    wide = with_energy(generator.model, 4.0).eval()
    assert wide.cfg.audio_dim == AUDIO_TOKEN_DIM + 1
    g2 = BeatGenerator(wide, generator.audio_norm, generator.tokenizer, generator.meta)
    audio = _audio(120, seed=6)
    assert np.array_equal(g2.stream(3).generate(audio)["arms"],
                          generator.stream(3).generate(audio)["arms"])
    # In pieces, the column continues where the previous piece left it.
    whole = g2.audio_steps(audio)
    first = g2.audio_steps(audio[:60])
    rest = g2.audio_steps(audio[60:], energy=float(first[-1, -1]))
    assert np.allclose(np.concatenate([first, rest])[:, -1], whole[:, -1], atol=1e-6)


# ----------------------------------------------------------------------------- trainer, corpus


def _tiny_corpus(root: Path) -> Corpus:
    """Four short takes of random gestures with random audio features, written directly."""
    spec = WindowSpec(32, 16)
    start_corpus(root, "test", {"seed": 0})
    ids = []
    for k, split in enumerate(["train", "train", "validation", "test", "test"]):
        m = random_gesture(10 + k, seconds=3.0 + k * 0.3)
        audio = np.abs(_audio(m.num_frames, seed=k))
        write_take(root, TakeRecord(f"t{k}", split, m, audio), spec)
        ids.append(f"t{k}")
    finish_corpus(root, "test", {"seed": 0}, spec, ids)
    return Corpus(root)


@pytest.mark.slow
def test_trainer_caches_tokens_resumes_and_plots(tmp_path, tok):
    corpus = _tiny_corpus(tmp_path / "c")
    data = tokenize_corpus(corpus, tok, TINY, tmp_path / "cache")
    files = list((tmp_path / "cache").glob("*.npz"))
    assert len(files) == 1 and files[0].name.startswith(tokenizer_hash(tok))
    again = tokenize_corpus(corpus, tok, TINY, tmp_path / "cache")
    ref = tok.encode(corpus.take("t0").motion)
    assert np.array_equal(again.splits["train"].codes[0][:, 1], ref["arms"][0])  # chain: arms0
    assert np.array_equal(again.splits["test"].codes[1], data.splits["test"].codes[1])
    out = tmp_path / "run" / "g.safetensors"
    cfg = GPTTrainConfig(steps=20, batch=4, eval_every=10, warmup=5)
    train_gpt(data, out, {"step": 3}, cfg, model_cfg=TINY)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["step"] == 20 and meta["rvq_hash"] == tokenizer_hash(tok) and meta["rvq_step"] == 3
    train_gpt(data, out, {"step": 3}, GPTTrainConfig(steps=30, batch=4, eval_every=10, warmup=5))
    rows = [json.loads(x) for x in out.with_suffix(".log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [10, 20, 30] and "val_loss" in rows[-1]
    assert json.loads(out.with_suffix(".json").read_text())["step"] == 30
    assert out.with_suffix(".png").is_file() and out.with_suffix(".best.safetensors").is_file()
    assert BeatGenerator.load(out, tok).stream().generate(_audio(9))["body"].shape == (4, 3)
    # Ctrl-C: the step finishes, is logged and saved, and the interrupt reaches the CLI.
    import os
    import signal

    def press_ctrl_c(rec):
        if rec["step"] == 33:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        train_gpt(data, out, {"step": 3}, GPTTrainConfig(steps=40, batch=4, eval_every=10,
                                                         warmup=5), progress=press_ctrl_c)
    assert json.loads(out.with_suffix(".json").read_text())["step"] == 33
    from dataclasses import replace

    coarse = tokenize_corpus(corpus, tok, replace(TINY, levels=2), tmp_path / "cache")
    with pytest.raises(GPTError, match="predicts 4 levels but the data is tokenized to 2"):
        train_gpt(coarse, out, {}, GPTTrainConfig(steps=40, batch=4))
    data.rvq_hash = "another"
    with pytest.raises(GPTError, match="trained against RVQ-VAE"):
        train_gpt(data, out, {}, GPTTrainConfig(steps=40, batch=4))


def test_scheduled_sampling_mixes_own_samples_into_the_inputs(tmp_path, tok):
    from gesture.models.gpt_training import OwnSamples, WindowSampler

    corpus = _tiny_corpus(tmp_path / "c")
    data = tokenize_corpus(corpus, tok, TINY, None)
    torch.manual_seed(0)
    model = MotionGPT(TINY)
    windows = WindowSampler(data.splits["train"], data.audio_norm, TINY.window, 0,
                            lookahead=TINY.lookahead)
    audio, prev, target = windows.batch(6)
    cfg = GPTTrainConfig(sampled_share=1.0, sampled_ramp=10)
    own = OwnSamples(model, cfg, np.random.default_rng(0))
    assert own.share(0) == 0.0 and own.share(5) == 0.5 and own.share(20) == 1.0
    assert own.mix(audio, prev, target, 0) is prev
    mixed = own.mix(audio, prev, target, 20)
    assert torch.equal(mixed[:, 0], prev[:, 0])  # the first input follows no step of the window
    valid = (prev[:, 1:] >= 0).all(-1) & (target[:, 1:] >= 0).all(-1)
    assert torch.equal(mixed[:, 1:][~valid], prev[:, 1:][~valid])  # padding stays padding
    assert (mixed[:, 1:][valid] != prev[:, 1:][valid]).float().mean() > 0.5  # an untrained
    assert int(mixed.max()) < TINY.codes and int(mixed[:, 1:][valid].min()) >= 0  # model's codes
    from gesture.models.gpt_training import drop_audio

    rng = np.random.default_rng(0)
    assert drop_audio(audio, 0.0, rng) is audio and not drop_audio(audio, 1.0, rng).any()
    some = drop_audio(audio, 0.5, np.random.default_rng(1))
    gone = ~some.flatten(1).any(1)
    assert 0 < int(gone.sum()) < len(audio) and torch.equal(some[~gone], audio[~gone])
    # A fine-tune starts at step 0 from the weights it is given.
    first = tmp_path / "first.safetensors"
    train_gpt(data, first, {}, GPTTrainConfig(steps=4, batch=2, eval_every=2, warmup=1),
              model_cfg=TINY)  # fmt: skip
    tuned = tmp_path / "tuned.safetensors"
    train_gpt(data, tuned, {}, GPTTrainConfig(steps=3, batch=2, eval_every=2, warmup=1, lr=0.0,
                                              init=str(first), sampled_share=0.5))  # fmt: skip
    meta = json.loads(tuned.with_suffix(".json").read_text())
    assert meta["step"] == 3 and meta["train_config"]["init"] == str(first)
    a, b = load_gpt(first)[0].state_dict(), load_gpt(tuned)[0].state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)  # lr 0: the init weights, unchanged


# ----------------------------------------------------------------------------- metrics


def test_metric_building_blocks():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(400, 4)), rng.normal(size=(400, 4))
    assert frechet_distance(a, b) < 0.2
    assert frechet_distance(a, a + 2.0) == pytest.approx(16.0, abs=1e-6)  # 4 dims x 2^2
    assert beat_consistency(np.array([1.0, 2.0]), np.array([1.0, 2.0, 3.0]))[0] == pytest.approx(2)
    s, n = beat_consistency(np.array([1.0]), np.array([1.3]))
    assert n == 1 and s == pytest.approx(np.exp(-0.09 / 0.02))
    assert diversity([np.zeros((64, 3))], window=32) == 0.0
    assert diversity([np.r_[np.zeros((32, 3)), np.ones((32, 3))]], window=32) == pytest.approx(
        np.sqrt(3))
    # An arm swinging at 1 Hz stops twice a second: beats at the turning points.
    t = np.arange(0, 4, 0.02)
    q = np.zeros((len(t), 29))
    q[:, 15] = 0.5 * np.sin(2 * np.pi * t)
    beats = motion_beats(q)
    assert len(beats) >= 6 and np.all(np.abs((beats % 0.5) - 0.25) < 0.03)
    feats = np.zeros((200, FEATURE_DIM), np.float32)
    feats[[40, 120], FEATURE_SLICES["onset_strength"].start] = 5.0
    assert np.allclose(audio_onsets(feats), [0.8, 2.4], atol=0.021)


# ----------------------------------------------------------------------------- CLI


@pytest.mark.slow
def test_cli_gesture_from_audio_and_bench(tmp_path, generator, tok):
    from agent.cli.main import app

    rvq = tok.save(tmp_path / "rvq.safetensors")
    gpt = save_gpt(generator.model, generator.audio_norm, tmp_path / "gpt.safetensors",
                   {"rvq_hash": tokenizer_hash(tok), "step": 5})  # fmt: skip
    rate = 22050
    y = 0.05 * np.sin(2 * np.pi * 150 * np.arange(int(1.5 * rate)) / rate)
    y[::5000] += 0.8
    import wave

    with wave.open(str(tmp_path / "a.wav"), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(rate)
        w.writeframes((np.clip(y, -1, 1) * 32767).astype("<i2").tobytes())
    runner = CliRunner()
    out = tmp_path / "m.npz"
    res = runner.invoke(app, ["gesture-from-audio", str(tmp_path / "a.wav"), "-o", str(out),
                              "--gpt", str(gpt), "--rvq", str(rvq)])  # fmt: skip
    assert res.exit_code == 0, res.output
    from control.motion import G1Motion

    assert G1Motion.load(out).num_frames == 76  # 1.5 s at 50 fps, one row per frame
    _tiny_corpus(tmp_path / "c")
    res = runner.invoke(app, ["bench", "gpt", "--data", str(tmp_path / "c"), "--gpt", str(gpt),
                              "--rvq", str(rvq), "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    metrics = json.loads(res.stdout.strip().splitlines()[-1])
    for key in ("rmse_mean", "rmse_per_joint", "fgd", "fgd_random_baseline", "bc", "bc_gt",
                "bc_tokenized_gt", "diversity", "diversity_gt", "rtf"):
        assert key in metrics
    assert 0.0 <= metrics["bc_tokenized_gt"] <= 1.0
    assert len(metrics["rmse_per_joint"]) == 29 and metrics["fgd"] >= 0
    res = runner.invoke(app, ["bench", "gpt", "--data", str(tmp_path / "c"), "--gpt", str(gpt),
                              "--rvq", str(rvq), "--seeds", "2", "--json"])  # fmt: skip
    assert res.exit_code == 0, res.output
    two = json.loads(res.stdout.strip().splitlines()[-1])
    assert two["seeds"] == [0, 1000] and two["fgd_per_seed"][0] == metrics["fgd"]
    assert two["fgd"] == pytest.approx(np.mean(two["fgd_per_seed"]), abs=1e-3)
    assert two["rmse_mean"] == pytest.approx(np.mean(list(two["rmse_per_joint"].values())),
                                             abs=1e-5)  # fmt: skip
