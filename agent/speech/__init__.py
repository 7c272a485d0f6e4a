"""Speech: text to speech with word timings, and speech through the sound card.

    errors.py              TTSError, NothingToSayError, VoiceNotFoundError (all UserErrors)
    text_normalization.py  text into what piper says well (numbers, symbols, abbreviations)
    phrasing.py            sentences, phrases and words of normalized text
    voice.py               finding and loading a piper voice (with phoneme alignments)
    word_timing.py         piper's phonemes into word start, end and stress times
    utterance.py           Word, SpeechChunk, Utterance; joining chunks; WAV files
    tts.py                 TTS: streamed synthesis phrase by phrase
    audio_out.py           Player: plays speech through the sound card, silent without one
"""

from agent.speech.audio_out import OutputDevice, Player, output_device
from agent.speech.errors import NothingToSayError, TTSError, VoiceNotFoundError
from agent.speech.phrasing import MIN_PHRASE_WORDS, split_phrases, split_sentences, text_words
from agent.speech.text_normalization import (
    normalize_text,
    number_to_words,
    ordinal_to_words,
    year_to_words,
)
from agent.speech.tts import TTS, get_tts, speak
from agent.speech.utterance import (
    Sentence,
    SpeechChunk,
    Utterance,
    Word,
    assemble,
    timings_monotonic,
    write_wav,
)
from agent.speech.voice import default_voice_path, load_voice, resolve_voice_path

__all__ = [
    "MIN_PHRASE_WORDS",
    "TTS",
    "NothingToSayError",
    "OutputDevice",
    "Player",
    "Sentence",
    "SpeechChunk",
    "TTSError",
    "Utterance",
    "VoiceNotFoundError",
    "Word",
    "assemble",
    "default_voice_path",
    "get_tts",
    "load_voice",
    "normalize_text",
    "number_to_words",
    "ordinal_to_words",
    "output_device",
    "resolve_voice_path",
    "speak",
    "split_phrases",
    "split_sentences",
    "text_words",
    "timings_monotonic",
    "write_wav",
    "year_to_words",
]
