"""Piper TTS: text normalization, word timings, streaming, fallback timings and clear errors."""

from __future__ import annotations

import itertools
import json
import wave
from pathlib import Path

import numpy as np
import pytest

import agent.speech as T
from agent.speech import word_timing
from control.errors import UserError


@pytest.fixture(scope="module")
def voice() -> T.TTS:
    return T.get_tts()  # loads the default voice once for this module


# ----------------------------------------------------------------------------- errors


@pytest.mark.parametrize("text", ["", "   \n\t "])
def test_empty_text_is_a_clear_error(text: str) -> None:
    with pytest.raises(T.NothingToSayError, match="empty") as info:
        T.normalize_text(text)
    assert isinstance(info.value, UserError)


def test_emoji_only_text_is_a_clear_error(voice: T.TTS) -> None:
    with pytest.raises(T.NothingToSayError, match="no speakable words"):
        list(voice.stream("🤖🎉👍🏽 ✨"))


def test_missing_voice_names_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "nobody.onnx"
    with pytest.raises(T.VoiceNotFoundError, match="nobody.onnx") as info:
        T.TTS(missing)
    assert isinstance(info.value, UserError)


def test_voice_without_config_names_the_config(tmp_path: Path) -> None:
    model = tmp_path / "lonely.onnx"
    model.write_bytes(b"not a model")
    with pytest.raises(T.VoiceNotFoundError, match=r"lonely\.onnx\.json"):
        T.TTS(model)


# ----------------------------------------------------------------------------- normalization


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        ("I have 29 motors", "I have twenty nine motors."),
        ("It costs $3.50!", "It costs three dollars and fifty cents!"),
        ("About 75% done", "About seventy five percent done."),
        ("Rock & roll @ home + more", "Rock and roll at home plus more."),
        ("Meet Dr. Smith at 10:05", "Meet Doctor Smith at ten oh five."),
        ("In 1999 and 2005", "In nineteen ninety nine and two thousand five."),
        ("the 21st robot", "the twenty first robot."),
        ("pi is 3.14", "pi is three point one four."),
        ("I am G1 👋🏽 hello", "I am G one hello."),
        ("  lots   of\tspace  ", "lots of space."),
        ("1,000,000 steps", "one million steps."),
    ],
)
def test_normalize_text(raw: str, expected: str) -> None:
    assert T.normalize_text(raw) == expected


def test_number_words() -> None:
    assert T.number_to_words(0) == "zero"
    assert T.number_to_words(115) == "one hundred fifteen"
    assert T.number_to_words(-40) == "minus forty"
    assert T.number_to_words(2_000_017) == "two million seventeen"
    assert T.ordinal_to_words(3) == "third"
    assert T.ordinal_to_words(20) == "twentieth"


def test_sentences_and_phrases() -> None:
    text = T.normalize_text("Hello there. When you wave at me, I will wave back! Ok?")
    assert T.split_sentences(text) == [
        "Hello there.",
        "When you wave at me, I will wave back!",
        "Ok?",
    ]
    assert T.split_phrases("When you wave at me, I will wave back!") == [
        "When you wave at me,",
        "I will wave back!",
    ]
    # Pieces shorter than MIN_PHRASE_WORDS stay with their neighbours.
    assert T.split_phrases("Yes, I can do that.") == ["Yes, I can do that."]


def test_long_unpunctuated_runs_split_at_word_boundaries() -> None:
    from agent.speech.phrasing import MAX_PHRASE_WORDS

    words = [f"word{i}" for i in range(600)]
    phrases = T.split_phrases(" ".join(words) + ".")
    sizes = [len(p.split()) for p in phrases]
    assert max(sizes) <= MAX_PHRASE_WORDS and max(sizes) - min(sizes) <= 1
    assert " ".join(phrases) == " ".join(words) + "."
    # a clause split first, then the long clause in even parts
    long = " ".join(words[:30])
    assert T.split_phrases(f"Well then my friend, {long}.") == [
        "Well then my friend,", " ".join(words[:15]), " ".join(words[15:30]) + "."]


