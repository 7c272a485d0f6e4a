"""A piper voice whose noise is seeded per take, for the reproducible bootstrap corpus.

`SeededPiperSpeaker` is the `gesture.corpus.TakeSpeaker` the agent passes to
`gesture.corpus.bootstrap`: it is picklable (each worker process builds its own sessions) and
gives, for one seed, the same audio, word timings and stress on every run.
"""

from __future__ import annotations

import json
from pathlib import Path

from agent.speech.errors import TTSError
from agent.speech.tts import TTS
from agent.speech.voice import resolve_voice_path


class SeededPiperSpeaker:
    """A gesture.corpus.TakeSpeaker on piper: a voice whose noise is seeded per take.

    piper's VITS model draws noise from RandomNormalLike nodes. Each take gets a fresh ONNX
    session whose random nodes carry seeds derived from the take's seed, so a seed gives the
    same audio, word timings and stress on every run; the take's sentences are spoken in order
    through agent.speech's TTS (word timings from piper's alignments), one TTS per speaking rate.
    """

    _RANDOM_OPS = ("RandomNormalLike", "RandomNormal", "RandomUniformLike", "RandomUniform")

    def __init__(self, voice: str | Path | None = None):
        import onnx
        from piper.config import PiperConfig
        from piper.patch_voice_with_alignment import add_alignment_output

        self.path = resolve_voice_path(voice)
        self.name = self.path.name
        try:
            self._model = onnx.load(str(self.path))
        except Exception as exc:  # onnx raises DecodeError and friends for a foreign file
            raise TTSError(f"cannot load piper voice {self.path}: {exc}") from None
        try:
            add_alignment_output(self._model)
        except ValueError:
            pass  # the file is patched already
        self._random = [n for n in self._model.graph.node if n.op_type in self._RANDOM_OPS]
        config = json.loads(Path(f"{self.path}.json").read_text(encoding="utf-8"))
        self._config = PiperConfig.from_dict(config)
        self._tts: dict[float, object] = {}

    def voice_for(self, seed: int) -> _SeededTakeVoice:
        """The voice of one take: a PiperVoice whose noise is a function of `seed`."""
        return _SeededTakeVoice(self, self._piper_voice(seed))

    def _piper_voice(self, seed: int):
        """A PiperVoice whose noise is a function of `seed` (one ONNX session per call)."""
        import onnx
        import onnxruntime
        from piper import PiperVoice

        for k, node in enumerate(self._random):
            keep = [a for a in node.attribute if a.name != "seed"]
            del node.attribute[:]
            node.attribute.extend(keep)
            # ONNX keeps the seed as a float32: stay below 2**24 so it is exact.
            node.attribute.append(onnx.helper.make_attribute("seed", float((seed + 7919 * k) % 2**24)))
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1  # one core per worker; the pool uses the others
        options.inter_op_num_threads = 1
        session = onnxruntime.InferenceSession(
            self._model.SerializeToString(), sess_options=options,
            providers=["CPUExecutionProvider"],
        )  # fmt: skip
        return PiperVoice(config=self._config, session=session)

    def tts(self, length_scale: float, voice):
        """agent.speech.TTS at a speaking rate, speaking with the PiperVoice `voice`."""
        if length_scale not in self._tts:
            self._tts[length_scale] = TTS(self.path, alignments=True, length_scale=length_scale)
        tts = self._tts[length_scale]
        tts.voice = voice
        return tts


class _SeededTakeVoice:
    """gesture.corpus.SentenceVoice: one take's seeded PiperVoice, sentence after sentence."""

    def __init__(self, speaker: SeededPiperSpeaker, voice):
        self._speaker = speaker
        self._voice = voice
        self.sample_rate = int(voice.config.sample_rate)

    def speak(self, text: str, length_scale: float):
        """An agent.speech.Utterance: float32 audio and Words with stress."""
        return self._speaker.tts(length_scale, self._voice).synthesize(text)
