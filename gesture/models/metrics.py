"""The co-speech gesture field's metrics, as `g1talk bench gpt` computes them.

Features. FGD and Diversity need a motion feature space. We use the RVQ-VAE encoder's
*pre-quantization* latents (gesture/models/rvq.py, both parts concatenated: 2 x `code_dim` (16) = 32
dims per 80 ms token step), not a separately trained motion encoder: the tokenizer was trained for
reconstruction on the same kind of motion, its latents summarize ~0.2 s of body and arm motion
(the convolution's receptive field), and using it keeps the metric tied to the motion space the
generator works in. Its drawback: it is not independent of the generator's tokenizer, so FGD
values are only comparable between checkpoints trained against the same RVQ-VAE.

- FGD (Fréchet Gesture Distance): the Fréchet distance between Gaussians fitted to the latents
  of generated and of ground-truth motion, ||mu_g - mu_r||^2 + Tr(S_g + S_r - 2 (S_g S_r)^1/2).
  A pooled FGD over a whole split cannot tell a model that follows the audio from one that
  ignores it, so it is computed *per take* (generated vs the take's own ground truth) and
  averaged over takes. `fgd_random_baseline` is the same with the ground truth of another take
  (the next take of the split, cut or tiled to length) as the "generated" motion: real motion
  paired with the wrong audio.
- Beat Consistency (BC, the BeatAlign score of AIST++/BEAT): motion beats are the local minima
  of the arm joints' speed (where a stroke stops or reverses; gesture.corpus.dataset.arm_speed, 3-frame
  smoothed, minima at least 0.15 s apart and `between_gestures.MIN_BEAT_PROMINENCE` rad/s deep); audio beats
  are onsets picked from the onset_strength feature column. BC = mean over motion beats of
  exp(-d^2 / (2 sigma^2)), d the distance to the nearest onset, sigma = 0.1 s. Closer to the
  ground truth's value (`bc_gt`) is better, not higher.
- `bc_tokenized_gt`: BC of the ground truth encoded and decoded by the tokenizer at the levels
  the generator speaks - what a generator that reproduced the recorded tokens exactly would
  score, so the BC a token model can reach. The decoder does not hold a still arm still: on the
  60-minute corpus's validation split its 6-level reconstruction has 865 arm-speed minima where
  the recording has 585, the extra ones where the recorded arms move at about 0.03 rad/s, and
  scores 0.670 against 0.752 (12 levels: 653 minima, 0.708).
- `fgd_resampled_gt` (bootstrap corpora only): the per-take FGD of the take's motion composed
  again with other random draws from its own words, prominence and expressiveness
  (gesture.corpus.bootstrap.recompose_take) - what a perfect model of the corpus process scores, so
  the floor under `fgd`. On the 60-minute corpus's test split it is 0.657 against a random
  baseline of 1.28 (the shipped tokenizer): even a perfect model misses 0.5 x the baseline.
- Diversity: windows of `DIVERSITY_WINDOW` token steps (2.56 s) are summarized by their mean
  latent; diversity is the mean L2 distance over all pairs of windows of the split.
- Per-joint RMSE (the paper's Table 1): joint angles of generated vs ground-truth motion, frame
  by frame over the split. A sampled gesture is not expected to repeat the recorded one, so
  this measures how far generated motion strays, not error in the usual sense.
- Beat-only figures (gesture.models.between_gestures): `arm_speed_ratio`, `beat_rate_ratio`,
  `fgd_beats` (with `fgd_beats_random_baseline`) and `bc_beats` (with `bc_beats_gt`) over the
  frames outside the recording's semantic gestures, which an audio-only generator cannot hear.
- Rest: by default the generated arms are rendered at rest where they decode near home, as the
  synthesizer renders them (gesture.models.arm_rest); `rest=None` scores the decoded motion.
- rtf: seconds of motion generated (tokens sampled, decoded to a G1Motion, rest rendered) per
  wall second, one torch/BLAS thread; `rtf_cpu` uses this process's CPU time instead (the bench
  shares its machine).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from control.joints import G1_JOINTS, home_pose
from gesture.audio_features import FEATURE_SLICES, FPS
from gesture.corpus import Resources, recompose_take
from gesture.models.arm_rest import ArmRest, RestConfig
from gesture.models.between_gestures import (
    BeatPart,
    TakeMotion,
    beat_consistency,
    beat_figures,
    frechet_distance,
    motion_beats,
)
from gesture.models.motion_gpt import GUIDANCE, TEMPERATURE
from gesture.models.rvq import DOWNSAMPLE, PARTS, MotionTokenizer, motion_features

DIVERSITY_WINDOW = 32  # token steps


# ----------------------------------------------------------------------------- features


@torch.no_grad()
def motion_latents(tok: MotionTokenizer, motion) -> np.ndarray:
    """(ceil(T/4), 128) pre-quantization encoder latents of a 50 fps motion."""
    feats = motion_features(motion)
    out = []
    for part in PARTS:
        x = tok.normalizer.norm(part, feats[part])
        pad = (-len(x)) % DOWNSAMPLE
        if pad:
            x = np.concatenate([x, np.repeat(x[-1:], pad, 0)])
        z = tok.parts[part].encoder(torch.from_numpy(np.ascontiguousarray(x.T[None], np.float32)))
        out.append(z[0].T.numpy())
    return np.concatenate(out, axis=1).astype(np.float64)


def diversity(latents: list[np.ndarray], window: int = DIVERSITY_WINDOW) -> float:
    """Mean pairwise L2 distance between window-mean latents (windows of `window` steps)."""
    feats = [z[s : s + window].mean(0) for z in latents
             for s in range(0, len(z) - window + 1, window)]  # fmt: skip
    if len(feats) < 2:
        return float("nan")
    f = np.stack(feats)
    d = np.sqrt(np.maximum(((f[:, None] - f[None]) ** 2).sum(-1), 0))
    return float(d[np.triu_indices(len(f), 1)].mean())


# ----------------------------------------------------------------------------- beats


def audio_onsets(features: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Onset times (s) picked from the onset_strength column of raw (T, 440) features."""
    import librosa

    env = np.asarray(features, np.float64)[:, FEATURE_SLICES["onset_strength"]][:, 0]
    if len(env) < 3 or not np.any(env > 0):
        return np.zeros(0)
    frames = librosa.onset.onset_detect(onset_envelope=env, sr=int(fps), hop_length=1,
                                        backtrack=False, units="frames")  # fmt: skip
    return np.asarray(frames, np.float64) / fps


