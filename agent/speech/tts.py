"""Text to speech with piper, streamed phrase by phrase, with word timings.

`TTS.stream(text)` normalizes the text (agent.speech.text_normalization), splits it into
sentences and each sentence into phrases (agent.speech.phrasing), then synthesizes one phrase at
a time: a caller can play phrase 1 while phrase 3 is still being computed. Each `SpeechChunk`
carries float32 audio and `Word`s with absolute times (agent.speech.word_timing);
`TTS.synthesize(text)` joins them into one `Utterance`. `get_tts` shares one TTS per voice in a
process, so the voice loads once.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from agent.speech.errors import NothingToSayError
from agent.speech.phrasing import split_phrases, split_sentences, text_words
from agent.speech.text_normalization import normalize_text
from agent.speech.utterance import SpeechChunk, Utterance, Word, assemble
from agent.speech.voice import load_voice_file, resolve_voice_path
from agent.speech.word_timing import (
    STRESS_PRIMARY,
    STRESS_SECONDARY,
    Segment,
    aligned_segments,
    fallback_segments,
    is_sound,
    voiced_span,
    words_from_segments,
)


class TTS:
    """A piper voice that speaks text phrase by phrase with word timings."""

    def __init__(
        self,
        voice: str | Path | None = None,
        alignments: bool = True,
        length_scale: float | None = None,
        split_phrases: bool = True,
    ) -> None:
        self.voice_path = resolve_voice_path(voice)
        self.alignments = alignments
        self.split = split_phrases
        self.voice = load_voice_file(str(self.voice_path), alignments)
        self.sample_rate = int(self.voice.config.sample_rate)
        from piper import SynthesisConfig

        self._syn_config = SynthesisConfig(length_scale=length_scale)
        self._count_cache: dict[str, int] = {}

    def _count_phonemes(self, word: str) -> int:
        if word not in self._count_cache:
            phonemes = [p for sent in self.voice.phonemize(word) for p in sent]
            self._count_cache[word] = sum(
                1
                for p in phonemes
                if is_sound(p) and p not in (STRESS_PRIMARY, STRESS_SECONDARY)
            )
        return self._count_cache[word]

    def _phrase_audio(self, phrase: str) -> tuple[np.ndarray, list[Word]]:
        """Audio and phrase-relative words; piper may cut a phrase into several chunks."""
        pieces: list[np.ndarray] = []
        segs: list[Segment] = []
        offset = 0.0
        any_fallback = False
        for chunk in self.voice.synthesize(
            phrase, syn_config=self._syn_config, include_alignments=self.alignments
        ):
            audio = np.asarray(chunk.audio_float_array, dtype=np.float32).reshape(-1)
            if chunk.phoneme_alignments:
                local = aligned_segments(chunk.phoneme_alignments, self.sample_rate)
            else:
                local = fallback_segments(chunk.phonemes, audio, self.sample_rate)
                any_fallback = True
            segs += [Segment(s.phoneme, s.start + offset, s.end + offset) for s in local]
            segs.append(
                Segment(
                    "$",
                    offset + len(audio) / self.sample_rate,
                    offset + len(audio) / self.sample_rate,
                )
            )
            pieces.append(audio)
            offset += len(audio) / self.sample_rate
        audio = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.float32)
        span = voiced_span(audio, self.sample_rate) if len(audio) else (0.0, 0.0)
        words = words_from_segments(
            text_words(phrase), segs, self._count_phonemes, span, aligned=not any_fallback
        )
        return audio, words

    def plan(self, text: str) -> list[tuple[int, str]]:
        """(sentence index, phrase) in speaking order, after normalization."""
        sentences = split_sentences(normalize_text(text))
        if not sentences:
            raise NothingToSayError(f"nothing to say: {text.strip()!r} has no speakable words")
        out = []
        for k, sentence in enumerate(sentences):
            for phrase in split_phrases(sentence) if self.split else [sentence]:
                out.append((k, phrase))
        return out

    def stream(self, text: str) -> Iterator[SpeechChunk]:
        """Synthesize lazily: each chunk is computed only when the caller asks for it."""
        offset = 0.0
        for index, (sentence_index, phrase) in enumerate(self.plan(text)):
            t0 = time.perf_counter()
            audio, words = self._phrase_audio(phrase)
            compute = time.perf_counter() - t0
            yield SpeechChunk(
                index=index,
                sentence_index=sentence_index,
                text=phrase,
                audio=audio,
                sample_rate=self.sample_rate,
                offset=offset,
                words=[w.shifted(offset) for w in words],
                compute_s=compute,
            )
            offset += len(audio) / self.sample_rate

    def synthesize(self, text: str) -> Utterance:
        return assemble(self.stream(text), self.sample_rate)


@functools.lru_cache(maxsize=4)
def get_tts(voice: str | None = None, alignments: bool = True) -> TTS:
    """A shared TTS per voice, so the voice loads once per process."""
    return TTS(voice, alignments=alignments)


def speak(text: str, voice: str | Path | None = None) -> Utterance:
    """Say `text` with the shared TTS of `voice` (default: the bundled voice), all at once."""
    return get_tts(None if voice is None else str(voice)).synthesize(text)
