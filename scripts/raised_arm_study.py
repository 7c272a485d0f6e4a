"""Does the beat generator raise the arms when the recording does? Per take of a corpus split:
the share of beat-only time the left arm is raised (its 7 joints more than 0.3 rad from home),
for the recording, for codes sampled with the recorded codes as context (teacher-forced,
scripts/exposure_study.py) and for free-running generation at each setting given; with the
correlation of the per-take shares with the recording's, the raised episodes' median length
and fgd_beats (rest rendered as bench gpt renders it).

    python scripts/raised_arm_study.py CORPUS [--split validation] [--gpt GPT.safetensors]
        [--settings 0.9,0.5:1 0.9,0.5:2] [--top-k 50]  # TEMPERATURES:GUIDANCE, per level
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from control.joints import JOINT_INDEX, home_pose
from gesture.corpus.dataset import Corpus
from gesture.models.arm_rest import ArmRest, RestConfig
from gesture.models.motion_gpt import TOP_K

sys.path.insert(0, str(Path(__file__).parent))
from exposure_study import teacher_forced_codes  # noqa: E402  (sibling scripts)
from stillness_study import Study  # noqa: E402

LEFT_ARM = [JOINT_INDEX[f"left_{j}"] for j in ("shoulder_pitch", "shoulder_roll", "shoulder_yaw",
                                                "elbow", "wrist_roll", "wrist_pitch", "wrist_yaw")]
RAISED = 0.3  # rad from home


def raised(study: Study, motions: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """Per-take raised share of beat-only time; the raised episodes' median length (s)."""
    home = home_pose()[LEFT_ARM]
    shares, lengths = [], []
    for q, part in zip(motions, study.parts):
        up = np.linalg.norm(q[: len(part.mask), LEFT_ARM] - home, axis=1) > RAISED
        shares.append(up[part.mask[: len(up)]].mean())
        edges = np.diff(np.r_[0, up.astype(int), 0])
        lengths += list((np.where(edges == -1)[0] - np.where(edges == 1)[0]) / 50.0)
    return np.array(shares), float(np.median(lengths)) if lengths else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--gpt", default=None, help="Motion-GPT checkpoint (default: shipped)")
    parser.add_argument("--settings", nargs="*", default=["0.9,0.5:1"],
                        metavar="T0,T1:GUIDANCE")
    parser.add_argument("--top-k", type=int, default=TOP_K)
    args = parser.parse_args()
    study = Study(Corpus(args.corpus), args.split, args.gpt)
    truth, length = raised(study, [t.motion.joint_pos for t in study.takes])

    def line(name: str, motions: list[np.ndarray]) -> None:
        shares, median = raised(study, motions)
        rested = [ArmRest(home_pose(), RestConfig(), seed=k).apply(q)
                  for k, q in enumerate(motions)]  # fmt: skip
        r = np.corrcoef(shares, truth)[0, 1] if shares.std() > 0 else float("nan")
        print(f"{name:24s} raised {shares.mean():.3f}, r with the recording {r:+.2f}, "
              f"episodes {median:.2f} s, fgd_beats {study.fgd_beats(rested):.3f}  "
              f"per take {np.round(shares, 2)}", flush=True)  # fmt: skip

    print(f"{'recording':24s} raised {truth.mean():.3f}, episodes {length:.2f} s  "
          f"per take {np.round(truth, 2)}")
    line("teacher-forced", [study.decode(teacher_forced_codes(study, t, k), t)
                            for k, t in enumerate(study.takes)])  # fmt: skip
    for spec in args.settings:
        temps, guidance = spec.split(":")
        temperature = tuple(float(x) for x in temps.split(","))
        line(f"T {temps}, w {guidance}", [
            study.decode(study.gen.stream(k, temperature, args.top_k, float(guidance))
                         .generate(t.audio), t) for k, t in enumerate(study.takes)])  # fmt: skip


if __name__ == "__main__":
    main()