# ----------------------------------------------------------------------------- evaluation


@dataclass
class _Take:
    take_id: str
    gt: object  # G1Motion
    gen: object
    audio: np.ndarray
    gt_latent: np.ndarray
    gen_latent: np.ndarray
    part: BeatPart  # the frames outside the recording's semantic gestures


def _fit_length(z: np.ndarray, n: int) -> np.ndarray:
    """Cut or tile latents to n rows (the random baseline's other take)."""
    reps = -(-n // len(z))
    return np.concatenate([z] * reps)[:n]


def _tokenized(gen, motion):
    """The motion through the generator's tokenizer, at the levels the generator speaks."""
    return gen.tokenizer.decode(gen.tokenizer.encode(motion), levels=gen.levels,
                                frames=motion.num_frames, start_pos=motion.root_pos[0],
                                start_quat=motion.root_quat[0])  # fmt: skip


def evaluate_generator(gen, corpus, split: str = "test", seed: int = 0,
                       rest: RestConfig | None = RestConfig(),
                       temperature: float | tuple[float, ...] = TEMPERATURE,
                       guidance: float = GUIDANCE) -> dict:  # fmt: skip
    """All metrics of a BeatGenerator on one corpus split (see the module docstring); `rest`
    renders the arms at rest as the synthesizer does (gesture.models.arm_rest), None scores the
    decoded motion as it is."""
    tok = gen.tokenizer
    takes: list[_Take] = []
    t_motion = t_wall = t_cpu = 0.0
    for k, take_id in enumerate(corpus.take_ids(split)):
        take = corpus.take(take_id)
        gt = take.motion
        w0, c0 = time.perf_counter(), time.process_time()
        codes = gen.stream(seed + k, temperature, guidance=guidance).generate(take.audio)
        out = tok.decode(codes, frames=gt.num_frames, start_pos=gt.root_pos[0],
                         start_quat=gt.root_quat[0])  # fmt: skip
        if rest is not None:
            out = replace(out, joint_pos=ArmRest(home_pose(), rest, seed + k).apply(out.joint_pos))
        t_wall += time.perf_counter() - w0
        t_cpu += time.process_time() - c0
        t_motion += gt.num_frames / gt.fps
        takes.append(_Take(take_id, gt, out, take.audio, motion_latents(tok, gt),
                           motion_latents(tok, out), BeatPart.of(take)))  # fmt: skip
    if len(takes) < 2:
        raise ValueError(f"the {split} split needs at least two takes, it has {len(takes)}")
    fgd = [frechet_distance(t.gen_latent, t.gt_latent) for t in takes]
    base = [frechet_distance(_fit_length(takes[(i + 1) % len(takes)].gt_latent,
                                         len(t.gt_latent)), t.gt_latent)
            for i, t in enumerate(takes)]  # fmt: skip
    bc_sum = {"gen": 0.0, "gt": 0.0, "tokenized": 0.0}
    bc_n = {"gen": 0, "gt": 0, "tokenized": 0}
    sq = np.zeros(len(G1_JOINTS))
    frames = 0
    beat_part = []
    for t in takes:
        onsets = audio_onsets(t.audio)
        beat_part.append(TakeMotion(t.part, t.gen.joint_pos, t.gt.joint_pos, t.gen_latent,
                                    t.gt_latent, onsets))  # fmt: skip
        for kind, m in (("gen", t.gen), ("gt", t.gt), ("tokenized", _tokenized(gen, t.gt))):
            s, n = beat_consistency(motion_beats(m.joint_pos, m.fps), onsets)
            bc_sum[kind] += s
            bc_n[kind] += n
        sq += ((t.gen.joint_pos - t.gt.joint_pos) ** 2).sum(0)
        frames += t.gt.num_frames
    rmse = np.sqrt(sq / frames)
    return {
        "takes": len(takes),
        "seconds": round(t_motion, 1),
        "rmse_mean": round(float(rmse.mean()), 5),
        "rmse_per_joint": {n: round(float(v), 5) for n, v in zip(G1_JOINTS, rmse)},
        "fgd": round(float(np.mean(fgd)), 4),
        "fgd_random_baseline": round(float(np.mean(base)), 4),
        "bc": round(bc_sum["gen"] / max(1, bc_n["gen"]), 4),
        "bc_gt": round(bc_sum["gt"] / max(1, bc_n["gt"]), 4),
        "bc_tokenized_gt": round(bc_sum["tokenized"] / max(1, bc_n["tokenized"]), 4),
        "diversity": round(diversity([t.gen_latent for t in takes]), 4),
        "diversity_gt": round(diversity([t.gt_latent for t in takes]), 4),
        "rtf": round(t_motion / max(t_wall, 1e-9), 1),
        "rtf_cpu": round(t_motion / max(t_cpu, 1e-9), 1),
        **beat_figures(beat_part),  # the beat-only part (gesture.models.between_gestures)
    }


def evaluate_over_seeds(gen, corpus, split: str = "test", seeds: tuple[int, ...] = (0,),
                        rest: RestConfig | None = RestConfig(),
                        temperature: float | tuple[float, ...] = TEMPERATURE,
                        guidance: float = GUIDANCE) -> dict:  # fmt: skip
    """`evaluate_generator` with each sampling seed, averaged (RMSEs pooled over the runs);
    `fgd_per_seed` shows the spread, which one seed hides."""
    runs = [evaluate_generator(gen, corpus, split, s, rest, temperature, guidance)
            for s in seeds]  # fmt: skip
    if len(runs) == 1:
        return runs[0]
    out = dict(runs[0])
    for key, value in runs[0].items():
        if key == "rmse_per_joint":
            out[key] = {n: round(float(np.sqrt(np.mean([r[key][n] ** 2 for r in runs]))), 5)
                        for n in value}  # fmt: skip
        elif key.startswith("rtf"):
            out[key] = round(float(np.mean([r[key] for r in runs])), 1)
        elif isinstance(value, float) and key not in ("seconds", "rmse_mean"):
            values = [r[key] for r in runs if r[key] is not None]
            out[key] = round(float(np.mean(values)), 4) if values else None
    out["rmse_mean"] = round(float(np.mean(list(out["rmse_per_joint"].values()))), 5)
    out["fgd_per_seed"] = [r["fgd"] for r in runs]
    out["seeds"] = list(seeds)
    return out


def fgd_resampled_ground_truth(tok: MotionTokenizer, corpus, split: str = "test",
                               draws: int = 2) -> float:  # fmt: skip
    """Mean per-take FGD of re-composed bootstrap takes against the recorded ones (the floor
    of `fgd`; see the module docstring). Raises BootstrapError for other corpora."""
    resources = Resources.load(speech=False)
    per_take = []
    for take_id in corpus.take_ids(split):
        take = corpus.take(take_id)
        real = motion_latents(tok, take.motion)
        per_take.append(np.mean([
            frechet_distance(motion_latents(tok, recompose_take(take.info, resources, d)), real)
            for d in range(1, draws + 1)]))  # fmt: skip
    return round(float(np.mean(per_take)), 4)
