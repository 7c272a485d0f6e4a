"""One bootstrap take: from its plan to the record the corpus stores, and composed again.

`generate_take` speaks the plan's sentences with the resources' speaker, extracts the 50 fps
audio features and per-word prominence (gesture.audio_features; accents are the prominent
words' peak times), composes the motion with the take's own generator and returns the
`TakeRecord` that gesture.corpus.dataset writes. `recompose_take` composes a stored take's
motion again from its recorded words, prominence and expressiveness with another random draw
(draw 0 is the one the take was made with).
"""

from __future__ import annotations

import numpy as np

from control.motion import G1Motion
from gesture.audio_features import WordProminence, extract, word_prominence
from gesture.corpus.composer import Composer
from gesture.corpus.dataset import TakeInfo, TakeRecord
from gesture.corpus.plan import TakePlan
from gesture.corpus.resources import Resources
from gesture.corpus.sentences import BootstrapError
from gesture.corpus.speech import StressedWord, speak_take


def _word_rows(words, prominence) -> list[dict]:
    return [{
        "text": w.text, "start": round(w.start, 4), "end": round(w.end, 4),
        "stress_time": round(w.stress_time, 4), "stress": int(w.stress),
        "score": round(p.score, 4), "peak_time": round(p.peak_time, 4),
        "prominent": bool(p.prominent),
    } for w, p in zip(words, prominence)]  # fmt: skip


def generate_take(plan: TakePlan, resources: Resources) -> TakeRecord:
    """Speech, features, prominence and motion of one planned take."""
    if resources.speaker is None:
        raise BootstrapError("generating a take needs resources loaded with a speaker")
    spoken = speak_take(plan, resources.speaker)
    feats = extract(spoken.audio, spoken.sample_rate)
    prominence = word_prominence(feats, spoken.words)
    composed = Composer(resources, _motion_rng(plan.seed), plan.expressiveness).compose(
        spoken.words, prominence, feats.num_frames
    )
    return TakeRecord(
        take_id=plan.take_id,
        split=plan.split,
        motion=composed.motion,
        audio=feats.features,
        words=_word_rows(spoken.words, prominence),
        accents=[p.peak_time for p in prominence if p.prominent],
        accent_source="words",
        events=composed.events,
        text=" ".join(plan.sentences),
        source={
            "kind": "bootstrap", "plan_index": plan.index, "seed": plan.seed,
            "sentences": spoken.sentences, "length_scales": list(plan.length_scales),
            "expressiveness": round(plan.expressiveness, 3), "voice": resources.speaker.name,
            "gain_db": round(plan.gain_db, 2),
            "gestures_dropped": composed.dropped, "gestures_shrunk": composed.shrunk,
        },
    )


def _motion_rng(take_seed: int, draw: int = 0) -> np.random.Generator:
    """The composer's generator for a take; draw 0 is the one the take was made with."""
    return np.random.default_rng([take_seed, 11 + draw])


def recompose_take(info: TakeInfo, resources: Resources, draw: int) -> G1Motion:
    """A bootstrap take's motion composed again from its recorded words, prominence and
    expressiveness with another random draw (draw 0 gives the recorded motion back).

    Other draws are what a perfect model of the corpus process would produce for the same
    speech: `bench gpt` scores them as the floor of the per-take FGD.
    """
    if info.source.get("kind") != "bootstrap":
        raise BootstrapError(f"take {info.take_id} is not a bootstrap take")
    words = [StressedWord(w["text"], w["start"], w["end"], w["stress_time"], w["stress"])
             for w in info.words]  # fmt: skip
    # The composer reads times, scores and the prominent flag, not the energy or pitch.
    prominence = [WordProminence(w["text"], w["start"], w["end"], w["score"], w["peak_time"],
                                 0.0, float("nan"), w["prominent"]) for w in info.words]  # fmt: skip
    composer = Composer(resources, _motion_rng(info.source["seed"], draw),
                        info.source["expressiveness"])  # fmt: skip
    return composer.compose(words, prominence, info.num_frames).motion
