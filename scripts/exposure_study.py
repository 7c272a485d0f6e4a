"""Does the beat generator drift because it reads its own samples (exposure bias), or are its
step-by-step predictions already too broad? On a corpus split's beat-only frames it compares

- free-running generation (what bench gpt scores: each step reads the codes sampled before),
- teacher-forced sampling: every code is sampled at the same temperatures from the logits the
  model gives with the *recorded* codes before it (previous steps and the earlier chain items
  of the same step), in windows of the attention span, so no sample is ever read back,
- the recording through the tokenizer (the floor),

each with rest rendered as bench gpt renders it, by fgd_beats and the median beat-only arm
speed (gesture.models.between_gestures). With --decode-levels, the free-running codes are also
decoded with only their first L residual levels, for each L given.

    python scripts/exposure_study.py CORPUS [--split validation] [--gpt GPT.safetensors]
        [--decode-levels 1 2 4]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

from control.joints import home_pose
from gesture.corpus.dataset import Corpus
from gesture.models.arm_rest import ArmRest, RestConfig
from gesture.models.motion_gpt import (
    TEMPERATURE,
    TOP_K,
    join_parts,
    pad_future,
    sample_logits,
    split_parts,
)

sys.path.insert(0, str(Path(__file__).parent))
from stillness_study import Study  # noqa: E402  (a sibling script: scripts/ is no package)


@torch.no_grad()
def teacher_forced_codes(study: Study, take, seed: int,
                         temperature=TEMPERATURE) -> dict[str, np.ndarray]:  # fmt: skip
    """Codes sampled step by step from logits conditioned on the recorded codes."""
    gen = study.gen
    model, cfg = gen.model, gen.model.cfg
    codes = join_parts({p: v[: cfg.levels] for p, v in gen.tokenizer.encode(take.motion).items()},
                       cfg)  # fmt: skip
    audio = pad_future(gen.audio_steps(take.audio), cfg.lookahead)
    n = min(len(codes), len(audio) - cfg.lookahead)
    temps = gen.runner.chain_temperatures(temperature)
    rng = np.random.default_rng(seed)
    out = np.zeros((n, codes.shape[1]), np.int64)
    for s in range(0, n, cfg.window):
        e = min(n, s + cfg.window)
        prev = np.full((e - s, codes.shape[1]), -1, np.int64)
        prev[1:] = codes[s : e - 1]
        if s > 0:
            prev[0] = codes[s - 1]
        logits = model(torch.from_numpy(audio[None, s : e + cfg.lookahead]),
                       torch.from_numpy(prev[None]), torch.from_numpy(codes[None, s:e]))[0]
        for t in range(e - s):
            draws = rng.random(codes.shape[1])
            for i in range(codes.shape[1]):
                out[s + t, i] = sample_logits(logits[t, i].numpy().astype(np.float64), temps[i],
                                              TOP_K, draws[i])  # fmt: skip
    return split_parts(out, cfg)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--gpt", default=None, help="Motion-GPT checkpoint (default: shipped)")
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--decode-levels", nargs="*", type=int, default=[])
    args = parser.parse_args()
    study = Study(Corpus(args.corpus), args.split, args.gpt)
    tok = study.gen.tokenizer

    def rested(motions):
        return [ArmRest(home_pose(), RestConfig(), seed=k).apply(q) for k, q in enumerate(motions)]

    study.report("recording", [t.motion.joint_pos for t in study.takes])
    study.report("tokenized, rest", rested(
        [study.decode({k: v[:6] for k, v in tok.encode(t.motion).items()}, t)
         for t in study.takes]))  # fmt: skip
    for seed in range(args.seeds):
        study.report(f"teacher-forced, seed {seed}", rested(
            [study.decode(teacher_forced_codes(study, t, 1000 * seed + k), t)
             for k, t in enumerate(study.takes)]))  # fmt: skip
        codes = [study.gen.stream(1000 * seed + k).generate(t.audio) for k, t in
                 enumerate(study.takes)]  # fmt: skip
        study.report(f"free-running, seed {seed}", rested(
            [study.decode(c, t) for c, t in zip(codes, study.takes)]))
        for levels in args.decode_levels:
            study.report(f"free-running, first {levels} levels, seed {seed}", rested(
                [tok.decode(c, levels=levels, frames=t.motion.num_frames,
                            start_pos=t.motion.root_pos[0],
                            start_quat=t.motion.root_quat[0]).joint_pos
                 for c, t in zip(codes, study.takes)]))  # fmt: skip


if __name__ == "__main__":
    main()
