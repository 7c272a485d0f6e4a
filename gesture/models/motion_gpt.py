"""Motion-GPT: audio-conditioned autoregressive generation of RVQ-VAE motion tokens (step 2).

One token step is 80 ms (4 motion frames at 50 fps, the tokenizer's rate of 12.5 Hz). At step t
the model reads
- the audio of steps t .. t+3: the normalized 440 audio features (gesture/audio_features.py)
  averaged over each step's 4 frames, plus each frame's onset strength and loudness (so timing
  inside the 80 ms survives the pooling), projected per step and concatenated over the
  `lookahead` (240 ms) window: a stroke that peaks on an accent starts before it, so the model
  must hear the accent coming,
- the motion tokens of step t-1: 2 parts x `levels` residual levels (6 of the tokenizer's
  12: the finer ones add under 0.01 rad on the corpus and would double the heads), their
  embeddings summed (a learned start vector where nothing came before),
- a learned position inside the attention window,
and a GPT-2 style causal transformer (pre-norm blocks, learned positions) turns that into a
hidden state h_t. The 12 codes of step t are then read out by one small head per (part, level),
in the chain body0, arms0, body1, arms1, ... : each head sees h_t plus the embeddings of the
codes already chosen at step t, so a finer residual level is conditioned on the coarse code it
refines (and the arms on the body). Only the coarse step is autoregressive through the
transformer; the finer levels cost one MLP each.

Why per-level heads rather than the paper's per-level models (one GPT-2 per residual level):
- speed: one transformer pass per step instead of six keeps generation above 50x real time
  on one CPU thread (the chat agent generates while it speaks),
- data: the bootstrap corpus is about 48 minutes (36 k token steps); six separate models would
  each have to learn the audio-to-rhythm mapping from the same few steps, while the heads share
  it and only learn the residual detail,
- consistency: a finer code is chosen knowing the coarse code it corrects, which independent
  per-level models only see through their inputs one step late.

Context: attention spans `window` steps (64 = 5.12 s). Generation uses a key/value cache; when
it is full the oldest steps are dropped and the cache is rebuilt from the last `keep` steps
(32 = 2.56 s), so there are always at least 2.56 s of context and any length can be generated.
Training windows start anywhere in a take, so a window whose first position follows generated
tokens is what the model was trained on.

Sampling: temperature and top-k per head, from one seeded numpy Generator per stream; the step
runs in numpy (FastRunner: torch's per-call overhead dominates at batch one). Streaming
(`BeatStream.generate`) runs the very same step function as one-shot generation and keeps the
cache, the kept inputs, the last codes and the generator between calls: a piece continues the
motion from where the previous one ended. A piece cannot hear the next one, so its last
`lookahead` steps look ahead into its own last step repeated (sentence ends are pauses); split
at a multiple of 4 frames, a stream gives the one-shot codes exactly up to `lookahead` steps
before the seam and continues smoothly after it (tests/gesture/test_motion_gpt.py bounds the seam).
Other piece lengths are padded to whole token steps (ceil(T/4) steps per piece).
"""

from __future__ import annotations

import contextlib
import hashlib
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from control.checkpoint_io import load_tensors, save_tensors
from control.errors import UserError
from gesture.audio_features import FEATURE_DIM, FEATURE_SLICES, FPS, FeatureNormalizer
from gesture.models.rvq import DOWNSAMPLE, PARTS, MotionTokenizer

CHECKPOINT = Path(__file__).parent / "checkpoints" / "motion_gpt.safetensors"
AUDIO_TOKEN_DIM = FEATURE_DIM + 2 * DOWNSAMPLE  # pooled features + per-frame onset and loudness
# Sampling defaults of every caller (the synthesizer, bench gpt, gesture-from-audio): the
# coarse level at 0.9, the finer ones at 0.5. With rest rendered (gesture.models.arm_rest) the
# beat-only arms then move about as fast as the recording's on the corpus validation split, and
# their FGD is lowest of the settings tried; one temperature of 0.9 moves them 8 x as fast
# (docs/experiments/2026-12-25-motion-gpt-on-the-voiced-corpus.md).
TEMPERATURE = (0.9, 0.5)
TOP_K = 50
# Classifier-free guidance on the audio: 1 samples the model as it is (no second pass).
GUIDANCE = 1.0


class GPTError(UserError):
    """A Motion-GPT checkpoint that is missing, foreign or trained against another tokenizer."""


