"""The speech benchmark (`g1talk bench tts`): speed and timing sanity of the TTS.

Over the 20 shipped sentences (`agent/data/tts_sentences.txt`), voice loaded and warm: the real-
time factor, the words timed and whether every word's times are monotonic and inside its audio;
the first-audio latency is the median over `repeats` runs of the first 12-word sentence.
"""

from __future__ import annotations

import statistics
import time
from importlib import resources
from pathlib import Path

from agent.speech.errors import TTSError
from agent.speech.phrasing import text_words
from agent.speech.text_normalization import normalize_text
from agent.speech.tts import TTS
from agent.speech.utterance import assemble, timings_monotonic

BENCH_SENTENCES = "tts_sentences.txt"
FIRST_AUDIO_WORDS = 12  # the latency sentence is the first one with this many words


def bench_sentences() -> list[str]:
    text = resources.files("agent.data").joinpath(BENCH_SENTENCES).read_text(encoding="utf-8")
    return [line.strip() for line in text.splitlines() if line.strip()]


def run_tts_bench(voice: Path | None = None, repeats: int = 3) -> tuple[dict, str]:
    """(metrics, a one-line summary for people)."""
    sentences = bench_sentences()
    latency_text = next(
        (s for s in sentences if len(text_words(normalize_text(s))) == FIRST_AUDIO_WORDS), None
    )
    if latency_text is None:
        raise TTSError(f"{BENCH_SENTENCES} has no {FIRST_AUDIO_WORDS}-word sentence")
    t0 = time.perf_counter()
    tts = TTS(voice)
    load_s = time.perf_counter() - t0
    tts.synthesize("Warm up the voice.")  # the first ONNX run allocates; a chat turn never pays it
    audio_s = compute_s = 0.0
    n_words = 0
    monotonic = True
    for s in sentences:
        t0 = time.perf_counter()
        utt = assemble(tts.stream(s), tts.sample_rate)
        compute_s += time.perf_counter() - t0
        audio_s += utt.duration
        n_words += len(utt.words)
        monotonic &= timings_monotonic(utt.words, utt.duration)
    firsts = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        stream = tts.stream(latency_text)
        next(stream)
        firsts.append(time.perf_counter() - t0)
        stream.close()
    metrics = {
        "rtf": round(audio_s / compute_s, 2),
        "first_audio_ms": round(1000 * statistics.median(firsts), 1),
        "words": n_words,
        "timing_monotonic": bool(monotonic),
    }
    note = (f"{len(sentences)} sentences: {audio_s:.1f} s of audio in {compute_s:.2f} s; voice "
            f"load {load_s:.1f} s; first audio of {latency_text!r}: "
            + ", ".join(f"{1000 * f:.0f}" for f in firsts) + " ms")  # fmt: skip
    return metrics, note
