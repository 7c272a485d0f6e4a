"""What synthesis produces: words with times, streamed chunks, a whole utterance, WAV files.

`Word` is one spoken word with its start, end and stress time (where a gesture stroke should
hit); `SpeechChunk` is one synthesized phrase as it streams out, its word times absolute;
`assemble` joins chunks into an `Utterance` (audio, words, sentences). `timings_monotonic`
checks word times are ordered and inside the audio; `write_wav` writes 16-bit mono PCM.
"""

from __future__ import annotations

import wave
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.speech.errors import TTSError


@dataclass(frozen=True)
class Word:
    """One spoken word; times in seconds from the start of the utterance.

    `stress` is 2 for espeak's primary stress, 1 for secondary, 0 for an unstressed word (its
    `stress_time` is then the centre of its first vowel). `aligned` is False when the times come
    from the count-based fallback instead of piper's alignments.
    """

    text: str
    start: float
    end: float
    stress_time: float
    stress: int = 0
    aligned: bool = True

    def shifted(self, offset: float) -> Word:
        return Word(
            self.text,
            self.start + offset,
            self.end + offset,
            self.stress_time + offset,
            self.stress,
            self.aligned,
        )


@dataclass
class SpeechChunk:
    """One synthesized phrase as it leaves the generator; word times are absolute."""

    index: int
    sentence_index: int
    text: str
    audio: np.ndarray
    sample_rate: int
    offset: float
    words: list[Word]
    compute_s: float = 0.0

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate

    @property
    def end(self) -> float:
        return self.offset + self.duration


@dataclass(frozen=True)
class Sentence:
    """One sentence of an utterance: its text, its span in seconds and its words."""

    text: str
    start: float
    end: float
    words: tuple[Word, ...]


@dataclass
class Utterance:
    """A whole spoken reply: mono float32 audio in [-1, 1] and its words and sentences."""

    audio: np.ndarray
    sample_rate: int
    words: list[Word]
    sentences: list[Sentence] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate

    @property
    def text(self) -> str:
        return " ".join(s.text for s in self.sentences)

    def save_wav(self, path: str | Path) -> Path:
        return write_wav(path, self.audio, self.sample_rate)

    def words_json(self) -> list[dict]:
        return [
            {
                "text": w.text,
                "start": round(w.start, 4),
                "end": round(w.end, 4),
                "stress_time": round(w.stress_time, 4),
                "stress": w.stress,
                "aligned": w.aligned,
            }
            for w in self.words
        ]


def timings_monotonic(words: Sequence[Word], duration: float | None = None) -> bool:
    """True when each word has start <= stress <= end, none overlap, and all lie in the audio."""
    eps = 1e-6
    prev_end = 0.0
    for w in words:
        if not (w.start - eps <= w.stress_time <= w.end + eps) or w.start < prev_end - eps:
            return False
        if w.start < -eps or w.end < w.start - eps:
            return False
        prev_end = w.end
    return duration is None or prev_end <= duration + eps


def write_wav(path: str | Path, audio: np.ndarray, sample_rate: int) -> Path:
    """Write mono float audio as 16-bit PCM WAV."""
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise TTSError(f"cannot write {path}: folder {path.parent} does not exist")
    pcm = (np.clip(np.asarray(audio, dtype=np.float32), -1.0, 1.0) * 32767.0).astype("<i2")
    with wave.open(str(path), "wb") as f:
        f.setnchannels(1)
        f.setsampwidth(2)
        f.setframerate(int(sample_rate))
        f.writeframes(pcm.tobytes())
    return path


def assemble(chunks: Iterator[SpeechChunk] | Sequence[SpeechChunk], sample_rate: int) -> Utterance:
    """Join streamed chunks into one utterance with per-sentence spans."""
    chunks = list(chunks)
    audio = (
        np.concatenate([c.audio for c in chunks]).astype(np.float32)
        if chunks
        else np.zeros(0, dtype=np.float32)
    )
    words = [w for c in chunks for w in c.words]
    sentences = []
    for k in sorted({c.sentence_index for c in chunks}):
        part = [c for c in chunks if c.sentence_index == k]
        sentences.append(
            Sentence(
                text=" ".join(c.text for c in part),
                start=part[0].offset,
                end=part[-1].end,
                words=tuple(w for c in part for w in c.words),
            )
        )
    return Utterance(audio=audio, sample_rate=sample_rate, words=words, sentences=sentences)
