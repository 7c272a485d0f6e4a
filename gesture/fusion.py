"""Latent fusion: semantic gesture clips blended into the beat motion, strokes on the words.

A retrieved library clip is placed on the turn's 50 fps timeline so that its stroke peak lands
on the prominent syllable of its anchor word (slightly leading it, snapped to an audio onset
when one is near, never more than `max_shift_s` away). The clip's arms are then encoded with the
RVQ-VAE and mixed into the latent of the generated beat tokens with a smooth weight:

    0 before the clip's preparation, a half-cosine rise over the preparation, `peak` through the
    stroke (stroke start to stroke end), a half-cosine fall over the retraction.

The paper uses 0.3 -> 0.7 -> 0.3; `bench sync` measures the stroke error and the velocity for
both (`--floor/--peak`): with peak 0.7 the beat motion keeps 30 % of the stroke and the
semantic pose is visibly diluted, so the default is 0 -> 1 -> 0. The decoded latent blend is
checked against the clip over its stroke; where it misses by more than `fail_rmse` (a clip the
tokenizer cannot represent well), that gesture is blended in motion space instead, with the same
weight at frame resolution. The waist is always blended in motion space (three joints, no
decoder needed). Joint limits are applied last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from control.joints import ARM_JOINTS, WAIST_JOINTS
from control.motion import REFERENCE_FPS
from gesture.library import GestureEntry
from gesture.models.rvq import DOWNSAMPLE, MotionTokenizer

FPS = REFERENCE_FPS


@dataclass(frozen=True)
class FusionConfig:
    floor: float = 0.0  # semantic weight at the start of the preparation / end of the retraction
    peak: float = 1.0  # semantic weight through the stroke
    lead_s: float = 0.03  # the stroke peak leads the stressed syllable by this much
    snap_s: float = 0.08  # an audio onset this close to the syllable takes the stroke
    max_shift_s: float = 0.25  # the stroke never moves further than this from the syllable
    max_late_s: float = 0.15  # a stroke delayed for its preparation: beyond this, no gesture
    min_prep_s: float = 0.40  # shortest preparation a stroke may be compressed to
    # ... and never below this share of the clip's own: a brisk preparation topples the robot
    # (measured: compressed raises fell where the authored ones stand).
    min_prep_ratio: float = 0.7
    fail_rmse: float = 0.08  # rad: latent blend error over the stroke that falls back to motion space
    context_frames: int = 16  # latent padding each side of a clip (the encoder's receptive field)

    def __post_init__(self) -> None:
        if not 0.0 <= self.floor <= self.peak <= 1.0:
            raise ValueError("fusion weights need 0 <= floor <= peak <= 1")


@dataclass(frozen=True)
class Placement:
    """A library clip placed on the turn timeline.

    Turn time t maps to clip time by a piecewise-linear warp: the preparation (clip prep_start ->
    stroke_peak) may be compressed into [start, stroke] when the stroke comes early in a streamed
    piece; from the stroke peak on the clip plays at its own speed.
    """

    entry: GestureEntry
    stroke: float  # turn time of the clip's stroke peak
    start: float  # turn time of the clip's preparation start
    anchor_word: str
    anchor_time: float  # the syllable the stroke belongs to
    score: float

    @property
    def label(self) -> str:
        return self.entry.label

    @property
    def prep_scale(self) -> float:
        ph = self.entry.phases
        return (self.stroke - self.start) / max(ph.stroke_peak - ph.prep_start, 1e-6)

    @property
    def end(self) -> float:
        ph = self.entry.phases
        return self.stroke + (ph.retract_end - ph.stroke_peak)

    def turn_time(self, clip_t: float) -> float:
        ph = self.entry.phases
        if clip_t >= ph.stroke_peak:
            return self.stroke + (clip_t - ph.stroke_peak)
        return self.start + (clip_t - ph.prep_start) * self.prep_scale

    def clip_time(self, t: np.ndarray) -> np.ndarray:
        ph = self.entry.phases
        before = ph.prep_start + (t - self.start) / max(self.prep_scale, 1e-6)
        after = ph.stroke_peak + (t - self.stroke)
        out = np.where(t >= self.stroke, after, before)
        return np.clip(out, ph.prep_start, ph.retract_end)

    def weight(self, t: np.ndarray, cfg: FusionConfig) -> np.ndarray:
        """The semantic weight at turn times t (0 outside the clip)."""
        ph = self.entry.phases
        rise_a, rise_b = self.start, self.turn_time(ph.stroke_start)
        fall_a, fall_b = self.turn_time(ph.stroke_end), self.end
        w = np.zeros_like(t, dtype=np.float64)
        w = np.where((t >= rise_b) & (t <= fall_a), cfg.peak, w)
        rise = (t >= rise_a) & (t < rise_b)
        fall = (t > fall_a) & (t <= fall_b)
        w = np.where(rise, _half_cosine(t, rise_a, rise_b, cfg.floor, cfg.peak), w)
        return np.where(fall, _half_cosine(t, fall_a, fall_b, cfg.peak, cfg.floor), w)

    def clip_joints(self, t: np.ndarray) -> np.ndarray:
        """The clip's joint positions (len(t), 29) at turn times t (held at its ends)."""
        m = self.entry.motion
        ct = self.clip_time(t)
        times = np.arange(m.num_frames) / m.fps
        q = m.joint_pos
        return np.stack([np.interp(ct, times, q[:, j]) for j in range(q.shape[1])], axis=1)


