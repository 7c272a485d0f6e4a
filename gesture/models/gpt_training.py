"""Training of the Motion-GPT on a g1talk corpus (gesture/corpus/dataset.py), resumable.

Data: every take of the corpus is tokenized once with the RVQ-VAE it is trained against
(`MotionTokenizer.encode`) and its audio features pooled per token step; both are cached under
`runs/gpt_cache/<rvq hash>-<corpus hash>.npz`, so a restart skips the encoding. Training windows
are `window` steps at random places in the training takes (a share of them at a take's start,
where generation starts from nothing); the loss is the mean cross-entropy of the heads (one per part and level) with
the true coarser codes fed to the finer heads (teacher forcing). Validation loss on fixed
windows of the validation split every `eval_every` steps.

Scheduled sampling (`sampled_share` > 0): generation reads its own samples, teacher forcing
only the recorded codes, and a model trained on the recording alone drifts once its context is
its own (scripts/exposure_study.py: on the validation split, codes sampled with the recorded
codes as context score fgd_beats 0.133, free-running generation 0.685). So a share of each
window's previous-step inputs is replaced by codes the model samples itself (at the
generator's per-level temperatures and top-k), in `sampled_passes` parallel passes without
gradient (Duckworth et al. 2019: each pass samples from the inputs the previous one mixed), and
the loss still asks for the recorded codes: the model learns to return from its own mistakes.
The share rises linearly from 0 over the first `sampled_ramp` steps. `init` starts a new run
from another checkpoint's weights (a fine-tune: step 0, fresh optimizer and schedule).

Audio dropout (`audio_dropout` > 0): that share of the windows is trained with the null audio
(all zeros), so the model also learns motion without its audio, which classifier-free guidance
samples against (gesture.models.motion_gpt).

Files next to OUT: OUT (latest, what a restart resumes), OUT.state.safetensors (optimizer),
OUT.best.safetensors (lowest validation loss), OUT.log.jsonl, OUT.png; checkpoint and log at
least every `checkpoint_minutes`.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from control.checkpoint_io import load_tensors, save_tensors
from control.graceful import StopOnSignal
from gesture.audio_features import FeatureNormalizer
from gesture.models.motion_gpt import (
    TEMPERATURE,
    TOP_K,
    GPTConfig,
    GPTError,
    MotionGPT,
    add_energy,
    chain_temperatures,
    join_parts,
    load_gpt,
    normalize_steps,
    pad_future,
    pool_audio,
    save_gpt,
    tokenizer_hash,
    with_energy,
)
from gesture.models.rvq import PARTS, MotionTokenizer

CACHE_DIR = Path("runs/gpt_cache")


@dataclass
class GPTTrainConfig:
    steps: int = 8000
    batch: int = 24
    lr: float = 5e-4
    warmup: int = 200
    weight_decay: float = 0.05
    start_share: float = 0.1  # windows that begin at a take's start
    eval_every: int = 100
    val_windows: int = 64
    seed: int = 0
    checkpoint_minutes: float = 5.0
    max_minutes: float = 0.0  # stop (and save) after this long; 0: run all steps
    sampled_share: float = 0.0  # previous-step inputs replaced by own samples (module docstring)
    sampled_ramp: int = 0  # steps over which that share rises from 0
    sampled_passes: int = 2
    init: str = ""  # start from this checkpoint's weights (a fine-tune), not from scratch
    audio_dropout: float = 0.0  # windows trained without their audio (classifier-free guidance)


@dataclass
class TokenSplit:
    """One split's takes as token steps: codes (n, K) chain-ordered and raw pooled audio."""

    take_ids: list[str]
    codes: list[np.ndarray]
    audio: list[np.ndarray]

    @property
    def steps(self) -> int:
        return int(sum(len(c) for c in self.codes))


@dataclass
class TokenData:
    splits: dict[str, TokenSplit]
    audio_norm: FeatureNormalizer
    rvq_hash: str
    data_hash: str


