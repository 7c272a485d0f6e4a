"""Where the beat generator's wobble comes from: the beat-only arm motion of the corpus test
split through the tokenizer, the sampler, a speed-adaptive filter and held arm codes.

For each variant it prints the beat-only figures of gesture.models.between_gestures that the
motion alone decides (median arm speed, motion beats per second, BC against the audio onsets)
and the arm joints' RMSE against the recording where that means something:

- the recording; the recording encoded and decoded at 6 and 12 levels (the tokenizer's floor);
- the shipped Motion-GPT sampled at temperature 0.9, 0.6, 0.3, 0 (greedy);
- the generated motion through a One-Euro filter (a low-pass whose cutoff rises with speed),
  over a grid of (min cutoff Hz, beta);
- the recording's tokens with the arm codes held while the recorded arms stay within eps rad
  of the pose where the hold began (what a stillness token would give a perfect generator).

    python scripts/stillness_study.py CORPUS [--split test]
    python scripts/stillness_study.py CORPUS --tokenizers A.safetensors B.safetensors
    python scripts/stillness_study.py CORPUS --split validation --gpt GPT.safetensors \
        --rest 0.08:0.2 0.12:0.3 --temperatures 0.9 0.8 0.7

    python scripts/stillness_study.py CORPUS --split validation --level-temperatures 0.6 0.9,0.5

With --tokenizers, only the recording and each tokenizer's floor (6 and 12 levels) are printed;
with --rest, the recording, its 6-level floor and the generated motion at each temperature, each
as decoded and with rest rendered at each INNER:OUTER (gesture.models.arm_rest).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from control.joints import ARM_JOINTS
from gesture.corpus.dataset import Corpus, arm_speed
from gesture.models.between_gestures import (
    BeatPart,
    beat_consistency,
    frechet_distance,
    motion_beats,
)
from gesture.models.metrics import audio_onsets, motion_latents
from gesture.models.motion_gpt import TOP_K, BeatGenerator

FPS = 50.0
ARMS = list(ARM_JOINTS)


def one_euro(q: np.ndarray, min_cutoff: float, beta: float, d_cutoff: float = 1.0) -> np.ndarray:
    """The One-Euro filter (Casiez et al. 2012) along time, per joint, at 50 fps."""
    te = 1.0 / FPS

    def alpha(fc):
        return 1.0 / (1.0 + 1.0 / (2.0 * np.pi * fc * te))

    out = np.empty_like(q)
    out[0] = q[0]
    dx = np.zeros(q.shape[1])
    for t in range(1, len(q)):
        dx = dx + alpha(d_cutoff) * ((q[t] - out[t - 1]) * FPS - dx)
        out[t] = out[t - 1] + alpha(min_cutoff + beta * np.abs(dx)) * (q[t] - out[t - 1])
    return out


def hold_arm_codes(codes: dict, joint_pos: np.ndarray, eps: float) -> dict:
    """Arm codes (levels, steps) repeated while the recorded arms stay within eps of the pose
    where the hold began."""
    arms = codes["arms"].copy()
    anchor = None
    for t in range(arms.shape[1]):
        seg = joint_pos[4 * t : 4 * t + 4, ARMS]
        if not len(seg):
            break
        if anchor is not None and np.abs(seg - anchor).max() < eps:
            arms[:, t] = arms[:, t - 1]
        else:
            anchor = seg[-1]
    return {**codes, "arms": arms}


class Study:
    def __init__(self, corpus: Corpus, split: str, gpt: str | None = None):
        self.takes = [corpus.take(t) for t in corpus.take_ids(split)]
        self.parts = [BeatPart.of(t) for t in self.takes]
        self.onsets = [audio_onsets(t.audio) for t in self.takes]
        self.gen = BeatGenerator.load(gpt)
        self._gt_latents = None

    def report(self, name: str, motions: list[np.ndarray], rmse: bool = False) -> None:
        speeds, beats, seconds, bc_sum, bc_n, sq = [], 0, 0.0, 0.0, 0, []
        for q, part, onsets, take in zip(motions, self.parts, self.onsets, self.takes):
            q = q[: len(part.mask)]
            s = arm_speed(q, FPS)
            speeds.append(s[part.mask[: len(s)]])
            times = motion_beats(q, FPS)
            idx = np.clip(np.round(times * FPS).astype(int), 0, len(part.mask) - 1)
            inside = times[part.mask[idx]] if len(times) else times
            beats += len(inside)
            seconds += part.seconds
            total, n = beat_consistency(inside, onsets)
            bc_sum, bc_n = bc_sum + total, bc_n + n
            sq.append(((q - take.motion.joint_pos[: len(q)]) ** 2)[:, ARMS].mean())
        line = (f"{name:34s} median arm speed {np.median(np.concatenate(speeds)):.3f} rad/s, "
                f"{beats / seconds:.2f} beats/s, BC {bc_sum / max(bc_n, 1):.3f}, "
                f"FGD beats {self.fgd_beats(motions):.3f}")  # fmt: skip
        if rmse:
            line += f", arm RMSE {np.sqrt(np.mean(sq)):.4f} rad"
        print(line, flush=True)

    def fgd_beats(self, motions: list[np.ndarray]) -> float:
        """Mean per-take FGD of the beat-only token steps' latents against the recording's
        (bench gpt's fgd_beats)."""
        tok = self.gen.tokenizer
        if self._gt_latents is None:
            self._gt_latents = [motion_latents(tok, t.motion) for t in self.takes]
        out = []
        for q, part, take, real in zip(motions, self.parts, self.takes, self._gt_latents):
            m = take.motion.copy()
            m.joint_pos = q[: m.num_frames]
            z = motion_latents(tok, m)
            steps = min(len(z), len(real))
            keep = part.token_steps(steps)
            if keep.sum() > 2:
                out.append(frechet_distance(z[:steps][keep], real[:steps][keep]))
        return float(np.mean(out))

    def decode(self, codes: dict, take) -> np.ndarray:
        m = take.motion
        return self.gen.tokenizer.decode(codes, levels=6, frames=m.num_frames,
                                         start_pos=m.root_pos[0],
                                         start_quat=m.root_quat[0]).joint_pos  # fmt: skip

    def floor(self, tok, prefix: str = "") -> None:
        """The recording encoded and decoded by `tok` at 6 and 12 levels."""
        for levels in (6, 12):
            self.report(f"{prefix}tokenized, {levels} levels",
                        [tok.decode(tok.encode(t.motion), levels=levels, frames=t.motion.num_frames,
                                    start_pos=t.motion.root_pos[0],
                                    start_quat=t.motion.root_quat[0]).joint_pos
                         for t in self.takes], rmse=True)  # fmt: skip

    def generated(self, temperature: float | tuple[float, ...]) -> list[np.ndarray]:
        """Generated at one temperature or one per level (greedy at a single 0)."""
        out = []
        for k, take in enumerate(self.takes):
            top_k = 1 if np.ndim(temperature) == 0 and temperature <= 0 else TOP_K
            codes = self.gen.stream(k, temperature=temperature, top_k=top_k).generate(take.audio)
            out.append(self.decode(codes, take))
        return out


def rest_study(study: Study, thresholds: list[str], temperatures: list[float]) -> None:
    """The tokenized and generated motion (at each temperature) with rest rendered at each
    INNER:OUTER."""
    from control.joints import home_pose
    from gesture.models.arm_rest import ArmRest, RestConfig

    tok = study.gen.tokenizer
    tokenized = [study.decode({k: v[:6] for k, v in tok.encode(t.motion).items()}, t)
                 for t in study.takes]  # fmt: skip
    study.report("tokenized, 6 levels", tokenized, rmse=True)
    generated = {T: study.generated(T) for T in temperatures}
    for T, motions in generated.items():
        study.report(f"generated, T={T}", motions)
    for spec in thresholds:
        inner, outer = (float(x) for x in spec.split(":"))
        cfg = RestConfig(inner, outer)
        for name, motions in (("tokenized", tokenized), *((f"T={T}", m) for T, m in
                                                          generated.items())):  # fmt: skip
            rendered = [ArmRest(home_pose(), cfg, seed=k).apply(q)
                        for k, q in enumerate(motions)]  # fmt: skip
            study.report(f"{name}, rest {inner}:{outer}", rendered, rmse=name == "tokenized")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus")
    parser.add_argument("--split", default="test")
    parser.add_argument("--tokenizers", nargs="*", default=None,
                        help="tokenizer checkpoints whose floor to compare (only that)")
    parser.add_argument("--rest", nargs="*", default=None, metavar="INNER:OUTER",
                        help="rest rendering (gesture.models.arm_rest) thresholds to compare "
                             "on the tokenized and generated motion (only that)")  # fmt: skip
    parser.add_argument("--gpt", default=None, help="Motion-GPT checkpoint (default: shipped)")
    parser.add_argument("--temperatures", nargs="*", type=float, default=[0.9, 0.6],
                        help="sampling temperatures of the generated motion with --rest")
    parser.add_argument("--level-temperatures", nargs="*", default=None, metavar="T0,T1,...",
                        help="per-level sampling temperatures to compare, rest rendered "
                             "(only that)")  # fmt: skip
    args = parser.parse_args()
    study = Study(Corpus(args.corpus), args.split, args.gpt)
    recorded = [t.motion.joint_pos for t in study.takes]
    study.report("recording", recorded)
    if args.rest is not None:
        rest_study(study, args.rest, args.temperatures)
        return
    if args.level_temperatures:
        from control.joints import home_pose
        from gesture.models.arm_rest import ArmRest

        for spec in args.level_temperatures:
            temps = tuple(float(x) for x in spec.split(","))
            rendered = [ArmRest(home_pose(), seed=k).apply(q)
                        for k, q in enumerate(study.generated(temps))]  # fmt: skip
            study.report(f"T per level {spec}, rest", rendered)
        return
    if args.tokenizers:
        from gesture.models.rvq import MotionTokenizer

        for path in args.tokenizers:
            study.floor(MotionTokenizer.load(path)[0], f"{Path(path).parent.name}: ")
        return
    tok = study.gen.tokenizer
    study.floor(tok)
    generated = {}
    for temperature in (0.9, 0.6, 0.3, 0.0):
        generated[temperature] = study.generated(temperature)
        study.report(f"generated, T={temperature}", generated[temperature])
    for min_cutoff, beta in ((1.0, 1.0), (0.3, 0.5), (0.1, 0.5), (0.05, 1.0), (0.02, 8.0)):
        for temperature in (0.9, 0.6):
            study.report(f"T={temperature}, One-Euro {min_cutoff} Hz, beta {beta}",
                         [one_euro(q, min_cutoff, beta) for q in generated[temperature]])
        study.report(f"recording, One-Euro {min_cutoff} Hz, beta {beta}",
                     [one_euro(q, min_cutoff, beta) for q in recorded])
    for eps in (0.01, 0.02, 0.04):
        held = [study.decode(hold_arm_codes({k: v[:6] for k, v in tok.encode(t.motion).items()},
                                            t.motion.joint_pos, eps), t)
                for t in study.takes]  # fmt: skip
        study.report(f"tokenized 6, arm codes held {eps} rad", held, rmse=True)


if __name__ == "__main__":
    main()
