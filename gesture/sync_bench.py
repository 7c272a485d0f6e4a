"""The stroke-timing benchmark (`g1talk bench sync`): strokes against stressed syllables.

It synthesizes turns (pairs of the shipped labelled retrieval sentences, seeded) and measures, for
every semantic gesture placed, how far its stroke really is from the anchor word's prominent
syllable (`WordProminence.peak_time`: the stressed vowel's energy/pitch peak). "Really" means
found in the fused motion: the clip is slid over the decoded arms and the best-matching shift is
added to the planned stroke (`gesture.fusion.stroke_lag`). Speech comes from the caller
(`speak(text) -> phrases`, the agent's TTS), since speech synthesis is the agent's.

    turns, gestures       turns synthesized, semantic gestures placed in them
    offset_ms_mean/_p95   |found stroke - prominent syllable| in ms
    signed_offset_ms_mean found - syllable (negative: the stroke leads)
    stroke_rmse_mean      rad, fused arms vs the clip over its stroke (how much of the gesture
                          survives the blend)
    latent_share          fraction of gestures blended in the latent (the rest: motion space)
    max_joint_speed       rad/s over all synthesized frames
    synth_rtf             seconds of speech synthesized into motion per wall second
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from control.joints import ARM_JOINTS
from gesture.fusion import FusionConfig, stroke_lag
from gesture.library import load_library
from gesture.retrieval import load_cases
from gesture.synthesize import GestureSynthesizer, SynthesisConfig, concat_motions


@dataclass
class SyncBenchResult:
    metrics: dict
    signed_offsets_ms: list[float]  # each gesture's found stroke minus its syllable


@dataclass(frozen=True)
class SyncBenchConfig:
    turns: int = 30
    library: Path | None = None  # None: the built-in library
    beats: bool = True
    floor: float = 0.0  # fusion weight at prep start / retract end
    peak: float = 1.0  # fusion weight through the stroke
    seed: int = 0


def sync_synthesizer(config: SyncBenchConfig) -> GestureSynthesizer:
    lib = load_library(config.library) if config.library else None
    cfg = SynthesisConfig(fusion=replace(FusionConfig(), floor=config.floor, peak=config.peak))
    return GestureSynthesizer(lib, seed=config.seed, beats=config.beats, config=cfg)


def sync_turn_texts(n: int, seed: int = 0) -> list[str]:
    """n turns of two labelled sentences each from the shipped retrieval set."""
    cases = [c.text for c in load_cases() if c.label]
    rng = random.Random(seed)
    return [" ".join(rng.sample(cases, 2)) for _ in range(n)]


def run_sync_bench(config: SyncBenchConfig, speak: Callable[[str], Iterable],
                   progress: Callable[[list[str]], Iterable[str]] = iter
                   ) -> SyncBenchResult:  # fmt: skip
    """The benchmark; `speak(text)` gives the phrases (SpeechChunk) of a text, `progress` wraps
    the list of turn texts (a progress bar)."""
    torch.set_num_threads(1)
    synth = sync_synthesizer(config)
    offsets, signed, rmses, modes, speeds = [], [], [], [], []
    speech_s, synth_s = 0.0, 0.0
    for text in progress(sync_turn_texts(config.turns, config.seed)):
        chunks = list(speak(text))
        turn = synth.turn()
        t0 = time.perf_counter()
        pieces = [turn.add(c).motion for c in chunks]
        pieces.append(turn.finish().motion)
        synth_s += time.perf_counter() - t0
        speech_s += chunks[-1].end
        m = concat_motions(pieces)
        arms = m.joint_pos[:, list(ARM_JOINTS)]
        first = turn.first_frame  # placements are in the turn's internal time
        speeds.append(float(np.abs(np.diff(m.joint_pos, axis=0)).max() * m.fps))
        for p, e in zip(turn.placements, turn.events):
            found = p.stroke + stroke_lag(arms, first, p)
            signed.append(1000 * (found - p.anchor_time))
            offsets.append(abs(signed[-1]))
            modes.append(e.blend)
            ph = p.entry.phases
            t = m.times + first / m.fps
            stroke = (t >= p.turn_time(ph.stroke_start)) & (t <= p.turn_time(ph.stroke_end))
            if stroke.any():
                clip = p.clip_joints(t[stroke])[:, list(ARM_JOINTS)]
                rmses.append(float(np.sqrt(np.mean((arms[stroke] - clip) ** 2))))
    off = np.array(offsets) if offsets else np.zeros(1)
    return SyncBenchResult({
        "turns": config.turns,
        "gestures": len(offsets),
        "offset_ms_mean": round(float(off.mean()), 1),
        "offset_ms_p95": round(float(np.percentile(off, 95)), 1),
        "signed_offset_ms_mean": round(float(np.mean(signed)) if signed else 0.0, 1),
        "stroke_rmse_mean": round(float(np.mean(rmses)) if rmses else 0.0, 4),
        "latent_share": round(modes.count("latent") / max(len(modes), 1), 3),
        "max_joint_speed": round(max(speeds), 2),
        "synth_rtf": round(speech_s / max(synth_s, 1e-9), 2),
        "beats": synth.beats,
        "fusion": {"floor": config.floor, "peak": config.peak},
    }, signed)


def plot_stroke_offsets(signed_ms: list[float], metrics: dict, path: Path) -> Path:
    """Histogram of found stroke minus stressed syllable (ms), the +-80 ms target shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.axvspan(-80, 80, color="tab:green", alpha=0.12, label="|offset| <= 80 ms (target mean)")
    ax.hist(signed_ms, bins=np.arange(-300, 301, 20), color="tab:blue")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("stroke found in the motion - stressed syllable (ms); negative: the stroke leads")
    ax.set_ylabel("gestures")
    ax.set_title(f"{metrics['gestures']} gestures in {metrics['turns']} turns: |offset| mean "
                 f"{metrics['offset_ms_mean']} ms, p95 {metrics['offset_ms_p95']} ms")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