def _half_cosine(t: np.ndarray, a: float, b: float, va: float, vb: float) -> np.ndarray:
    s = np.clip((t - a) / max(b - a, 1e-6), 0.0, 1.0)
    return va + (vb - va) * 0.5 * (1.0 - np.cos(math.pi * s))


def plan_stroke(syllable: float, onsets: np.ndarray, cfg: FusionConfig) -> float:
    """Where the stroke peak goes for a prominent syllable at `syllable` seconds."""
    target = syllable
    if len(onsets):
        nearest = float(onsets[np.argmin(np.abs(onsets - syllable))])
        if abs(nearest - syllable) <= cfg.snap_s:
            target = nearest
    target -= cfg.lead_s
    return float(np.clip(target, syllable - cfg.max_shift_s, syllable + cfg.max_shift_s))


def place(entry: GestureEntry, syllable: float, onsets: np.ndarray, earliest: float,
          cfg: FusionConfig, anchor_word: str = "", score: float = 0.0) -> Placement | None:  # fmt: skip
    """Place a clip for a syllable, its preparation starting no earlier than `earliest`.

    A streamed piece cannot change frames already sent, so an early stroke gets a compressed
    preparation (down to `min_prep_s` and `min_prep_ratio` of the clip's), then a later stroke
    (within `max_late_s`), else None.
    """
    stroke = plan_stroke(syllable, onsets, cfg)
    ph = entry.phases
    prep = ph.stroke_peak - ph.prep_start
    start = stroke - prep
    if start < earliest:
        start = earliest
        shortest = min(prep, max(cfg.min_prep_s, cfg.min_prep_ratio * prep))
        if stroke - start < shortest:
            stroke = start + shortest
            if stroke - syllable > cfg.max_late_s:
                return None
    return Placement(entry, stroke, start, anchor_word, syllable, score)


@dataclass
class FusedPiece:
    """Fused upper body of a range of turn frames, and how each gesture was blended."""

    arms: np.ndarray  # (n, 14)
    waist: np.ndarray  # (n, 3)
    modes: dict[int, str] = field(default_factory=dict)  # placement index -> latent | motion
    stroke_rmse: dict[int, float] = field(default_factory=dict)