@dataclass
class GPTConfig:
    layers: int = 4
    width: int = 192
    heads: int = 6
    window: int = 64  # token steps attended at once (5.12 s)
    keep: int = 32  # steps kept when the window slides (>= 2 s of context at all times)
    mlp_ratio: int = 2  # hidden width of the blocks' MLP / width (GPT-2: 4; see FastRunner)
    head_rank: int = 64  # each head's bottleneck before its 512 logits (the RVQ's code width)
    lookahead: int = 3  # steps of future audio a step sees (240 ms: a stroke is prepared early)
    audio_rank: int = 64  # per-step audio projection before the lookahead window
    # The tokenizer's first 6 of 12 levels: they reconstruct the corpus test split to 0.011
    # rad (all 12: 0.003), and 12 heads instead of 24 keep generation above 50x real time.
    levels: int = 6
    codes: int = 512
    dropout: float = 0.15
    # > 0: one more audio column, the voice's loudness averaged over about this many seconds
    # (`add_energy`), so the model hears how lively a speaker is, not only each step.
    energy_tau_s: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.keep < self.window:
            raise GPTError(f"keep ({self.keep}) must be between 1 and window-1 ({self.window - 1})")
        if self.width % self.heads:
            raise GPTError(f"width {self.width} is not a multiple of heads {self.heads}")

    @property
    def audio_dim(self) -> int:
        """Audio columns per token step the network reads."""
        return AUDIO_TOKEN_DIM + (1 if self.energy_tau_s > 0 else 0)

    @property
    def chain(self) -> list[tuple[str, int]]:
        """(part, level) in the order the heads choose them within a step."""
        return [(p, lv) for lv in range(self.levels) for p in PARTS]


# ----------------------------------------------------------------------------- audio per step


def pool_audio(features: np.ndarray) -> np.ndarray:
    """(T, 440) features at 50 fps -> (ceil(T/4), AUDIO_TOKEN_DIM) per token step.

    The last step is padded with the last frame (the tokenizer pads motion the same way).
    Pooling is linear per column, so raw features are pooled first and normalized after
    (`normalize_steps`): the training cache then does not depend on the normalizer.
    """
    x = np.asarray(features, np.float32)
    if x.ndim != 2 or x.shape[1] != FEATURE_DIM:
        raise GPTError(f"audio features must be (frames, {FEATURE_DIM}), got {x.shape}")
    if len(x) == 0:
        return np.zeros((0, AUDIO_TOKEN_DIM), np.float32)
    pad = (-len(x)) % DOWNSAMPLE
    if pad:
        x = np.concatenate([x, np.repeat(x[-1:], pad, 0)])
    steps = x.reshape(-1, DOWNSAMPLE, FEATURE_DIM)
    onset = steps[:, :, FEATURE_SLICES["onset_strength"]][..., 0]
    rms = steps[:, :, FEATURE_SLICES["rms_db"]][..., 0]
    return np.concatenate([steps.mean(1), onset, rms], axis=1).astype(np.float32)


def normalize_steps(steps: np.ndarray, norm: FeatureNormalizer) -> np.ndarray:
    """Pooled raw steps -> normalized, with the feature normalizer's per-column mean/std."""
    on, rms = FEATURE_SLICES["onset_strength"].start, FEATURE_SLICES["rms_db"].start
    mean = np.concatenate([norm.mean, np.repeat(norm.mean[on], DOWNSAMPLE),
                           np.repeat(norm.mean[rms], DOWNSAMPLE)])  # fmt: skip
    std = np.concatenate([norm.std, np.repeat(norm.std[on], DOWNSAMPLE),
                          np.repeat(norm.std[rms], DOWNSAMPLE)])  # fmt: skip
    return ((np.asarray(steps, np.float32) - mean) / std).astype(np.float32)


def add_energy(steps: np.ndarray, tau_s: float, start: float = 0.0) -> np.ndarray:
    """Normalized steps (n, AUDIO_TOKEN_DIM) with the energy column appended: the step's
    normalized loudness (its pooled rms_db) averaged causally, exponentially with time
    constant `tau_s`, from `start` before the first step (0: the corpus mean)."""
    from scipy.signal import lfilter

    x = np.asarray(steps, np.float32)
    loud = x[:, FEATURE_SLICES["rms_db"].start].astype(np.float64)
    alpha = 1.0 - math.exp(-DOWNSAMPLE / FPS / tau_s)
    # e_t = e_(t-1) + alpha (x_t - e_(t-1)), from e_(-1) = start
    energy, _ = lfilter([alpha], [1.0, alpha - 1.0], loud, zi=[(1.0 - alpha) * float(start)])
    return np.concatenate([x, energy[:, None].astype(np.float32)], axis=1)