def test_fused_and_split_words_match_by_phoneme_counts() -> None:
    # words: "of"(2) "the"(2) "weather"(4); groups: "ofthe"(5) "weather"(4)
    assert word_timing.match_words_to_groups([2, 2, 4], [5, 4]) == [(0, 2, 0, 1), (2, 3, 1, 2)]
    # one word said as two groups
    assert word_timing.match_words_to_groups([3, 6], [3, 3, 3]) == [(0, 1, 0, 1), (1, 2, 1, 3)]


# ----------------------------------------------------------------------------- synthesis


def test_timings_are_monotonic_and_cover_the_audio(voice: T.TTS) -> None:
    text = "Hello there, my name is G1. I like three apples, and I love to talk with people!"
    utt = voice.synthesize(text)
    expected = [w for s in T.split_sentences(T.normalize_text(text)) for w in T.text_words(s)]
    assert [w.text for w in utt.words] == expected
    assert utt.audio.dtype == np.float32 and utt.sample_rate == 22050
    assert np.abs(utt.audio).max() <= 1.0
    assert T.timings_monotonic(utt.words, utt.duration)
    assert all(w.aligned for w in utt.words)
    assert all(w.end > w.start for w in utt.words)
    # Speech starts right away and the last word ends just before the trailing pause.
    assert utt.words[0].start < 0.25
    assert utt.words[-1].end > utt.duration - 0.6
    # The words fill the voiced audio: gaps between words are short pauses, not holes.
    covered = sum(w.end - w.start for w in utt.words)
    assert covered > 0.6 * (utt.words[-1].end - utt.words[0].start)
    assert len(utt.sentences) == 2
    for s in utt.sentences:
        assert all(s.start <= w.start and w.end <= s.end for w in s.words)
    assert sum(len(s.words) for s in utt.sentences) == len(utt.words)


def test_stress_marks_give_stress_times(voice: T.TTS) -> None:
    utt = voice.synthesize("The wonderful robot understands everything.")
    by_text = {w.text: w for w in utt.words}
    for content in ("wonderful", "robot", "understands", "everything"):
        assert by_text[content].stress == 2
    assert by_text["The"].stress == 0
    for w in utt.words:
        assert w.start <= w.stress_time <= w.end
    # "understands" is stressed on its last syllable, "wonderful" on its first.
    u, wf = by_text["understands"], by_text["wonderful"]
    assert (u.stress_time - u.start) / (u.end - u.start) > 0.5
    assert (wf.stress_time - wf.start) / (wf.end - wf.start) < 0.5


def test_word_time_moves_when_text_before_it_grows(voice: T.TTS) -> None:
    short = voice.synthesize("I see the robot.")
    longer = voice.synthesize("Yesterday afternoon, after a very long walk, I see the robot.")
    t_short = next(w for w in short.words if w.text == "robot")
    t_long = next(w for w in longer.words if w.text == "robot")
    assert t_long.start > t_short.start + 1.0
    assert t_long.stress_time > t_short.stress_time + 1.0
    # Its own length stays about the same: only the words before it moved it.
    assert abs((t_long.end - t_long.start) - (t_short.end - t_short.start)) < 0.2


