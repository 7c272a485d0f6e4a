"""What separates generated beat-only motion from the recording in FGD: the per-take Fréchet
distance split into its mean term and the two covariance traces, and the arm joints' mean and
spread, on a corpus split's beat-only frames (gesture.models.between_gestures).

    python scripts/generated_pose_study.py CORPUS [--split validation] [--gpt GPT.safetensors]
        [--temperatures 0.9 0.6]

Generated motion is rendered at rest as bench gpt renders it (gesture.models.arm_rest).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from control.joints import ARM_JOINTS, G1_JOINTS, WAIST_JOINTS, home_pose
from gesture.corpus.dataset import Corpus
from gesture.models.arm_rest import ArmRest
from gesture.models.metrics import motion_latents

sys.path.insert(0, str(Path(__file__).parent))
from stillness_study import Study  # noqa: E402  (a sibling script: scripts/ is no package)


def fgd_terms(study: Study, motions: list[np.ndarray]) -> tuple[float, float, float]:
    """Mean over takes of ||mu_g - mu_r||^2, Tr(S_g) and Tr(S_r) of beat-only latents."""
    tok = study.gen.tokenizer
    rows = []
    for q, part, take in zip(motions, study.parts, study.takes):
        gen = take.motion.copy()
        gen.joint_pos = q[: gen.num_frames]
        z, r = motion_latents(tok, gen), motion_latents(tok, take.motion)
        n = min(len(z), len(r))
        keep = part.token_steps(n)
        if keep.sum() <= 2:
            continue
        g, r = z[:n][keep], r[:n][keep]
        rows.append((((g.mean(0) - r.mean(0)) ** 2).sum(), np.trace(np.cov(g, rowvar=False)),
                     np.trace(np.cov(r, rowvar=False))))  # fmt: skip
    if not rows:
        raise SystemExit("no take of the split has three beat-only token steps")
    return tuple(float(v) for v in np.mean(rows, axis=0))


def beat_only_rows(study: Study, motions: list[np.ndarray]) -> np.ndarray:
    rows = [q[: len(p.mask)][p.mask[: len(q)]] for q, p in zip(motions, study.parts)]
    if not rows:
        raise SystemExit("the split has no takes")
    return np.concatenate(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--gpt", default=None, help="Motion-GPT checkpoint (default: shipped)")
    parser.add_argument("--temperatures", nargs="*", type=float, default=[0.9, 0.6])
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    study = Study(Corpus(args.corpus), args.split, args.gpt)
    recorded = [t.motion.joint_pos for t in study.takes]
    variants = {"recording": recorded}
    for T in args.temperatures:
        variants[f"T={T}"] = [ArmRest(home_pose(), seed=k).apply(q)
                              for k, q in enumerate(study.generated(T))]  # fmt: skip
    print(f"{'':12s} {'mean term':>10s} {'Tr(S_gen)':>10s} {'Tr(S_rec)':>10s}")
    for name, motions in variants.items():
        mean, tr_g, tr_r = fgd_terms(study, motions)
        print(f"{name:12s} {mean:10.3f} {tr_g:10.3f} {tr_r:10.3f}")
    home = home_pose()
    tables = {name: beat_only_rows(study, m) for name, m in variants.items()}
    print("\njoint (beat-only frames)   " + "  ".join(f"{n + ' mean-home, std':>26s}"
                                                  for n in tables))  # fmt: skip
    for j in list(ARM_JOINTS) + list(WAIST_JOINTS):
        cells = "  ".join(f"{rows[:, j].mean() - home[j]:+13.3f} {rows[:, j].std():12.3f}"
                          for rows in tables.values())  # fmt: skip
        print(f"{G1_JOINTS[j]:26s} {cells}")
    left = list(ARM_JOINTS)[:7]
    for name, rows in tables.items():
        d = np.linalg.norm(rows[:, left] - home[left], axis=1)
        q = np.quantile(d, [0.1, 0.25, 0.5, 0.75, 0.9])
        print(f"left arm offset from home, quantiles 10/25/50/75/90 %, {name}: {np.round(q, 3)}")


if __name__ == "__main__":
    main()