def tokenize_corpus(corpus, tok: MotionTokenizer, cfg: GPTConfig,
                    cache_dir: Path | None = CACHE_DIR) -> TokenData:  # fmt: skip
    """All splits of a corpus as token steps, from the cache when it holds this RVQ and corpus."""
    rvq_hash = tokenizer_hash(tok)
    name = f"{rvq_hash}-{corpus.data_hash[:16]}-L{cfg.levels}.npz"
    file = None if cache_dir is None else Path(cache_dir) / name
    if file is not None and file.is_file():
        return _read_cache(file, rvq_hash, corpus.data_hash)
    splits = {}
    for split in ("train", "validation", "test"):
        ids, codes, audio = [], [], []
        for take_id in corpus.take_ids(split):
            take = corpus.take(take_id)
            c = join_parts(tok.encode(take.motion), cfg)
            a = pool_audio(take.audio)
            n = min(len(c), len(a))
            if n < 2:
                continue
            ids.append(take_id)
            codes.append(c[:n])
            audio.append(a[:n])
        splits[split] = TokenSplit(ids, codes, audio)
    data = TokenData(splits, corpus.fit_normalizer("train"), rvq_hash, corpus.data_hash)
    if file is not None:
        _write_cache(file, data)
    return data


def _write_cache(file: Path, data: TokenData) -> None:
    arrays = {"norm_mean": data.audio_norm.mean, "norm_std": data.audio_norm.std,
              "norm_count": np.int64(data.audio_norm.count)}  # fmt: skip
    for split, s in data.splits.items():
        arrays[f"{split}/ids"] = np.array(s.take_ids, dtype=str)
        for k, (c, a) in enumerate(zip(s.codes, s.audio)):
            arrays[f"{split}/{k}/codes"] = c
            arrays[f"{split}/{k}/audio"] = a
    file.parent.mkdir(parents=True, exist_ok=True)
    tmp = file.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(file)  # never leave half a cache behind


def _read_cache(file: Path, rvq_hash: str, data_hash: str) -> TokenData:
    with np.load(file, allow_pickle=False) as z:
        splits = {}
        for split in ("train", "validation", "test"):
            ids = [str(x) for x in z[f"{split}/ids"]]
            splits[split] = TokenSplit(ids, [z[f"{split}/{k}/codes"] for k in range(len(ids))],
                                       [z[f"{split}/{k}/audio"] for k in range(len(ids))])  # fmt: skip
        norm = FeatureNormalizer(z["norm_mean"], z["norm_std"], int(z["norm_count"]))
    return TokenData(splits, norm, rvq_hash, data_hash)