def test_stream_synthesizes_lazily(voice: T.TTS, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    real = voice._phrase_audio

    def counting(phrase: str):
        calls.append(phrase)
        return real(phrase)

    monkeypatch.setattr(voice, "_phrase_audio", counting)
    stream = voice.stream("First one is here. Second one is here. Third one is here.")
    first = next(stream)
    assert calls == ["First one is here."]
    assert first.offset == 0.0 and first.words[0].text == "First"
    rest = list(stream)
    assert len(calls) == 3 and [c.index for c in rest] == [1, 2]
    chunks = [first, *rest]
    for a, b in itertools.pairwise(chunks):
        assert b.offset == pytest.approx(a.end)
        assert b.words[0].start >= a.end - 1e-9  # word times are absolute


def test_fallback_timings_without_alignments(voice: T.TTS) -> None:
    phrase = "My arms have seven joints each, so I can move them freely."
    chunk = next(iter(voice.voice.synthesize(phrase, include_alignments=True)))
    assert chunk.phoneme_alignments, "the default voice has alignments"
    sr = chunk.sample_rate
    audio = chunk.audio_float_array
    words = T.text_words(phrase)
    span = word_timing.voiced_span(audio, sr)
    aligned_segs = word_timing.aligned_segments(chunk.phoneme_alignments, sr)
    fallback_segs = word_timing.fallback_segments(chunk.phonemes, audio, sr)
    count = voice._count_phonemes
    aligned = word_timing.words_from_segments(words, aligned_segs, count, span, True)
    fallback = word_timing.words_from_segments(words, fallback_segs, count, span, False)
    assert [w.text for w in fallback] == words
    assert T.timings_monotonic(fallback, len(audio) / sr)
    assert not any(w.aligned for w in fallback)
    assert fallback[0].start == pytest.approx(span[0]) and fallback[-1].end <= span[1] + 1e-6
    # Counting phonemes lands within a syllable or so of the real alignment.
    err = np.mean([abs(a.start - f.start) for a, f in zip(aligned, fallback)])
    assert err < 0.15


def test_wav_and_words_json(voice: T.TTS, tmp_path: Path) -> None:
    utt = voice.synthesize("Short and sweet.")
    path = utt.save_wav(tmp_path / "out.wav")
    with wave.open(str(path)) as f:
        assert f.getframerate() == utt.sample_rate and f.getnchannels() == 1
        assert f.getnframes() == len(utt.audio)
    rows = json.loads(json.dumps(utt.words_json()))
    assert [r["text"] for r in rows] == ["Short", "and", "sweet"]
    with pytest.raises(T.TTSError, match="does not exist"):
        T.write_wav(tmp_path / "no" / "such" / "x.wav", utt.audio, utt.sample_rate)


@pytest.mark.slow
def test_speak_and_features_commands(voice: T.TTS, tmp_path: Path) -> None:
    import typer
    from typer.testing import CliRunner

    from agent.cli import speech

    app, bench, train = typer.Typer(), typer.Typer(), typer.Typer()
    speech.register(app, bench, train)
    app.add_typer(bench, name="bench")
    wav = tmp_path / "hi.wav"
    runner = CliRunner()
    res = runner.invoke(app, ["speak", "Hello there, nice to meet you.", "-o", str(wav),
                              "--words", "--mute"])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "nice" in res.output and wav.is_file()
    assert speech.words_json_path(wav).is_file()
    npz, png = tmp_path / "hi.npz", tmp_path / "hi.png"
    res = runner.invoke(app, ["features", str(wav), "-o", str(npz), "--plot", str(png)])
    assert res.exit_code == 0, res.output
    assert npz.is_file() and png.stat().st_size > 10_000
    with np.load(npz) as z:
        assert list(z["word_text"]) == ["Hello", "there", "nice", "to", "meet", "you"]
    res = runner.invoke(app, ["speak", "🤖", "--mute"])
    assert isinstance(res.exception, UserError)


def test_playback_without_device_reports_once(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from agent.speech import audio_out as playback

    # A missing PortAudio library shows up as a failing import: detected, not raised.
    monkeypatch.setitem(sys.modules, "sounddevice", None)
    device = playback.output_device.__wrapped__()
    assert not device.available and "sounddevice unavailable" in device.name

    monkeypatch.setattr(playback, "output_device", lambda: device)
    monkeypatch.setattr(playback, "_reported", False)
    messages: list[str] = []
    first, second = playback.Player(report=messages.append), playback.Player(report=messages.append)
    assert not first.playing and not first.play(np.zeros(100, np.float32), 22050)
    second.play_all([(np.zeros(10, np.float32), 22050)])
    assert len(messages) == 1 and "not played" in messages[0]
    muted = playback.Player(mute=True, report=messages.append)
    assert not muted.play(np.zeros(10, np.float32), 22050) and len(messages) == 1
