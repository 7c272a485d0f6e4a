"""Speech of a bootstrap take: what the generator needs from a TTS, and a take spoken with it.

The gesture layer synthesizes no speech itself: the caller passes a `TakeSpeaker` (the g1talk
CLI passes one built on agent.speech.tts's piper voice). Its contract:

- `name`: the voice's file name, recorded in each take's source;
- `voice_for(seed)` gives a `SentenceVoice` whose random noise is a function of `seed` alone,
  so the same take seed gives the same audio, word timings and stress on every run;
- `SentenceVoice.speak(text, length_scale)` returns a `SpokenSentence`: mono float audio at
  `sample_rate` and its words (`SpokenWord`: times in seconds from the sentence's start, the
  stressed vowel's time and the stress level 2/1/0), sentences of a take spoken in order.

`SpeakerFactory` builds a speaker from a voice file (None: its default voice) in each worker
process, so it must be picklable (a module-level class or function). `speak_take` strings a
plan's sentences together with its pauses, counting time in samples so times are exact, at
the plan's loudness (`gain_db`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gesture.corpus.plan import TakePlan


class SpokenWord(Protocol):
    """One spoken word; `stress` is 2 primary, 1 secondary, 0 unstressed."""

    @property
    def text(self) -> str: ...
    @property
    def start(self) -> float: ...
    @property
    def end(self) -> float: ...
    @property
    def stress_time(self) -> float: ...
    @property
    def stress(self) -> int: ...

    def shifted(self, offset: float) -> SpokenWord: ...


@dataclass(frozen=True)
class StressedWord:
    """A `SpokenWord` read back from a corpus take (its recorded word row)."""

    text: str
    start: float
    end: float
    stress_time: float
    stress: int = 0

    def shifted(self, offset: float) -> StressedWord:
        return StressedWord(self.text, self.start + offset, self.end + offset,
                            self.stress_time + offset, self.stress)  # fmt: skip


class SpokenSentence(Protocol):
    """One synthesized sentence: mono float audio and its words."""

    @property
    def audio(self) -> np.ndarray: ...
    @property
    def words(self) -> Sequence[SpokenWord]: ...


class SentenceVoice(Protocol):
    """A voice seeded for one take; it speaks the take's sentences one after the other."""

    @property
    def sample_rate(self) -> int: ...

    def speak(self, text: str, length_scale: float) -> SpokenSentence: ...


class TakeSpeaker(Protocol):
    """Reproducible speech for the bootstrap corpus (see the module docstring)."""

    @property
    def name(self) -> str: ...

    def voice_for(self, seed: int) -> SentenceVoice: ...


SpeakerFactory = Callable[[str | None], TakeSpeaker]


@dataclass
class SpokenTake:
    audio: np.ndarray  # float32 mono
    sample_rate: int
    words: list  # SpokenWord, absolute times
    sentences: list[dict]  # text, start, end

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate


def speak_take(plan: TakePlan, speaker: TakeSpeaker) -> SpokenTake:
    """Synthesize the take's sentences with its pauses; times are exact sample counts."""
    voice = speaker.voice_for(plan.seed)
    rate = int(voice.sample_rate)
    pieces = [np.zeros(int(round(plan.lead * rate)), np.float32)]
    samples = len(pieces[0])
    words, spans = [], []
    for k, (text, scale) in enumerate(zip(plan.sentences, plan.length_scales)):
        utt = voice.speak(text, scale)
        start = samples / rate
        words += [w.shifted(start) for w in utt.words]
        pieces.append(utt.audio.astype(np.float32))
        samples += len(utt.audio)
        spans.append({"text": text, "start": round(start, 4), "end": round(samples / rate, 4)})
        pause = plan.gaps[k] if k < len(plan.gaps) else plan.tail
        pieces.append(np.zeros(int(round(pause * rate)), np.float32))
        samples += len(pieces[-1])
    audio = np.concatenate(pieces) * np.float32(10.0 ** (plan.gain_db / 20.0))
    return SpokenTake(np.clip(audio, -1.0, 1.0), rate, words, spans)
