"""Residual VQ-VAE motion tokenizer for the G1 (the paper's step 1).

Two tokenizers, one per body part, as Semantic Gesticulator separates body and hands:
- body: root height, root linear and angular velocity in the heading frame, legs, waist (22),
- arms: shoulders, elbows, wrists of both arms (14).
Each is a 1-D convolutional encoder/decoder with residual blocks and 4x temporal downsampling
of 50 fps motion (one token per 80 ms per level), and a residual quantizer of `levels` x
`codes` codebooks with EMA updates and dead-code reset. Losses: reconstruction, velocity,
acceleration and commitment. Any length is encoded and decoded in overlapping chunks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from control.checkpoint_io import load_tensors, save_tensors
from control.errors import UserError
from control.joints import ARM_JOINTS, LEG_JOINTS, WAIST_JOINTS
from control.motion import REFERENCE_FPS, G1Motion
from control.motion.rotations import (
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_rotvec,
    rotvec_to_quat,
)

DOWNSAMPLE = 4
PARTS = ("body", "arms")
# The body part's first columns are the root terms (height, heading-frame velocity, yaw rate,
# tilt), the rest are joint angles: legs, then waist.
ROOT_DIM = 1 + 3 + 1 + 2
BODY_DIM = ROOT_DIM + len(LEG_JOINTS) + len(WAIST_JOINTS)
ARMS_DIM = len(ARM_JOINTS)
CHECKPOINT = Path(__file__).parent / "checkpoints" / "rvq.safetensors"


class RVQError(UserError):
    """A tokenizer checkpoint that is missing or does not fit."""


# ----------------------------------------------------------------------------- motion features


def heading_quat(root_quat: np.ndarray) -> np.ndarray:
    """The yaw-only part of root orientations (T,4)."""
    fwd = quat_rotate(root_quat, np.broadcast_to([1.0, 0.0, 0.0], root_quat[..., :3].shape))
    yaw = np.arctan2(fwd[..., 1], fwd[..., 0])
    return np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)


def _yaw(q: np.ndarray) -> np.ndarray:
    fwd = quat_rotate(q, np.broadcast_to([1.0, 0.0, 0.0], q[..., :3].shape))
    return np.arctan2(fwd[..., 1], fwd[..., 0])


def motion_features(m: G1Motion) -> dict[str, np.ndarray]:
    """Per-part feature matrices (T, D) of a 50 fps motion.

    body: root height, root velocity in the heading frame (3), yaw rate, pelvis tilt against
    the heading (rotation vector x, y), legs, waist. Only root *velocities* in the plane are
    kept, so tokens do not depend on where the robot stands or faces; decoding integrates
    them from a start pose.
    """
    if abs(m.fps - REFERENCE_FPS) > 1e-6:
        m = m.resample(REFERENCE_FPS)
    head = heading_quat(m.root_quat)
    inv_head = quat_conj(head)
    v = quat_rotate(inv_head, m.root_lin_vel)
    yaw = np.unwrap(_yaw(m.root_quat))
    yaw_rate = np.gradient(yaw, 1.0 / m.fps) if m.num_frames > 1 else np.zeros(1)
    tilt = quat_to_rotvec(quat_mul(inv_head, m.root_quat))[:, :2]
    body = np.concatenate([m.root_pos[:, 2:3], v, yaw_rate[:, None], tilt,
                           m.joint_pos[:, list(LEG_JOINTS)],
                           m.joint_pos[:, list(WAIST_JOINTS)]], axis=1)  # fmt: skip
    arms = m.joint_pos[:, list(ARM_JOINTS)]
    return {"body": body.astype(np.float32), "arms": arms.astype(np.float32)}


def joint_columns(part: str) -> np.ndarray:
    """1 for the feature columns of `part` that are joint angles, 0 for the root terms."""
    cols = np.ones(BODY_DIM if part == "body" else ARMS_DIM, np.float32)
    if part == "body":
        cols[:ROOT_DIM] = 0.0
    return cols


def features_to_motion(body: np.ndarray, arms: np.ndarray, fps: float = REFERENCE_FPS,
                       start_pos: np.ndarray | None = None,
                       start_quat: np.ndarray | None = None) -> G1Motion:  # fmt: skip
    """Integrate the root velocities back into a trajectory and assemble the G1Motion."""
    body = body.astype(np.float64)
    t, dt = len(body), 1.0 / fps
    start_pos = np.array([0.0, 0.0, body[0, 0]]) if start_pos is None else start_pos
    yaw0 = 0.0 if start_quat is None else float(_yaw(np.asarray(start_quat)[None])[0])
    # Trapezoidal integration of the yaw rate and of the planar velocity.
    yaw = yaw0 + np.concatenate([[0.0], np.cumsum(0.5 * (body[1:, 4] + body[:-1, 4]) * dt)])
    c, s = np.cos(yaw), np.sin(yaw)
    vx = c * body[:, 1] - s * body[:, 2]
    vy = s * body[:, 1] + c * body[:, 2]
    pos = np.zeros((t, 3))
    pos[:, 0] = start_pos[0] + np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1]) * dt)])
    pos[:, 1] = start_pos[1] + np.concatenate([[0.0], np.cumsum(0.5 * (vy[1:] + vy[:-1]) * dt)])
    pos[:, 2] = body[:, 0]
    head = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    tilt = rotvec_to_quat(np.concatenate([body[:, 5:7], np.zeros((t, 1))], axis=1))
    quat = quat_mul(head, tilt)
    q = np.zeros((t, 29))
    q[:, list(LEG_JOINTS)] = body[:, ROOT_DIM : ROOT_DIM + len(LEG_JOINTS)]
    q[:, list(WAIST_JOINTS)] = body[:, ROOT_DIM + len(LEG_JOINTS) :]
    q[:, list(ARM_JOINTS)] = arms
    return G1Motion(fps, pos, quat, q, source="rvq")


# ----------------------------------------------------------------------------- network


@dataclass
class RVQConfig:
    # Width 64 keeps encode+decode above 500 s of motion per second on one thread (128 gave
    # 260). 16-dimensional codes reconstructed held-out G1 Moves as well as 32 did, and the
    # nearest-code search costs a quarter of what 64 cost.
    width: int = 64
    code_dim: int = 16
    # 12 levels: on held-out G1 Moves, 4 levels left 0.055 rad; with speed augmentation 8 left
    # 0.041 and 12 0.034 (and the trainer's pose jitter: 0.027); a Motion-GPT speaks only the
    # coarse ones (GPTConfig).
    levels: int = 12
    codes: int = 512
    res_blocks: int = 2
    ema_decay: float = 0.99
    commitment: float = 0.02
    dead_threshold: float = 0.05  # EMA usage below which a code is reset
    chunk: int = 2048  # frames per chunk for long motions (512 ran 30 % slower, same output)
    overlap: int = 32


class ResBlock(nn.Module):
    def __init__(self, width: int, dilation: int):
        super().__init__()
        self.conv1 = nn.Conv1d(width, width, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(width, width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.gelu(self.conv1(F.gelu(x))))


class Encoder(nn.Module):
    def __init__(self, in_dim: int, cfg: RVQConfig):
        super().__init__()
        w = cfg.width
        layers: list[nn.Module] = [nn.Conv1d(in_dim, w, 3, padding=1)]
        for _ in range(2):  # two stride-2 stages: 4x
            layers.append(nn.Conv1d(w, w, 4, stride=2, padding=1))
            layers += [ResBlock(w, 3**d) for d in range(cfg.res_blocks)]
        layers.append(nn.Conv1d(w, cfg.code_dim, 3, padding=1))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class Decoder(nn.Module):
    def __init__(self, out_dim: int, cfg: RVQConfig):
        super().__init__()
        w = cfg.width
        layers: list[nn.Module] = [nn.Conv1d(cfg.code_dim, w, 3, padding=1)]
        for _ in range(2):
            layers += [ResBlock(w, 3**d) for d in reversed(range(cfg.res_blocks))]
            layers += [nn.Upsample(scale_factor=2, mode="nearest"), nn.Conv1d(w, w, 3, padding=1)]
        layers += [nn.GELU(), nn.Conv1d(w, out_dim, 3, padding=1)]
        self.net = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.net(z)


class ResidualQuantizer(nn.Module):
    """`levels` codebooks, each quantizing what the previous ones left over; EMA updates."""

    def __init__(self, cfg: RVQConfig):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("codebooks", torch.randn(cfg.levels, cfg.codes, cfg.code_dim) * 0.1)
        self.register_buffer("ema_sum", self.codebooks.clone())
        self.register_buffer("ema_count", torch.ones(cfg.levels, cfg.codes))
        self.register_buffer("usage", torch.ones(cfg.levels, cfg.codes))

    def forward(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """z (B, D, T) -> quantized z (straight-through), codes (B, L, T), commitment loss."""
        b, d, t = z.shape
        flat = z.permute(0, 2, 1).reshape(-1, d)
        residual = flat
        quantized = torch.zeros_like(flat)
        codes, commit = [], z.new_zeros(())
        for level in range(self.cfg.levels):
            book = self.codebooks[level]
            idx = self._nearest(residual, book)
            q = book[idx]
            if self.training:
                commit = commit + F.mse_loss(residual, q.detach())
                self._ema_update(level, residual.detach(), idx)
            quantized = quantized + q
            residual = residual - q.detach()
            codes.append(idx.view(b, t))
        out = flat + (quantized - flat).detach()  # straight-through estimator
        return out.view(b, t, d).permute(0, 2, 1), torch.stack(codes, 1), commit

    @staticmethod
    def _nearest(x: torch.Tensor, book: torch.Tensor) -> torch.Tensor:
        # |x - b|^2 without the |x|^2 term, which is the same for every code
        return ((book * book).sum(1)[None] - 2 * x @ book.T).argmin(1)

    @torch.no_grad()
    def _ema_update(self, level: int, x: torch.Tensor, idx: torch.Tensor) -> None:
        cfg = self.cfg
        onehot = F.one_hot(idx, cfg.codes).type(x.dtype)
        count = onehot.sum(0)
        total = onehot.T @ x
        self.ema_count[level].mul_(cfg.ema_decay).add_(count, alpha=1 - cfg.ema_decay)
        self.ema_sum[level].mul_(cfg.ema_decay).add_(total, alpha=1 - cfg.ema_decay)
        n = self.ema_count[level].sum()
        smoothed = (self.ema_count[level] + 1e-5) / (n + cfg.codes * 1e-5) * n
        self.codebooks[level] = self.ema_sum[level] / smoothed[:, None]
        self.usage[level].mul_(cfg.ema_decay).add_(count, alpha=1 - cfg.ema_decay)
        # Dead-code reset: codes nobody uses jump to random current inputs.
        dead = self.usage[level] < cfg.dead_threshold
        if dead.any() and len(x) > 0:
            k = int(dead.sum())
            pick = x[torch.randint(0, len(x), (k,), device=x.device)]
            self.codebooks[level, dead] = pick
            self.ema_sum[level, dead] = pick
            self.ema_count[level, dead] = 1.0
            self.usage[level, dead] = 1.0

    def decode_codes(self, codes: torch.Tensor, levels: int | None = None) -> torch.Tensor:
        """codes (B, L, T) -> z (B, D, T) summing the first `levels` codebooks (default: all
        L levels given; a Motion-GPT may speak only the coarser levels of its tokenizer)."""
        if codes.shape[1] > self.cfg.levels:
            raise RVQError(f"{codes.shape[1]} levels of codes for a {self.cfg.levels}-level "
                           "quantizer")  # fmt: skip
        n = codes.shape[1] if levels is None else min(levels, codes.shape[1])
        z = sum(self.codebooks[lv][codes[:, lv]] for lv in range(n))
        return z.permute(0, 2, 1)


class PartTokenizer(nn.Module):
    def __init__(self, dim: int, cfg: RVQConfig):
        super().__init__()
        self.encoder = Encoder(dim, cfg)
        self.quantizer = ResidualQuantizer(cfg)
        self.decoder = Decoder(dim, cfg)

    def forward(self, x: torch.Tensor):
        z = self.encoder(x)
        zq, codes, commit = self.quantizer(z)
        return self.decoder(zq), codes, commit


@dataclass
class Normalizer:
    mean: dict[str, np.ndarray] = field(default_factory=dict)
    std: dict[str, np.ndarray] = field(default_factory=dict)

    def norm(self, part: str, x: np.ndarray) -> np.ndarray:
        return (x - self.mean[part]) / self.std[part]

    def denorm(self, part: str, x: np.ndarray) -> np.ndarray:
        return x * self.std[part] + self.mean[part]


class MotionTokenizer(nn.Module):
    """Both part tokenizers plus the feature normalizer."""

    def __init__(self, cfg: RVQConfig = RVQConfig(), normalizer: Normalizer | None = None):
        super().__init__()
        self.cfg = cfg
        self.parts = nn.ModuleDict({"body": PartTokenizer(BODY_DIM, cfg),
                                    "arms": PartTokenizer(ARMS_DIM, cfg)})  # fmt: skip
        self.normalizer = normalizer or Normalizer(
            mean={"body": np.zeros(BODY_DIM, np.float32), "arms": np.zeros(ARMS_DIM, np.float32)},
            std={"body": np.ones(BODY_DIM, np.float32), "arms": np.ones(ARMS_DIM, np.float32)},
        )

    # -- chunked inference on whole motions
    @torch.no_grad()
    def encode(self, motion: G1Motion) -> dict[str, np.ndarray]:
        """Token ids per part: (levels, ceil(T / 4)) int arrays."""
        feats = motion_features(motion)
        was_training = self.training
        self.eval()  # inference must not move the codebooks
        try:
            return {part: self._chunked(self.normalizer.norm(part, feats[part]), part)
                    for part in PARTS}  # fmt: skip
        finally:
            self.train(was_training)

    def _chunked(self, x: np.ndarray, part: str) -> np.ndarray:
        cfg = self.cfg
        t = len(x)
        pad = (-t) % DOWNSAMPLE
        x = np.concatenate([x, np.repeat(x[-1:], pad, 0)]) if pad else x
        tokens = len(x) // DOWNSAMPLE
        codes = np.zeros((cfg.levels, tokens), np.int64)
        step = cfg.chunk
        ov = cfg.overlap
        tok = self.parts[part]
        for start in range(0, len(x), step):
            lo = max(0, start - ov)
            hi = min(len(x), start + step + ov)
            seg = torch.from_numpy(np.ascontiguousarray(x[lo:hi].T[None]))
            z = tok.encoder(seg)
            _, c, _ = tok.quantizer(z)
            a = (start - lo) // DOWNSAMPLE
            n = min(step, len(x) - start) // DOWNSAMPLE
            codes[:, start // DOWNSAMPLE : start // DOWNSAMPLE + n] = c[0, :, a : a + n].numpy()
        return codes

    @torch.no_grad()
    def decode(self, codes: dict[str, np.ndarray], levels: int | None = None,
               frames: int | None = None, start_pos: np.ndarray | None = None,
               start_quat: np.ndarray | None = None) -> G1Motion:  # fmt: skip
        """Token ids per part -> G1Motion at 50 fps (optionally trimmed to `frames`)."""
        feats = {}
        for part in PARTS:
            c = torch.from_numpy(np.asarray(codes[part], np.int64))[None]
            tok = self.parts[part]
            z = tok.quantizer.decode_codes(c, levels)
            y = self._decode_chunked(tok, z)
            feats[part] = self.normalizer.denorm(part, y)
        body, arms = feats["body"], feats["arms"]
        if frames is not None:
            body, arms = body[:frames], arms[:frames]
        return features_to_motion(body, arms, start_pos=start_pos, start_quat=start_quat)

    def _decode_chunked(self, tok: PartTokenizer, z: torch.Tensor) -> np.ndarray:
        cfg = self.cfg
        n = z.shape[2]
        step, ov = cfg.chunk // DOWNSAMPLE, cfg.overlap // DOWNSAMPLE
        out = []
        for start in range(0, n, step):
            lo, hi = max(0, start - ov), min(n, start + step + ov)
            y = tok.decoder(z[:, :, lo:hi])[0].T.numpy()
            a = (start - lo) * DOWNSAMPLE
            out.append(y[a : a + min(step, n - start) * DOWNSAMPLE])
        return np.concatenate(out)

    # -- latents of one part (what gesture.fusion blends)
    @torch.no_grad()
    def latent_of_codes(self, part: str, codes: np.ndarray, levels: int | None = None
                        ) -> np.ndarray:  # fmt: skip
        """Token ids (levels, N) -> the quantized latent (code_dim, N) they stand for."""
        c = torch.from_numpy(np.asarray(codes, np.int64))[None]
        return self.parts[part].quantizer.decode_codes(c, levels)[0].numpy()

    @torch.no_grad()
    def latent_of_features(self, part: str, features: np.ndarray) -> np.ndarray:
        """Raw part features (T, D), T a multiple of 4 -> quantized latent (code_dim, T / 4)."""
        if len(features) % DOWNSAMPLE:
            raise ValueError(f"latent_of_features needs a multiple of {DOWNSAMPLE} frames")
        codes = self._chunked(self.normalizer.norm(part, features), part)
        return self.latent_of_codes(part, codes)

    @torch.no_grad()
    def features_of_latent(self, part: str, latent: np.ndarray) -> np.ndarray:
        """Latent (code_dim, N) -> raw part features (4N, D), decoded chunk by chunk."""
        z = torch.from_numpy(np.ascontiguousarray(latent, np.float32))[None]
        return self.normalizer.denorm(part, self._decode_chunked(self.parts[part], z))

    @torch.no_grad()
    def reconstruct(self, motion: G1Motion, levels: int | None = None) -> G1Motion:
        m = motion.resample(REFERENCE_FPS)
        codes = self.encode(m)
        return self.decode(codes, levels, frames=m.num_frames, start_pos=m.root_pos[0],
                           start_quat=m.root_quat[0])  # fmt: skip

    # -- files
    def save(self, path: str | Path, extra: dict | None = None) -> Path:
        tensors = dict(self.state_dict())
        for part in PARTS:
            tensors[f"norm.{part}.mean"] = torch.from_numpy(self.normalizer.mean[part])
            tensors[f"norm.{part}.std"] = torch.from_numpy(self.normalizer.std[part])
        return save_tensors(tensors, path, {"rvq_config": asdict(self.cfg), **(extra or {})})

    @classmethod
    def load(cls, path: str | Path | None = None) -> tuple[MotionTokenizer, dict]:
        path = Path(path) if path else CHECKPOINT
        tensors, meta = load_tensors(path, RVQError, "RVQ-VAE",
                                     "train one with `g1talk train rvq` or pass --rvq")  # fmt: skip
        try:
            norm = Normalizer(
                mean={p: tensors.pop(f"norm.{p}.mean").numpy() for p in PARTS},
                std={p: tensors.pop(f"norm.{p}.std").numpy() for p in PARTS},
            )
            model = cls(RVQConfig(**meta.get("rvq_config", {})), norm)
            model.load_state_dict(tensors)
        except (KeyError, RuntimeError, TypeError) as exc:
            raise RVQError(f"{path} does not match the RVQ-VAE network ({exc})") from None
        model.eval()
        return model, meta


def reconstruction_losses(x: torch.Tensor, y: torch.Tensor,
                          vel_beta: float = 0.05) -> dict[str, torch.Tensor]:  # fmt: skip
    """Position, velocity and acceleration terms between target x and output y (B, D, T).

    `vel_beta`: where the velocity term turns from quadratic to linear (normalized units per
    frame). At 0.05 a still recording's decoded wobble (about 0.01 a frame) costs almost
    nothing; a small beta makes it an L1 term that rewards decoding stillness as stillness."""
    vx, vy = x[..., 1:] - x[..., :-1], y[..., 1:] - y[..., :-1]
    ax, ay = vx[..., 1:] - vx[..., :-1], vy[..., 1:] - vy[..., :-1]
    return {
        "recon": F.smooth_l1_loss(y, x, beta=0.05),
        "vel": F.smooth_l1_loss(vy, vx, beta=vel_beta),
        "acc": F.smooth_l1_loss(ay, ax, beta=0.05),
    }