class LatentFuser:
    """Blends placed clips into base (beat) latents and decodes the upper body."""

    def __init__(self, tokenizer: MotionTokenizer, config: FusionConfig = FusionConfig()):
        self.tokenizer = tokenizer
        self.config = config
        self._clip_latents: dict[tuple, tuple[int, np.ndarray]] = {}

    def _clip_latent(self, p: Placement) -> tuple[int, np.ndarray]:
        """(first token, latent (D, n)) of the clip's arms on the turn's token grid."""
        key = (p.entry.name, round(p.stroke, 4), round(p.start, 4))
        if key not in self._clip_latents:
            pad = self.config.context_frames
            a = max(0, (int(math.floor(p.start * FPS)) - pad) // DOWNSAMPLE * DOWNSAMPLE)
            b = int(math.ceil(p.end * FPS)) + pad
            b = a + int(math.ceil((b - a) / DOWNSAMPLE)) * DOWNSAMPLE
            t = np.arange(a, b) / FPS
            arms = p.clip_joints(t)[:, list(ARM_JOINTS)].astype(np.float32)
            z = self.tokenizer.latent_of_features("arms", arms)
            self._clip_latents[key] = (a // DOWNSAMPLE, z)
        return self._clip_latents[key]

    def fuse(self, base_arms_latent: np.ndarray, base_waist: np.ndarray,
             placements: list[Placement], lo: int, hi: int) -> FusedPiece:  # fmt: skip
        """Fused arms and waist for turn frames [lo, hi).

        base_arms_latent: (D, N) latent of the beat tokens, N >= ceil(hi / 4);
        base_waist: (>= hi - lo, 3) waist joints of the beat motion from frame lo on.
        """
        cfg = self.config
        n_tok = base_arms_latent.shape[1]
        z = base_arms_latent.copy()
        tok_t = (np.arange(n_tok) * DOWNSAMPLE + 0.5 * (DOWNSAMPLE - 1)) / FPS
        active = [i for i, p in enumerate(placements) if p.end * FPS > lo - 1 and p.start * FPS < hi]
        for i in active:
            p = placements[i]
            k0, zc = self._clip_latent(p)
            k1 = min(n_tok, k0 + zc.shape[1])
            if k1 <= k0:
                continue
            w = p.weight(tok_t[k0:k1], cfg)[None]
            z[:, k0:k1] = (1 - w) * z[:, k0:k1] + w * zc[:, : k1 - k0]
        # Decode a margin before lo so the decoder sees the context of the first frames.
        margin = 8 * DOWNSAMPLE
        t0 = max(0, lo - margin) // DOWNSAMPLE
        t1 = min(n_tok, int(math.ceil(hi / DOWNSAMPLE)) + 2)
        arms_all = self.tokenizer.features_of_latent("arms", z[:, t0:t1])
        arms = arms_all[lo - t0 * DOWNSAMPLE : hi - t0 * DOWNSAMPLE].astype(np.float64)
        waist = np.asarray(base_waist[: hi - lo], np.float64).copy()
        t = np.arange(lo, hi) / FPS
        piece = FusedPiece(arms, waist)
        base_arms = None
        for i in active:
            p = placements[i]
            w = p.weight(t, cfg)[:, None]
            clip = p.clip_joints(t)
            piece.waist[:] = (1 - w) * piece.waist + w * clip[:, list(WAIST_JOINTS)]
            stroke = w[:, 0] >= cfg.peak - 1e-6
            if not stroke.any():
                piece.modes.setdefault(i, "latent")
                continue
            err = piece.arms[stroke] - clip[stroke][:, list(ARM_JOINTS)]
            rmse = float(np.sqrt(np.mean(err**2)))
            piece.stroke_rmse[i] = rmse
            if rmse <= cfg.fail_rmse:
                piece.modes[i] = "latent"
                continue
            # The tokenizer misses this clip: blend it in motion space over the beat motion.
            if base_arms is None:
                base_all = self.tokenizer.features_of_latent("arms", base_arms_latent[:, t0:t1])
                base_arms = base_all[lo - t0 * DOWNSAMPLE : hi - t0 * DOWNSAMPLE]
            piece.modes[i] = "motion"
            mixed = (1 - w) * base_arms + w * clip[:, list(ARM_JOINTS)]
            span = (w[:, 0] > 0)
            piece.arms[span] = mixed[span]
        return piece


def stroke_lag(arms: np.ndarray, first_frame: int, p: Placement, search_s: float = 0.5,
               margin_s: float = 0.3) -> float:
    """Seconds by which the clip shows up late (+) or early (-) in fused arms.

    `arms` (n, 14) are turn frames from `first_frame`; the clip's arms around its stroke are
    slid over them and the best-matching shift is returned (what
    `bench sync` uses to find where the stroke actually is, not where it was planned).
    """
    t = (first_frame + np.arange(len(arms))) / FPS
    ph = p.entry.phases
    # The stroke and 0.3 s either side: where the gesture is the clip's own (weight near 1);
    # the preparation and retraction are mixed with the beats and would pull the match.
    span = (t >= p.turn_time(ph.stroke_start) - margin_s) & (
        t <= p.turn_time(ph.stroke_end) + margin_s)  # fmt: skip
    if span.sum() < 4:
        return 0.0
    lags = np.arange(-search_s, search_s + 1e-9, 1.0 / FPS)
    errs = np.array([float(np.mean((arms[span] - p.clip_joints(t[span] - lag)[:, list(ARM_JOINTS)])
                                   ** 2)) for lag in lags])  # fmt: skip
    # A held stroke matches equally well over a range of shifts: take the smallest of those.
    near = np.flatnonzero(errs <= errs.min() * (1 + 1e-3) + 1e-12)
    return float(lags[near[np.argmin(np.abs(lags[near]))]])