class WindowSampler:
    """Random training windows: audio (B, T + lookahead, A), previous codes (B, T, K), target
    codes (B, T, K)."""

    def __init__(self, split: TokenSplit, norm: FeatureNormalizer, window: int, seed: int,
                 start_share: float = 0.1, lookahead: int = 0,
                 energy_tau_s: float = 0.0):  # fmt: skip
        if not split.codes:
            raise GPTError("no training take has at least two token steps")
        self.codes = split.codes
        self.lookahead = lookahead
        # A take's end looks ahead into its last step repeated, as a stream piece's end does.
        steps = [normalize_steps(a, norm) for a in split.audio]
        if energy_tau_s > 0:  # over the whole take, as a stream computes it from its start
            steps = [add_energy(a, energy_tau_s) for a in steps]
        self.audio = [pad_future(a, lookahead) for a in steps]
        self.window = min(window, max(len(c) for c in self.codes))
        self.start_share = start_share
        lengths = np.array([len(c) for c in self.codes], float)
        self.p = lengths / lengths.sum()
        self.rng = np.random.default_rng(seed)

    def window_at(self, k: int, s: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, a = self.codes[k], self.audio[k]
        w, n, la = self.window, min(self.window, len(c) - s), self.lookahead
        audio = np.zeros((w + la, a.shape[1]), np.float32)
        prev = np.full((w, c.shape[1]), -1, np.int64)
        target = np.full((w, c.shape[1]), -100, np.int64)  # -100: padding, ignored by the loss
        audio[: n + la] = a[s : s + n + la]
        target[:n] = c[s : s + n]
        prev[1:n] = c[s : s + n - 1]
        if s > 0:
            prev[0] = c[s - 1]
        return audio, prev, target

    def batch(self, n: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        rows = []
        for k in self.rng.choice(len(self.codes), size=n, p=self.p):
            last = max(0, len(self.codes[k]) - self.window)
            s = 0 if self.rng.random() < self.start_share else int(self.rng.integers(0, last + 1))
            rows.append(self.window_at(k, s))
        return tuple(torch.from_numpy(np.stack(x)) for x in zip(*rows))  # type: ignore[return-value]

    def fixed(self, count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None:
        """Up to `count` evenly spread windows (validation)."""
        rows = []
        for k, c in enumerate(self.codes):
            for s in range(0, max(1, len(c) - self.window + 1), self.window):
                rows.append(self.window_at(k, s))
        if not rows:
            return None
        pick = np.linspace(0, len(rows) - 1, min(count, len(rows))).round().astype(int)
        return tuple(torch.from_numpy(np.stack([rows[i][j] for i in pick])) for j in range(3))  # type: ignore[return-value]


def head_losses(logits: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean cross-entropy over heads, per-head cross-entropy (K,)) ignoring padding."""
    b, t, k, c = logits.shape
    ce = F.cross_entropy(logits.reshape(-1, c), target.reshape(-1), ignore_index=-100,
                         reduction="none").view(b, t, k)  # fmt: skip
    valid = (target >= 0).float()
    per_head = (ce * valid).sum((0, 1)) / valid.sum((0, 1)).clamp(min=1)
    return per_head.mean(), per_head


def data_levels(data: TokenData) -> int | None:
    """Residual levels per part in tokenized data (None when it holds no take)."""
    for split in data.splits.values():
        if split.codes:
            return split.codes[0].shape[1] // len(PARTS)
    return None


def train_gpt(data: TokenData, out: Path, tok_meta: dict, cfg: GPTTrainConfig = GPTTrainConfig(),
              model_cfg: GPTConfig = GPTConfig(), progress=None, sources: str = ""
              ) -> MotionGPT:  # fmt: skip
    """Train (or resume from OUT) a Motion-GPT on tokenized data; returns the model."""
    torch.manual_seed(cfg.seed)
    out = Path(out)
    log_path = out.with_suffix(".log.jsonl")
    state_path = out.with_suffix(".state.safetensors")
    best_path = out.with_suffix(".best.safetensors")
    step, best = 0, float("inf")
    if out.is_file():
        model, meta = _load_compatible(out, data, "use a new -o")
        step, best = int(meta.get("step", 0)), float(meta.get("best_val", float("inf")))
        _trim_log(log_path, step)
    elif cfg.init:
        model, _ = _load_compatible(Path(cfg.init), data, "tokenize the data as it was")
        if model_cfg.energy_tau_s > 0 and model.cfg.energy_tau_s != model_cfg.energy_tau_s:
            model = with_energy(model, model_cfg.energy_tau_s)
    else:
        model = MotionGPT(model_cfg)
    model.train()
    sampler = OwnSamples(model, cfg, np.random.default_rng(cfg.seed + 7 + step))
    batch_rng = np.random.default_rng(cfg.seed + 11 + step)
    opt = torch.optim.AdamW(_param_groups(model, cfg.weight_decay), lr=cfg.lr, betas=(0.9, 0.95))
    if step and state_path.is_file():
        _load_optimizer(opt, state_path)
    la = model.cfg.lookahead
    train = WindowSampler(data.splits["train"], data.audio_norm, model.cfg.window,
                          cfg.seed + step, cfg.start_share, la, model.cfg.energy_tau_s)  # fmt: skip
    val_split = data.splits.get("validation")
    val = (WindowSampler(val_split, data.audio_norm, model.cfg.window, 0, lookahead=la,
                         energy_tau_s=model.cfg.energy_tau_s)
           .fixed(cfg.val_windows) if val_split is not None and val_split.codes else None)  # fmt: skip
    meta = {"rvq_hash": data.rvq_hash, "rvq_step": tok_meta.get("step"),
            "data_hash": data.data_hash, "data": sources, "train_config": asdict(cfg),
            "train_steps": data.splits["train"].steps}  # fmt: skip
    t_start = last_save = time.time()
    out.parent.mkdir(parents=True, exist_ok=True)
    names = [f"{p}{lv}" for p, lv in model.cfg.chain]
    with log_path.open("a") as log, StopOnSignal() as stop:
        while step < cfg.steps:
            lr = _lr(cfg, step)
            for g in opt.param_groups:
                g["lr"] = lr
            audio, prev, target = train.batch(cfg.batch)
            prev = sampler.mix(audio, prev, target, step)
            audio = drop_audio(audio, cfg.audio_dropout, batch_rng)
            loss, per_head = head_losses(model(audio, prev, target), target)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            step += 1
            rec = {"step": step, "lr": lr, "loss": float(loss.detach()),
                   **{f"ce_{n}": round(float(v), 4) for n, v in zip(names, per_head.detach())}}  # fmt: skip
            if val is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
                rec["val_loss"] = evaluate_loss(model, val)
                if rec["val_loss"] < best:
                    best = rec["val_loss"]
                    save_gpt(model, data.audio_norm, best_path, {**meta, "step": step,
                                                                 "best_val": best})  # fmt: skip
            if progress is not None:
                progress(rec)
            out_of_time = cfg.max_minutes > 0 and time.time() - t_start > 60 * cfg.max_minutes
            final_step = out_of_time or stop.requested
            if step % 10 == 0 or "val_loss" in rec or step == cfg.steps or final_step:
                log.write(json.dumps(rec) + "\n")
                log.flush()
            due = time.time() - last_save > 60 * cfg.checkpoint_minutes
            if due or step == cfg.steps or final_step:
                save_gpt(model, data.audio_norm, out, {**meta, "step": step, "best_val": best})
                _save_optimizer(opt, state_path)
                last_save = time.time()
            if final_step:
                break
    plot_gpt_log(log_path, out.with_suffix(".png"))
    stop.raise_if_requested()
    model.eval()
    return model


def drop_audio(audio: torch.Tensor, share: float, rng: np.random.Generator) -> torch.Tensor:
    """`audio` (B, T, A) with a `share` of its windows replaced by the null audio (all zeros:
    the normalized features' mean), which the unconditional pass of classifier-free guidance
    reads (gesture.models.motion_gpt)."""
    if share <= 0:
        return audio
    keep = torch.from_numpy(rng.random(audio.shape[0]) >= share).to(audio.dtype)
    return audio * keep[:, None, None]


def _load_compatible(path: Path, data: TokenData, fix: str) -> tuple[MotionGPT, dict]:
    """A checkpoint's model and metadata, refused unless it speaks the data's tokenizer and
    levels; the data takes the checkpoint's audio normalizer."""
    model, norm, meta = load_gpt(path)
    if meta.get("rvq_hash") != data.rvq_hash:
        raise GPTError(f"{path} was trained against RVQ-VAE {meta.get('rvq_hash')}, this data "
                       f"is tokenized by {data.rvq_hash}; {fix}")  # fmt: skip
    given = data_levels(data)
    if given is not None and given != model.cfg.levels:
        raise GPTError(f"{path} predicts {model.cfg.levels} levels but the data is tokenized "
                       f"to {given}; pass its --levels or {fix}")  # fmt: skip
    data.audio_norm = norm
    return model, meta


class OwnSamples:
    """Scheduled sampling (module docstring): previous-step inputs partly replaced by the
    model's own samples."""

    def __init__(self, model: MotionGPT, cfg: GPTTrainConfig, rng: np.random.Generator):
        self.model, self.cfg, self.rng = model, cfg, rng
        temps = chain_temperatures(model.cfg, TEMPERATURE)
        self.temperature = torch.tensor(temps, dtype=torch.float32)[None, None, :, None]

    def share(self, step: int) -> float:
        ramp = self.cfg.sampled_ramp
        return self.cfg.sampled_share * (min(1.0, step / ramp) if ramp > 0 else 1.0)

    @torch.no_grad()
    def sample(self, audio: torch.Tensor, prev: torch.Tensor, target: torch.Tensor
               ) -> torch.Tensor:  # fmt: skip
        """(B, T, K) codes drawn from the model's logits given these inputs."""
        was = self.model.training
        self.model.eval()
        try:
            logits = self.model(audio, prev, target.clamp(min=0)) / self.temperature
        finally:
            self.model.train(was)
        # Among the top k by the Gumbel-max trick: 3 x faster than softmax and multinomial.
        values, index = logits.topk(min(TOP_K, logits.shape[-1]), dim=-1)
        gen = torch.Generator().manual_seed(int(self.rng.integers(2**31)))
        u = torch.rand(values.shape, generator=gen).clamp_(1e-9, 1.0 - 1e-9)
        choice = (values - torch.log(-torch.log(u))).argmax(-1, keepdim=True)
        return index.gather(-1, choice)[..., 0]

    def mix(self, audio: torch.Tensor, prev: torch.Tensor, target: torch.Tensor,
            step: int) -> torch.Tensor:  # fmt: skip
        """`prev` with a share of its steps (those that follow a step of the window) replaced
        by the step before's own sample."""
        share = self.share(step)
        if share <= 0:
            return prev
        b, t, _ = prev.shape
        pick = torch.from_numpy(self.rng.random((b, t)) < share)
        pick[:, 0] = False  # the window's first input follows no step of the window
        pick &= (prev >= 0).all(-1) & (target >= 0).all(-1)
        mixed = prev
        for _ in range(max(1, self.cfg.sampled_passes)):
            drawn = self.sample(audio, mixed, target)
            shifted = torch.cat([drawn[:, :1], drawn[:, :-1]], 1)  # step t reads sample t-1
            mixed = torch.where(pick[..., None], shifted, prev)
        return mixed


@torch.no_grad()
def evaluate_loss(model: MotionGPT, windows) -> float:
    was = model.training
    model.eval()
    try:
        loss, _ = head_losses(model(*windows[:2], windows[2]), windows[2])
        return round(float(loss), 4)
    finally:
        model.train(was)


def _lr(cfg: GPTTrainConfig, step: int) -> float:
    if step < cfg.warmup:
        return cfg.lr * (step + 1) / cfg.warmup
    frac = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
    return float(cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(1.0, frac)))))


def _param_groups(model: MotionGPT, weight_decay: float) -> list[dict]:
    # Weight decay on matrices only: norms, biases and positions are not shrunk.
    decay = [p for n, p in model.named_parameters() if p.dim() >= 2 and n != "pos"]
    rest = [p for n, p in model.named_parameters() if p.dim() < 2 or n == "pos"]
    return [{"params": decay, "weight_decay": weight_decay}, {"params": rest, "weight_decay": 0.0}]


def _save_optimizer(opt: torch.optim.Optimizer, path: Path) -> None:
    """AdamW moments as safetensors (no pickle), keyed by parameter index."""
    tensors = {}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            tensors[f"{i}.{k}"] = v if torch.is_tensor(v) else torch.tensor(float(v))
    tensors["rng.torch"] = torch.get_rng_state()  # a resumed run draws what it would have drawn
    save_tensors(tensors, path, {"kind": "adamw state"})
    path.with_suffix(".json").unlink(missing_ok=True)  # the moments need no readable twin


def _load_optimizer(opt: torch.optim.Optimizer, path: Path) -> None:
    tensors, _ = load_tensors(path, GPTError, "optimizer state", "delete it to start afresh")
    sd = opt.state_dict()
    state: dict[int, dict] = {}
    rng = tensors.pop("rng.torch", None)
    if rng is not None:
        torch.set_rng_state(rng)
    for key, v in tensors.items():
        i, k = key.split(".", 1)
        state.setdefault(int(i), {})[k] = v
    sd["state"] = state
    try:
        opt.load_state_dict(sd)
    except (ValueError, KeyError) as exc:
        raise GPTError(f"{path} does not fit this model ({exc}); delete it to start afresh") from None


def _trim_log(log_path: Path, step: int) -> None:
    """Drop log rows past the checkpoint a resume starts from (they will be trained again)."""
    if not log_path.is_file():
        return
    rows = [x for x in log_path.read_text().splitlines() if x and json.loads(x)["step"] <= step]
    log_path.write_text("".join(r + "\n" for r in rows))


def plot_gpt_log(log_path: Path, out: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(x) for x in Path(log_path).read_text().splitlines() if x]
    if not rows:
        return None
    fig, ax = plt.subplots(1, 2, figsize=(11, 3.8))
    ax[0].plot([r["step"] for r in rows], [r["loss"] for r in rows], lw=0.8, label="train")
    val = [r for r in rows if "val_loss" in r]
    if val:
        ax[0].plot([r["step"] for r in val], [r["val_loss"] for r in val], "o-", ms=2,
                   label="validation")  # fmt: skip
    heads = len([k for k in rows[-1] if k.startswith("ce_")])
    ax[0].set_title(f"cross-entropy, mean of the {heads} heads")
    for key in [k for k in rows[-1] if k.startswith("ce_")]:
        ax[1].plot([r["step"] for r in rows], [r[key] for r in rows], lw=0.8, label=key[3:])
    ax[1].set_title("train cross-entropy per head (part, level)")
    for a in ax:
        a.set_xlabel("step")
        a.legend(fontsize=7)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
