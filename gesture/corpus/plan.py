"""The take plan of the bootstrap corpus: which takes exist before any audio does.

Owns `BootstrapConfig` (the generator's settings; recorded in the corpus config, so changing a
field changes what a corpus resumes) and `plan_takes`, the endless sequence of `TakePlan`s a
config and a sentence list give. Contract: the plan is a pure function of the seed, the take
length range and the sentences - each take's split (80/10/10 in every block of ten, the first
block starting train, validation, test), sentences (drawn from the split's pool, so no sentence
is spoken in two splits), speaking rates, pauses, expressiveness and its own seed.

Expressiveness is in the voice too, as it is in people who gesture more: a take's
expressiveness e sets its loudness (`gain_db`, from -8 dB at e = 0.35 to +2 dB at e = 1) and
its speaking rate (length scale from about 1.08 down to 0.94: livelier speakers speak faster),
each with a little noise of its own. So an audio-only generator can hear how much to move.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from gesture.corpus.dataset import SPLITS, WINDOW_HOP, WINDOW_LENGTH, WindowSpec
from gesture.corpus.sentences import BootstrapError, sentence_pools

SECONDS_PER_WORD = 0.34  # the joe voice at length scale 1, for planning take lengths only


@dataclass(frozen=True)
class BootstrapConfig:
    """The bootstrap generator's settings, as the corpus config records them."""

    minutes: float = 60.0
    seed: int = 0
    take_seconds: tuple[float, float] = (30.0, 70.0)
    window: int = WINDOW_LENGTH
    hop: int = WINDOW_HOP
    voice: str | None = None  # voice file given to the speaker factory; None: its default
    library: str | None = None  # gesture library directory; None: the built-in library
    sentences: str | None = None  # sentence file; None: the packaged one

    def __post_init__(self) -> None:
        if not (self.minutes > 0 and math.isfinite(self.minutes)):
            raise BootstrapError(f"--minutes must be positive, got {self.minutes}")
        lo, hi = self.take_seconds
        if not (2.0 <= lo <= hi):
            raise BootstrapError(f"take length range must satisfy 2 <= min <= max s, got {lo}, {hi}")
        WindowSpec(self.window, self.hop)


@dataclass(frozen=True)
class TakePlan:
    """One take, fixed before any audio exists."""

    index: int
    take_id: str
    split: str
    seed: int
    sentences: tuple[str, ...]
    length_scales: tuple[float, ...]
    lead: float  # s of silence before the first sentence
    gaps: tuple[float, ...]  # s of silence between sentences
    tail: float  # s of silence after the last one
    expressiveness: float  # 0..1: how often and how big this speaker gestures
    estimate_s: float
    gain_db: float = 0.0  # the voice's loudness, from the expressiveness


def plan_takes(config: BootstrapConfig, sentences: Sequence[str]) -> Iterator[TakePlan]:
    """The endless, seeded sequence of takes; `bootstrap` uses the prefix it needs."""
    pools = sentence_pools(sentences, config.seed)
    queue_rng = np.random.default_rng([config.seed, 0])
    queues: dict[str, list[str]] = {s: [] for s in SPLITS}

    def draw(split: str) -> str:
        if not queues[split]:
            queues[split] = [pools[split][k] for k in queue_rng.permutation(len(pools[split]))]
        return queues[split].pop()

    block_rng = np.random.default_rng([config.seed, 1])
    block = ["train", "validation", "test"] + ["train"] * 7  # 80/10/10 in every ten takes
    index = 0
    while True:
        order = block if index == 0 else [block[k] for k in block_rng.permutation(len(block))]
        for split in order:
            rng = np.random.default_rng([config.seed, 2, index])
            target = rng.uniform(*config.take_seconds)
            expressiveness = float(rng.uniform(0.35, 1.0))
            lively = (expressiveness - 0.35) / 0.65
            base_rate = 1.08 - 0.14 * lively + rng.normal(0.0, 0.015)
            gain_db = -8.0 + 10.0 * lively + rng.normal(0.0, 1.0)
            lead, tail = rng.uniform(0.3, 0.7), rng.uniform(0.5, 1.0)
            chosen: list[str] = []
            scales: list[float] = []
            gaps: list[float] = []
            estimate = lead + tail
            while not chosen or estimate < target:
                text = draw(split)
                scale = round(float(np.clip(base_rate * rng.uniform(0.94, 1.06), 0.86, 1.2)) / 0.02) * 0.02
                if chosen:
                    gaps.append(float(rng.uniform(0.25, 0.9)))
                    estimate += gaps[-1]
                chosen.append(text)
                scales.append(round(scale, 2))
                estimate += len(text.split()) * SECONDS_PER_WORD * scale
            yield TakePlan(
                index=index,
                take_id=f"boot-{index:05d}",
                split=split,
                seed=int(rng.integers(0, 2**24)),
                sentences=tuple(chosen),
                length_scales=tuple(scales),
                lead=float(lead),
                gaps=tuple(gaps),
                tail=float(tail),
                expressiveness=expressiveness,
                estimate_s=float(estimate),
                gain_db=float(gain_db),
            )
            index += 1

