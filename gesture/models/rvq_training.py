"""Training and evaluation of the RVQ-VAE motion tokenizer.

Data: any G1Motion clips — the built-in gesture library, the real G1 Moves motions (CC BY 4.0,
bundled, or a directory you give), a g1talk corpus directory, retargeted BVH. Random windows of `window` frames; per-part feature normalizer fitted on the training
data. Held out for the benchmark: every fifth G1 Moves file (the same split as the tracker).
Checkpoint (safetensors + JSON with config, data hash, step) and a JSONL log at least every
`checkpoint_minutes`; resumes from them.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from control.checkpoint_io import load_state, restore_rng, rng_state, save_state
from control.graceful import StopOnSignal
from control.motion import REFERENCE_FPS, G1Motion
from control.motion.g1_moves import G1MovesSet
from gesture.models.rvq import (
    PARTS,
    MotionTokenizer,
    Normalizer,
    RVQConfig,
    RVQError,
    joint_columns,
    motion_features,
    reconstruction_losses,
)


@dataclass
class RVQTrainConfig:
    steps: int = 6000
    batch: int = 32
    window: int = 64  # frames (1.28 s)
    lr: float = 1e-3
    w_vel: float = 2.0
    w_acc: float = 1.0
    vel_beta: float = 0.05  # gesture.models.rvq.reconstruction_losses
    seed: int = 0
    checkpoint_minutes: float = 5.0
    mirror: bool = True  # half the windows left-right mirrored
    # Each motion is also seen played faster and slower (time-warped, then resampled to
    # 50 fps), so held-out moves at tempos the training clips lack still land near codes.
    speeds: tuple[float, ...] = (0.75, 1.33)
    # Std (rad) of a constant offset added to every joint of a window: held-out real moves
    # reach poses the training clips never hold (M_Move8's left hip roll is outside the
    # training clips' 0.5-99.5 % range for 38 % of its frames), and the codes must cover them.
    # 0.05 rad: 0.1 lowered held-out error as much but left the corpus's standing robot a few
    # coarse codes (its 4-level error 0.031 rad against 0.018).
    pose_jitter: float = 0.05


def motion_sources(moves: G1MovesSet, held_out: bool) -> list[G1Motion]:
    """G1 Moves clips of one split (every fifth file by sorted name is held out)."""
    return [moves.load(i).resample(REFERENCE_FPS) for i in range(len(moves))
            if (i % 5 == 2) == held_out]  # fmt: skip


def data_hash(motions: list[G1Motion]) -> str:
    h = hashlib.sha256()
    for m in motions:
        h.update(np.ascontiguousarray(m.joint_pos, dtype=np.float32).tobytes())
    return h.hexdigest()[:16]


class WindowSampler:
    """Random training windows; `weights` scales how often each motion's frames are drawn.

    With `mirror`, half the windows come from the left-right mirror of their motion, so the
    tokenizer sees both-handed versions of every gesture and dance move.
    """

    def __init__(self, motions: list[G1Motion], window: int, normalizer: Normalizer, seed: int,
                 weights: list[float] | None = None, mirror: bool = False,
                 speeds: tuple[float, ...] = (), pose_jitter: float = 0.0):  # fmt: skip
        self.window = window
        self.mirror = mirror
        # The offset in normalized units, per feature column (zero outside joint angles).
        self.jitter = ({p: pose_jitter * joint_columns(p) / normalizer.std[p] for p in PARTS}
                       if pose_jitter > 0 else None)  # fmt: skip
        self.rng = np.random.default_rng(seed)
        weights = [1.0] * len(motions) if weights is None else list(weights)
        if len(weights) != len(motions):
            raise ValueError(f"{len(weights)} weights for {len(motions)} motions")
        if speeds:
            # A speed variant draws with its motion's per-frame weight (its share grows with it).
            variants = [(time_warped(m, v), w) for m, w in zip(motions, weights) for v in speeds]
            motions = list(motions) + [m for m, _ in variants]
            weights = list(weights) + [w for _, w in variants]
        kept = [(m, w) for m, w in zip(motions, weights) if m.num_frames >= window]
        if not kept:
            raise ValueError(f"no training motion is at least {window} frames long")

        def normed(m: G1Motion) -> dict[str, np.ndarray]:
            f = motion_features(m)
            return {p: normalizer.norm(p, f[p]) for p in PARTS}

        self.feats = [normed(m) for m, _ in kept]
        self.mirrored = [normed(m.mirrored()) for m, _ in kept] if mirror else []
        mass = np.array([len(f["body"]) * w for f, (_, w) in zip(self.feats, kept)], float)
        self.p = mass / mass.sum()

    def batch(self, n: int) -> dict[str, torch.Tensor]:
        out = {p: [] for p in PARTS}
        for k in self.rng.choice(len(self.feats), size=n, p=self.p):
            flip = self.mirror and self.rng.random() < 0.5
            f = self.mirrored[k] if flip else self.feats[k]
            s = self.rng.integers(0, len(f["body"]) - self.window + 1)
            for p in PARTS:
                w = f[p][s : s + self.window]
                if self.jitter is not None:
                    w = w + self.jitter[p] * self.rng.normal(size=self.jitter[p].shape)
                out[p].append(w.T)
        return {p: torch.from_numpy(np.stack(v).astype(np.float32)) for p, v in out.items()}


def time_warped(m: G1Motion, speed: float) -> G1Motion:
    """`m` played `speed` times as fast, at its own frame rate (root velocities scale too)."""
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed must be finite and > 0, got {speed}")
    fast = G1Motion(m.fps * speed, m.root_pos, m.root_quat, m.joint_pos, source=m.source)
    return fast.resample(m.fps)


def share_weights(groups: list[tuple[list[G1Motion], float]]) -> tuple[list[G1Motion], list[float]]:
    """Flatten groups of motions so each group gets its share of the training windows.

    Within a group, motions are drawn in proportion to their length; a group's share is
    renormalized over the groups that have any motion. Groups with share 0 are left out.
    """
    used = [(ms, share) for ms, share in groups if ms and share > 0]
    if not used:
        raise ValueError("no group has both motion and a share above 0")
    total_share = sum(share for _, share in used)
    motions, weights = [], []
    for ms, share in used:
        frames = sum(m.num_frames for m in ms)
        motions += ms
        weights += [share / total_share / frames] * len(ms)
    return motions, weights


def fit_normalizer(motions: list[G1Motion], mirror: bool = False) -> Normalizer:
    feats = [motion_features(m) for m in motions]
    feats += [motion_features(m.mirrored()) for m in motions] if mirror else []
    norm = Normalizer()
    for p in PARTS:
        x = np.concatenate([f[p] for f in feats])
        norm.mean[p] = x.mean(0).astype(np.float32)
        norm.std[p] = np.maximum(x.std(0), 1e-3).astype(np.float32)
    return norm


def train_rvq(motions: list[G1Motion], out: Path, cfg: RVQTrainConfig = RVQTrainConfig(),
              model_cfg: RVQConfig = RVQConfig(), progress=None, sources: str = "",
              weights: list[float] | None = None) -> MotionTokenizer:  # fmt: skip
    """Train (or resume) a tokenizer on `motions` (drawn by `weights`); returns the model."""
    torch.manual_seed(cfg.seed)
    out = Path(out)
    log_path = out.with_suffix(".log.jsonl")
    state_path = out.with_suffix(".state.pt")
    step = 0
    if out.is_file():
        model, meta = MotionTokenizer.load(out)
        _check_resume(out, meta, cfg, model_cfg)
        model.train()
        step = int(meta.get("step", 0))
    else:
        model = MotionTokenizer(model_cfg, fit_normalizer(motions, cfg.mirror))
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-4)
    if state_path.is_file() and step:
        state = load_state(state_path)
        opt.load_state_dict(state["optimizer"])
        restore_rng(state.get("rng", {}))  # the sampler re-seeds itself from the step
    sampler = WindowSampler(motions, cfg.window, model.normalizer, cfg.seed + step, weights,
                            cfg.mirror, cfg.speeds, cfg.pose_jitter)
    dhash = data_hash(motions)
    last_save = time.time()
    out.parent.mkdir(parents=True, exist_ok=True)
    with log_path.open("a") as log, StopOnSignal() as stop:
        while step < cfg.steps:
            lr = float(cfg.lr * 0.5 * (1 + np.cos(np.pi * step / cfg.steps)))  # cosine decay
            for g in opt.param_groups:
                g["lr"] = lr
            batch = sampler.batch(cfg.batch)
            loss = torch.zeros(())
            rec = {"step": step + 1, "lr": lr}
            for p in PARTS:
                y, codes, commit = model.parts[p](batch[p])
                terms = reconstruction_losses(batch[p], y, cfg.vel_beta)
                part_loss = (terms["recon"] + cfg.w_vel * terms["vel"] + cfg.w_acc * terms["acc"]
                             + model.cfg.commitment * commit)  # fmt: skip
                loss = loss + part_loss
                rec[f"{p}_recon"] = float(terms["recon"].detach())
                rec[f"{p}_perplexity0"] = perplexity(codes[:, 0], model.cfg.codes)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            step += 1
            rec["loss"] = float(loss.detach())
            if step % 10 == 0 or step == cfg.steps:
                log.write(json.dumps(rec) + "\n")
                log.flush()
            if progress is not None:
                progress(rec)
            due = time.time() - last_save > 60 * cfg.checkpoint_minutes
            if due or step == cfg.steps or stop.requested:
                _save(model, opt, out, state_path, step, cfg, dhash, sources)
                last_save = time.time()
            if stop.requested:
                break
    plot_rvq_log(log_path, out.with_suffix(".png"))
    stop.raise_if_requested()
    model.eval()
    return model


_ARCHITECTURE = ("width", "code_dim", "levels", "codes", "res_blocks")


def _check_resume(out: Path, meta: dict, cfg: RVQTrainConfig, model_cfg: RVQConfig) -> None:
    """Resuming must not silently change the network or what the normalizer was fitted on."""
    saved = meta.get("rvq_config", {})
    changed = [f"{k} {saved.get(k)} -> {getattr(model_cfg, k)}" for k in _ARCHITECTURE
               if saved.get(k, getattr(RVQConfig, k)) != getattr(model_cfg, k)]  # fmt: skip
    # Nor what the windows look like (checkpoints from before a setting existed ran without it).
    saved_train = meta.get("train_config", {})
    for key, absent in (("mirror", False), ("speeds", ()), ("pose_jitter", 0.0)):
        as_saved = type(absent)  # JSON gives lists for tuples
        was, now = as_saved(saved_train.get(key, absent)), as_saved(getattr(cfg, key))
        if was != now:
            changed.append(f"{key} {was} -> {now}")
    if changed:
        raise RVQError(f"{out} was trained with other settings ({'; '.join(changed)}); "
                       "pass those settings to resume it, or another -o to start afresh")  # fmt: skip


def _save(model, opt, out, state_path, step, cfg, dhash, sources) -> None:
    model.save(out, {"step": step, "train_config": asdict(cfg), "data_hash": dhash,
                     "data": sources})  # fmt: skip
    save_state({"optimizer": opt.state_dict(), "rng": rng_state()}, state_path)


def perplexity(codes: torch.Tensor, n: int) -> float:
    counts = torch.bincount(codes.reshape(-1), minlength=n).float()
    p = counts / counts.sum()
    return float(torch.exp(-(p[p > 0] * p[p > 0].log()).sum()))


def plot_rvq_log(log_path: Path, out: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(x) for x in Path(log_path).read_text().splitlines() if x]
    if not rows:
        return None
    steps = [r["step"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    for p in PARTS:
        ax[0].semilogy(steps, [r[f"{p}_recon"] for r in rows], label=p)
        ax[1].plot(steps, [r[f"{p}_perplexity0"] for r in rows], label=p)
    ax[0].set_title("reconstruction loss (normalized features)")
    ax[1].set_title("level-0 codebook perplexity")
    for a in ax:
        a.set_xlabel("step")
        a.legend()
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def evaluate(model: MotionTokenizer, motions: list[G1Motion]) -> dict:
    """Held-out reconstruction RMSE per joint, root height RMSE, code usage, speed."""
    from control.joints import G1_JOINTS

    sq = np.zeros(29)
    root_sq = 0.0
    frames = 0
    counts = {p: np.zeros((model.cfg.levels, model.cfg.codes)) for p in PARTS}
    level_sq = np.zeros((model.cfg.levels, 29))
    t_motion, t_wall = 0.0, 0.0
    per_clip: dict[str, float] = {}
    for k, m in enumerate(motions):
        t0 = time.perf_counter()
        codes = model.encode(m)
        rec = model.decode(codes, frames=m.num_frames, start_pos=m.root_pos[0],
                           start_quat=m.root_quat[0])  # fmt: skip
        t_wall += time.perf_counter() - t0
        t_motion += m.duration
        clip_sq = ((rec.joint_pos - m.joint_pos) ** 2).sum(0)
        sq += clip_sq
        name = Path(m.source).stem if m.source else f"clip {k}"
        name = f"{name} ({k})" if name in per_clip else name
        per_clip[name] = round(float(np.sqrt(clip_sq / m.num_frames).mean()), 5)
        root_sq += float(((rec.root_pos[:, 2] - m.root_pos[:, 2]) ** 2).sum())
        # What a model that speaks only the first k levels gets (not timed).
        for lv in range(1, model.cfg.levels):
            coarse = model.decode(codes, levels=lv, frames=m.num_frames, start_pos=m.root_pos[0],
                                  start_quat=m.root_quat[0])  # fmt: skip
            level_sq[lv - 1] += ((coarse.joint_pos - m.joint_pos) ** 2).sum(0)
        level_sq[-1] += clip_sq
        frames += m.num_frames
        for p in PARTS:
            for lv in range(model.cfg.levels):
                counts[p][lv] += np.bincount(codes[p][lv], minlength=model.cfg.codes)
    rmse = np.sqrt(sq / frames)
    # Each part has its own codebooks: perplexity per part and level, the level's figure is the
    # mean over the parts; a dead code is one of the parts' codes the data never uses.
    ppl_part = {p: [] for p in PARTS}
    dead = []
    for p in PARTS:
        for lv in range(model.cfg.levels):
            c = counts[p][lv]
            q = c / max(c.sum(), 1)
            nz = q[q > 0]
            ppl_part[p].append(float(np.exp(-(nz * np.log(nz)).sum())))
            dead.append(float(np.mean(c == 0)))
    ppl = [float(np.mean([ppl_part[p][lv] for p in PARTS])) for lv in range(model.cfg.levels)]
    return {
        "clips": len(motions),
        "rmse_mean": round(float(rmse.mean()), 5),
        "rmse_per_joint": {n: round(float(v), 5) for n, v in zip(G1_JOINTS, rmse)},
        "rmse_per_clip": per_clip,  # the same mean over joints, clip by clip
        "rmse_by_levels": [round(float(v), 5) for v in np.sqrt(level_sq / frames).mean(1)],
        "root_height_rmse": round(float(np.sqrt(root_sq / frames)), 5),
        "perplexity_per_level": [round(x, 1) for x in ppl],
        "perplexity_per_part": {p: [round(x, 1) for x in ppl_part[p]] for p in PARTS},
        "dead_codes_pct": round(100 * float(np.mean(dead)), 2),
        "rtf": round(t_motion / max(t_wall, 1e-9), 1),
    }