def pad_future(steps: np.ndarray, lookahead: int) -> np.ndarray:
    """Steps (n, A) followed by `lookahead` copies of the last (none when n is 0)."""
    if lookahead <= 0 or len(steps) == 0:
        return steps
    return np.concatenate([steps, np.repeat(steps[-1:], lookahead, 0)])


# ----------------------------------------------------------------------------- network


class Block(nn.Module):
    """GPT-2 block: pre-norm causal self-attention and MLP, both residual."""

    def __init__(self, cfg: GPTConfig):
        super().__init__()
        d = cfg.width
        self.heads = cfg.heads
        self.ln1 = nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ln2 = nn.LayerNorm(d)
        hid = cfg.mlp_ratio * d
        self.mlp = nn.Sequential(nn.Linear(d, hid), nn.GELU(approximate="tanh"), nn.Linear(hid, d))
        self.drop = nn.Dropout(cfg.dropout)
        self.p_attn = cfg.dropout

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        b, t, d = x.shape
        q, k, v = self.qkv(self.ln1(x)).split(d, dim=2)
        shape = (b, t, self.heads, d // self.heads)
        return (q.view(shape).transpose(1, 2), k.view(shape).transpose(1, 2),
                v.view(shape).transpose(1, 2))  # fmt: skip

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (B, T, D) -> (y, keys, values); keys/values rebuild the generation cache."""
        b, t, d = x.shape
        q, k, v = self._split(x)
        a = F.scaled_dot_product_attention(q, k, v, is_causal=True,
                                           dropout_p=self.p_attn if self.training else 0.0)
        x = x + self.drop(self.proj(a.transpose(1, 2).reshape(b, t, d)))
        x = x + self.drop(self.mlp(self.ln2(x)))
        return x, k, v


class Head(nn.Module):
    """A rank-`rank` ReLU bottleneck, then logits over one codebook.

    No LayerNorm in front: the input (h plus the chosen codes' embeddings) then enters the first
    matrix linearly, so generation computes it for all heads at once and adds one precomputed
    row per chosen code (FastRunner).
    """

    def __init__(self, d: int, rank: int, codes: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d, rank), nn.ReLU(), nn.Linear(rank, codes))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class MotionGPT(nn.Module):
    def __init__(self, cfg: GPTConfig = GPTConfig()):
        super().__init__()
        self.cfg = cfg
        d, k = cfg.width, len(PARTS) * cfg.levels
        self.audio_step = nn.Linear(cfg.audio_dim, cfg.audio_rank)
        self.audio_in = nn.Sequential(nn.Linear((cfg.lookahead + 1) * cfg.audio_rank, d),
                                      nn.GELU(approximate="tanh"), nn.Linear(d, d))  # fmt: skip
        # One table per (part, level), stacked: code c of chain item i is row i * codes + c.
        self.prev_emb = nn.Embedding(k * cfg.codes, d)  # last step's codes, transformer input
        self.cond_emb = nn.Embedding(k * cfg.codes, d)  # this step's chosen codes, head input
        self.start = nn.Parameter(torch.zeros(d))
        self.pos = nn.Parameter(torch.randn(cfg.window, d) * 0.02)
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(d)
        self.heads = nn.ModuleList(Head(d, cfg.head_rank, cfg.codes) for _ in range(k))
        self.register_buffer("offsets", torch.arange(k) * cfg.codes, persistent=False)
        self.apply(self._init)

    @staticmethod
    def _init(m: nn.Module) -> None:
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)

    # -- inputs
    def audio_embed(self, audio: torch.Tensor) -> torch.Tensor:
        """audio (B, T + lookahead, A) -> (B, T, D): step t sees steps t .. t + lookahead."""
        la = self.cfg.lookahead
        p = self.audio_step(audio)
        t = p.shape[1] - la
        return self.audio_in(torch.cat([p[:, j : j + t] for j in range(la + 1)], -1))

    def step_inputs(self, audio: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
        """audio (B, T + lookahead, A), prev codes (B, T, K), -1 = nothing before -> (B, T, D)."""
        valid = prev >= 0
        rows = (prev.clamp(min=0) + self.offsets).long()
        emb = (self.prev_emb(rows) * valid[..., None]).sum(2)
        none = ~valid.any(2, keepdim=True)
        return self.audio_embed(audio) + emb + none * self.start

    def _trunk(self, x: torch.Tensor) -> tuple[torch.Tensor, list]:
        t = x.shape[1]
        if t > self.cfg.window:
            raise GPTError(f"{t} steps exceed the attention window of {self.cfg.window}")
        x = self.drop(x + self.pos[:t])
        kv = []
        for blk in self.blocks:
            x, k, v = blk(x)
            kv.append((k, v))
        return self.ln_f(x), kv

    # -- training
    def forward(self, audio: torch.Tensor, prev: torch.Tensor, codes: torch.Tensor
                ) -> torch.Tensor:  # fmt: skip
        """Teacher-forced logits (B, T, K, codes) from audio (B, T + lookahead, A), prev codes
        (B, T, K) and the step's true codes (B, T, K), which the finer heads are fed."""
        if audio.shape[1] != codes.shape[1] + self.cfg.lookahead:
            raise GPTError(f"{codes.shape[1]} steps need {codes.shape[1] + self.cfg.lookahead} "
                           f"audio steps (lookahead {self.cfg.lookahead}), got {audio.shape[1]}")
        h, _ = self._trunk(self.step_inputs(audio, prev))
        cond = self.cond_emb((codes.clamp(min=0) + self.offsets).long())  # (B, T, K, D)
        # Head i sees h plus the embeddings of chain items 0..i-1 of the same step.
        before = torch.cumsum(cond, 2) - cond
        return torch.stack([head(h + before[:, :, i]) for i, head in enumerate(self.heads)], 2)


# ----------------------------------------------------------------------------- fast generation
#
# At batch one a token step is ~60 tiny matrix-vector products, where torch's per-call overhead
# costs more than the arithmetic (measured: 11 ms a step, 7x real time on a loaded core). The
# step therefore runs in numpy on a copy of the weights, and so does the cache rebuild when the
# window slides (one batched pass every `window - keep` steps). tests/gesture/test_motion_gpt.py checks
# that both give the torch model's logits.


def _norm(x: np.ndarray) -> np.ndarray:
    """LayerNorm of a vector without its gain and bias (those are folded into the next matrix)."""
    # float(x.sum()) / n, not x.mean(): numpy's mean wrapper cost 10 of this function's 18 us.
    xc = x - float(x.sum()) / len(x)
    return xc * (1.0 / math.sqrt(float(xc @ xc) / len(xc) + 1e-5))  # python float: stays float32


def _norm_rows(x: np.ndarray) -> np.ndarray:
    """_norm of each row of a matrix."""
    xc = x - x.mean(1, keepdims=True)
    return xc / np.sqrt((xc * xc).mean(1, keepdims=True) + np.float32(1e-5))


def _gelu2(x: np.ndarray) -> np.ndarray:
    """Twice the tanh-form GELU of the torch model (the 0.5 is folded into the next matrix)."""
    t = x * x
    t *= 0.7978845608028654 * 0.044715
    t += 0.7978845608028654
    t *= x
    np.tanh(t, out=t)
    t += 1.0
    t *= x
    return t


@dataclass
class GenState:
    """Everything generation carries from one step to the next (and across stream pieces)."""

    inputs: list[np.ndarray]  # step inputs (D,) of the steps in the cache, oldest first
    keys: np.ndarray  # (layers, heads, dh, window)
    values: np.ndarray
    prev: np.ndarray  # (K,) codes of the last step, -1 before the first
    rng: np.random.Generator
    # Guided generation: the same codes read with the null audio (the unconditional pass).
    unconditional: GenState | None = None


class FastRunner:
    """Numpy token-step generation for one MotionGPT (weights copied at construction).

    Matrices are stored transposed and contiguous (x @ W), and every LayerNorm's gain and bias
    are folded into the matrix that follows it: fewer numpy calls per step.
    """

    def __init__(self, model: MotionGPT):
        self.model = model.eval()
        self.cfg = model.cfg
        w = {k: v.detach().cpu().numpy().astype(np.float64) for k, v in model.state_dict().items()}
        f32 = lambda a: np.ascontiguousarray(a, np.float32)  # noqa: E731

        def folded(ln: str, lin: str, scale: np.ndarray | float = 1.0
                   ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
            g, b = w[ln + ".weight"], w[ln + ".bias"]
            m = w[lin + ".weight"].T * scale  # (in, out)
            return f32(g[:, None] * m), f32((b @ m + w[lin + ".bias"] * scale))

        def after_gelu(lin: str) -> np.ndarray:  # _gelu2 returns twice the GELU
            return f32(0.5 * w[lin + ".weight"].T)

        d = self.cfg.width
        # The attention's 1/sqrt(dh) is folded into the query columns.
        q_scale = np.concatenate([np.full(d, 1.0 / math.sqrt(d // self.cfg.heads)), np.ones(2 * d)])
        self.audio = (f32(w["audio_step.weight"].T), f32(w["audio_step.bias"]),
                      f32(w["audio_in.0.weight"].T), f32(w["audio_in.0.bias"]),
                      after_gelu("audio_in.2"), f32(w["audio_in.2.bias"]))  # fmt: skip
        self.prev_emb, self.cond_emb = f32(w["prev_emb.weight"]), f32(w["cond_emb.weight"])
        self.start, self.pos = f32(w["start"]), f32(w["pos"])
        self.blocks = []
        for li in range(self.cfg.layers):
            p = f"blocks.{li}."
            self.blocks.append((*folded(p + "ln1", p + "qkv", q_scale),
                                f32(w[p + "proj.weight"].T), f32(w[p + "proj.bias"]),
                                *folded(p + "ln2", p + "mlp.0"), after_gelu(p + "mlp.2"),
                                f32(w[p + "mlp.2.bias"])))  # fmt: skip
        self.ln_f = (f32(w["ln_f.weight"]), f32(w["ln_f.bias"]))
        k, r = len(model.heads), self.cfg.head_rank
        # All heads' first layers side by side, and for every chain item and code what its
        # embedding adds to them: a chosen code then costs one row addition.
        w1 = np.concatenate([w[f"heads.{i}.net.0.weight"].T for i in range(k)], axis=1)
        self.head_w1, self.head_b1 = f32(w1), f32(np.concatenate(
            [w[f"heads.{i}.net.0.bias"] for i in range(k)]))  # fmt: skip
        cond = w["cond_emb.weight"].reshape(k, self.cfg.codes, -1)
        self.head_add = f32(cond @ w1)  # (K, codes, K * rank)
        self.head_out = [(slice(i * r, (i + 1) * r), f32(w[f"heads.{i}.net.2.weight"].T),
                          f32(w[f"heads.{i}.net.2.bias"])) for i in range(k)]  # fmt: skip
        self.k = k
        self.dh = self.cfg.width // self.cfg.heads
        self.offsets = np.arange(self.k) * self.cfg.codes
        # What the null audio (all-zero normalized features) embeds to: guidance's second pass.
        self.null_audio = self.audio_embedding(np.zeros((1, self.cfg.audio_dim), np.float32))[0]

    def new_state(self, seed: int) -> GenState:
        c = self.cfg
        kshape = (c.layers, c.heads, self.dh, c.window)  # keys transposed: q @ keys directly
        vshape = (c.layers, c.heads, c.window, self.dh)
        return GenState([], np.zeros(kshape, np.float32), np.zeros(vshape, np.float32),
                        np.full(self.k, -1, np.int64), np.random.default_rng(int(seed)))  # fmt: skip

    def audio_embedding(self, audio: np.ndarray) -> np.ndarray:
        """(n, AUDIO_TOKEN_DIM) -> (n, D) for a whole piece at once (it needs no codes); the
        lookahead past the piece's end sees its last step repeated."""
        ws, bs, w1, b1, w2, b2 = self.audio
        la, n = self.cfg.lookahead, len(audio)
        p = pad_future(np.asarray(audio, np.float32), la) @ ws + bs
        x = np.concatenate([p[j : j + n] for j in range(la + 1)], axis=1)
        return _gelu2(x @ w1 + b1) @ w2 + b2

    def step_input(self, x: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """Audio embedding x (D,) of a step plus the previous step's codes."""
        valid = prev >= 0
        if valid.any():
            return x + self.prev_emb[(prev + self.offsets)[valid]].sum(0)
        return x + self.start

    def slide(self, state: GenState) -> None:
        """When the cache is full keep its last `keep` steps, rebuilt from position 0."""
        c = self.cfg
        if len(state.inputs) >= c.window:
            state.inputs = state.inputs[-c.keep :]
            state.keys[:] = 0.0
            state.values[:] = 0.0
            self._rebuild(state, np.stack(state.inputs))

    def _rebuild(self, state: GenState, inputs: np.ndarray) -> None:
        """Keys and values of `inputs` (n, D) at positions 0..n-1: one batched causal pass."""
        c = self.cfg
        n, d = inputs.shape
        heads, dh = c.heads, self.dh
        y = inputs + self.pos[:n]
        mask = np.triu(np.full((n, n), -np.inf, np.float32), 1)
        for li, (wqkv, bqkv, wp, bp, w1, b1, w2, b2) in enumerate(self.blocks):
            qkv = _norm_rows(y) @ wqkv + bqkv
            k = qkv[:, d : 2 * d].reshape(n, heads, dh).transpose(1, 2, 0)  # (H, dh, n)
            v = qkv[:, 2 * d :].reshape(n, heads, dh).transpose(1, 0, 2)  # (H, n, dh)
            state.keys[li, :, :, :n] = k
            state.values[li, :, :n] = v
            if li == c.layers - 1:
                break  # the last block's output is not needed, only its keys and values
            s = qkv[:, :d].reshape(n, heads, dh).transpose(1, 0, 2) @ k + mask  # pre-scaled q
            s -= s.max(-1, keepdims=True)
            np.exp(s, out=s)
            s /= s.sum(-1, keepdims=True)
            y = y + (s @ v).transpose(1, 0, 2).reshape(n, d) @ wp + bp
            y = y + _gelu2(_norm_rows(y) @ w1 + b1) @ w2 + b2

    def hidden(self, state: GenState, x: np.ndarray) -> np.ndarray:
        """Append step input x (D,) to the cache (sliding it when full); returns h (D,)."""
        c = self.cfg
        self.slide(state)
        n = len(state.inputs)
        state.inputs.append(np.asarray(x, np.float32))
        y = x + self.pos[n]
        d, heads, dh = c.width, c.heads, self.dh
        for li, (wqkv, bqkv, wp, bp, w1, b1, w2, b2) in enumerate(self.blocks):
            qkv = _norm(y) @ wqkv + bqkv
            keys, values = state.keys[li], state.values[li]
            keys[:, :, n] = qkv[d : 2 * d].reshape(heads, dh)
            values[:, n] = qkv[2 * d :].reshape(heads, dh)
            s = qkv[:d].reshape(heads, 1, dh) @ keys[:, :, : n + 1]  # (H, 1, n+1), pre-scaled
            s -= s.max(-1, keepdims=True)
            np.exp(s, out=s)
            a = (s @ values[:, : n + 1]) / s.sum(-1, keepdims=True)
            y = y + a.reshape(d) @ wp + bp
            y = y + _gelu2(_norm(y) @ w1 + b1) @ w2 + b2
        return _norm(y) * self.ln_f[0] + self.ln_f[1]

    def head_inputs(self, h: np.ndarray) -> np.ndarray:
        """The first-layer pre-activations of all heads (K * rank,) for hidden state h."""
        return h @ self.head_w1 + self.head_b1

    def chain_temperatures(self, temperature: float | Sequence[float]) -> list[float]:
        """The sampling temperature of each chain item (module function `chain_temperatures`)."""
        return chain_temperatures(self.cfg, temperature)

    def head_logits(self, i: int, u: np.ndarray) -> np.ndarray:
        sl, w2, b2 = self.head_out[i]
        return np.maximum(u[sl], 0.0) @ w2 + b2

    def choose(self, u: np.ndarray, i: int, code: int) -> None:
        """Code `code` of chain item i was chosen: the later heads see its embedding."""
        u += self.head_add[i, code]

    def generate(self, state: GenState, audio: np.ndarray,
                 temperature: float | Sequence[float] = TEMPERATURE,
                 top_k: int = TOP_K, guidance: float = GUIDANCE) -> np.ndarray:  # fmt: skip
        """Pooled, normalized audio (n, cfg.audio_dim) -> codes (n, K); continues `state`.
        `temperature`: one for every level, or one per level (the last repeated).
        `guidance` w != 1: classifier-free guidance, every head's logits taken as
        l_null + w (l_audio - l_null), l_null from a second pass over the same codes with the
        null audio (the model must have been trained with audio dropout)."""
        emb = self.audio_embedding(audio)
        out = np.zeros((len(emb), self.k), np.int64)
        per_item = self.chain_temperatures(temperature)
        guided = guidance != 1.0
        if guided and state.unconditional is None:
            state.unconditional = self.new_state(0)
        for t in range(len(emb)):
            u = self.head_inputs(self.hidden(state, self.step_input(emb[t], state.prev)))
            if guided:
                base = state.unconditional
                un = self.head_inputs(self.hidden(base, self.step_input(self.null_audio,
                                                                        state.prev)))
            draws = state.rng.random(self.k)
            for i in range(self.k):  # along the chain: each head sees the codes chosen before
                logits = self.head_logits(i, u)
                if guided:
                    plain = self.head_logits(i, un)
                    logits = plain + guidance * (logits - plain)
                code = sample_logits(logits, per_item[i], top_k, draws[i])
                out[t, i] = code
                self.choose(u, i, code)
                if guided:
                    self.choose(un, i, code)
            state.prev = out[t].copy()
        return out


def chain_temperatures(cfg: GPTConfig, temperature: float | Sequence[float]) -> list[float]:
    """The sampling temperature of each chain item, from one or one per level (the last
    repeated)."""
    if np.ndim(temperature) == 0:
        return [float(temperature)] * len(cfg.chain)
    per_level = [float(x) for x in temperature]
    if not per_level:
        raise GPTError("need at least one temperature")
    return [per_level[min(level, len(per_level) - 1)] for _, level in cfg.chain]


def sample_logits(logits: np.ndarray, temperature: float, top_k: int, draw: float) -> int:
    """One code: greedy at temperature 0, else softmax(logits / temperature) over the top k,
    picked by inverting its cumulative sum at the uniform `draw` in [0, 1)."""
    if temperature <= 0:
        return int(np.argmax(logits))
    n = len(logits)
    srt = np.sort(logits)  # cheaper than argpartition at 512 codes
    e = logits - srt[-1]
    e *= 1.0 / temperature
    np.exp(e, out=e)
    if 0 < top_k < n:
        e[logits < srt[n - top_k]] = 0.0
    cum = np.cumsum(e)
    # side="right": the first code whose cumulative mass exceeds the draw, never a zeroed one.
    return int(cum.searchsorted(draw * float(cum[-1]), side="right"))


# ----------------------------------------------------------------------------- files


def tokenizer_hash(tok: MotionTokenizer) -> str:
    """sha256 (16 hex) over the tokenizer's weights and normalizer: which RVQ a GPT speaks."""
    h = hashlib.sha256()
    for name, t in sorted(tok.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    for part in PARTS:
        h.update(np.ascontiguousarray(tok.normalizer.mean[part], np.float32).tobytes())
        h.update(np.ascontiguousarray(tok.normalizer.std[part], np.float32).tobytes())
    return h.hexdigest()[:16]


def save_gpt(model: MotionGPT, audio_norm: FeatureNormalizer, path: str | Path,
             meta: dict) -> Path:  # fmt: skip
    tensors = dict(model.state_dict())
    tensors["audio_norm.mean"] = torch.from_numpy(np.asarray(audio_norm.mean, np.float32))
    tensors["audio_norm.std"] = torch.from_numpy(np.asarray(audio_norm.std, np.float32))
    return save_tensors(tensors, path, {"gpt_config": asdict(model.cfg), **meta})


def with_energy(model: MotionGPT, tau_s: float) -> MotionGPT:
    """The same network reading the energy column too, its weights zero: it generates exactly
    as before until trained (a fine-tune's start)."""
    out = MotionGPT(replace(model.cfg, energy_tau_s=tau_s))
    state = dict(model.state_dict())
    w = state["audio_step.weight"]
    if w.shape[1] == AUDIO_TOKEN_DIM:
        state["audio_step.weight"] = torch.cat([w, torch.zeros(w.shape[0], 1)], 1)
    out.load_state_dict(state)
    return out.train(model.training)


def load_gpt(path: str | Path | None = None) -> tuple[MotionGPT, FeatureNormalizer, dict]:
    path = Path(path) if path else CHECKPOINT
    tensors, meta = load_tensors(path, GPTError, "Motion-GPT",
                                 "train one with `g1talk train gpt` or pass --gpt")  # fmt: skip
    try:
        norm = FeatureNormalizer(tensors.pop("audio_norm.mean").numpy(),
                                 tensors.pop("audio_norm.std").numpy(), 0)  # fmt: skip
        model = MotionGPT(GPTConfig(**meta["gpt_config"]))
        model.load_state_dict(tensors)
    except (KeyError, RuntimeError, TypeError) as exc:
        raise GPTError(f"{path} does not match the Motion-GPT network ({exc})") from None
    model.eval()
    return model, norm, meta


class BeatGenerator:
    """The audio-driven beat gesture generator: a Motion-GPT and the tokenizer it speaks."""

    def __init__(self, model: MotionGPT, audio_norm: FeatureNormalizer,
                 tokenizer: MotionTokenizer, meta: dict | None = None):  # fmt: skip
        self.model = model.eval()
        self.runner = FastRunner(self.model)
        self.audio_norm = audio_norm
        self.tokenizer = tokenizer
        self.meta = meta or {}

    @classmethod
    def load(cls, checkpoint: str | Path | None = None,
             tokenizer: MotionTokenizer | None = None) -> BeatGenerator:  # fmt: skip
        """The shipped (or given) checkpoint; refuses a tokenizer it was not trained against."""
        path = Path(checkpoint) if checkpoint else CHECKPOINT
        model, norm, meta = load_gpt(path)
        if tokenizer is None:
            tokenizer, _ = MotionTokenizer.load()
        check_tokenizer(model.cfg, meta, tokenizer, path)
        return cls(model, norm, tokenizer, meta)

    @property
    def levels(self) -> int:
        """Residual levels of codes it predicts (the tokenizer's coarsest ones)."""
        return self.model.cfg.levels

    def stream(self, seed: int = 0, temperature: float | Sequence[float] = TEMPERATURE,
               top_k: int = TOP_K, guidance: float = GUIDANCE) -> BeatStream:  # fmt: skip
        if guidance != 1.0 and not self.meta.get("train_config", {}).get("audio_dropout"):
            raise GPTError("classifier-free guidance needs a Motion-GPT trained with audio "
                           "dropout (`g1talk train gpt --audio-dropout 0.2`); this one was not")
        return BeatStream(self, seed, temperature, top_k, guidance)

    def audio_steps(self, audio_features: np.ndarray, energy: float = 0.0) -> np.ndarray:
        """Raw (T, 440) features -> pooled, normalized (ceil(T/4), cfg.audio_dim); the energy
        column (when the model has one) continues from `energy`."""
        steps = normalize_steps(pool_audio(audio_features), self.audio_norm)
        tau = self.model.cfg.energy_tau_s
        return add_energy(steps, tau, energy) if tau > 0 else steps


def check_tokenizer(cfg: GPTConfig, meta: dict, tok: MotionTokenizer, path: Path) -> None:
    if tok.cfg.levels < cfg.levels or tok.cfg.codes != cfg.codes:
        raise GPTError(f"{path} predicts {cfg.levels} levels x {cfg.codes} codes but the RVQ-VAE "
                       f"has {tok.cfg.levels} x {tok.cfg.codes}; pass the tokenizer it was "
                       "trained with (--rvq) or retrain with `g1talk train gpt`")  # fmt: skip
    want, have = meta.get("rvq_hash"), tokenizer_hash(tok)
    if want != have:
        raise GPTError(f"{path} was trained against RVQ-VAE {want} (step {meta.get('rvq_step')})"
                       f" but the tokenizer is {have}; pass the matching --rvq or retrain with "
                       "`g1talk train gpt`")  # fmt: skip


class BeatStream:
    """Generation that continues across pieces of audio (sentence by sentence)."""

    def __init__(self, generator: BeatGenerator, seed: int = 0,
                 temperature: float | Sequence[float] = TEMPERATURE,
                 top_k: int = TOP_K, guidance: float = GUIDANCE):  # fmt: skip
        self.generator = generator
        self.guidance = float(guidance)
        self.temperature = temperature
        self.top_k = int(top_k)
        self._state = generator.runner.new_state(seed)
        self._energy = 0.0  # the energy column's running average, carried across pieces
        self.codes: dict[str, np.ndarray] = {p: np.zeros((generator.levels, 0), np.int64)
                                             for p in PARTS}  # fmt: skip

    def generate(self, audio_features: np.ndarray) -> dict[str, np.ndarray]:
        """Codes {"body","arms"}: (levels, ceil(T/4)) for the next (T, 440) piece of audio."""
        steps = self.generator.audio_steps(audio_features, self._energy)
        if self.generator.model.cfg.energy_tau_s > 0 and len(steps):
            self._energy = float(steps[-1, -1])
        with one_blas_thread():
            flat = self.generator.runner.generate(self._state, steps, self.temperature,
                                                  self.top_k, self.guidance)  # fmt: skip
        piece = split_parts(flat, self.generator.model.cfg)
        for p in PARTS:
            self.codes[p] = np.concatenate([self.codes[p], piece[p]], axis=1)
        return piece


def one_blas_thread():
    """Limit BLAS to one thread while generating: its threads only spin against each other on
    matrix-vector products this small (measured on the busy 2-core machine: a step took twice
    the wall time and a cache rebuild 14x the CPU time with two OpenBLAS threads)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - scikit-learn (via librosa) brings it
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


def split_parts(flat: np.ndarray, cfg: GPTConfig) -> dict[str, np.ndarray]:
    """Chain-ordered codes (n, K) -> {"body","arms"}: (levels, n)."""
    out = {p: np.zeros((cfg.levels, len(flat)), np.int64) for p in PARTS}
    for i, (p, lv) in enumerate(cfg.chain):
        out[p][lv] = flat[:, i]
    return out


def join_parts(codes: dict[str, np.ndarray], cfg: GPTConfig) -> np.ndarray:
    """{"body","arms"}: (levels, n) -> chain-ordered (n, K)."""
    return np.stack([np.asarray(codes[p])[lv] for p, lv in cfg.chain], axis=1).astype(np.int64)
