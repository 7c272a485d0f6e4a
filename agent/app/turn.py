"""One spoken turn: the text, speech and motion stages and the stepping that plays them out.

A `Turn` runs on a `Session` (which owns the robot, the reference and the recording). Its three
stages run on the session's threads, joined by queues:

    text    (LLM tokens -> cleaned sentences; a robot turn's text as it is)
    speech  (piper: sentence -> phrases with audio and word times, shifted to turn time)
    motion  (GestureSynthesizer: phrase -> the reference motion of exactly that phrase)

and the main thread consumes the motion queue: it appends each phrase's motion to the session's
reference, logs words and gestures, and steps the robot through what is there. In real time a
robot cannot wait: when the next phrase is late, the robot holds the pose the reference ends on,
frame by frame, and the rest of the turn (motion, audio, words, gestures) comes that much
later. `Turn.run` returns the `TurnResult` also when the turn is interrupted (Ctrl-C, a stage's
error): what was said by then is kept and the recording gets its audio.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
from collections.abc import Callable
from concurrent.futures import wait as wait_futures
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from agent.app.llm import FALLBACK_REPLY
from agent.app.persona import FALLBACK_LINE, Persona, acknowledgement
from agent.app.streaming import POLL_S, ReplyStreamer, run_stage, stage_items, timed
from agent.speech import NothingToSayError, assemble
from control.errors import UserError
from control.reference import FUTURE_FRAMES

HOLD_POLL_S = 0.005  # real time: a late phrase is noticed within this, well inside a frame


class SessionError(UserError):
    """A turn that cannot be spoken or a session option that cannot be used."""


@dataclass
class TurnResult:
    index: int
    role: str  # "user" (the LLM answered) or "robot"
    prompt: str  # the user's message, or the robot line
    reply: str  # what the robot said
    start: float  # session time the speech starts, s
    speech_s: float
    wall_s: float  # the whole turn, from its text to the last frame stepped
    first_audio_s: float | None  # wall time to the first phrase's audio
    first_motion_s: float | None  # wall time to the first phrase's reference motion
    llm_tokens: int = 0
    llm_s: float = 0.0
    # Wall seconds each stage spent working (not waiting for its input) in this turn:
    # where a turn's time goes, summed by `g1talk bench turn`.
    stage_s: dict = field(default_factory=dict)
    raw_reply: str = ""  # the LLM's text before cleaning
    gestures: list = field(default_factory=list)  # (session time of the stroke, GestureEvent)
    falls: int = 0
    words: int = 0
    request: object | None = None  # the gesture the user asked for (GestureRequest), if any
    persona_repairs: list = field(default_factory=list)  # sentences repaired or dropped

    @property
    def rtf(self) -> float:
        return self.speech_s / self.wall_s if self.wall_s > 0 else float("inf")


@dataclass
class TurnCallbacks:
    """Hooks for a user interface; each runs on the main thread except `on_token`."""

    on_token: Callable[[str], None] | None = None  # raw LLM text as it streams (text thread)
    on_sentence: Callable[[str], None] | None = None
    on_gesture: Callable[[float, object], None] | None = None
    on_event: Callable[[float, str, str], None] | None = None  # (time, kind, text)


class TurnHost(Protocol):
    """What a turn uses of its session (agent.app.session.Session): models, robot, recording."""

    fps: float
    synthesizer: object
    requests: object  # gesture.retrieval.RequestDetector
    llm: object
    tts: object
    reference: object  # control.reference.ReferenceStream
    recorder: object | None
    player: object | None
    stage_pool: object  # concurrent.futures.ThreadPoolExecutor
    turns: list

    def log_event(self, t: float, text: str, kind: str = "info", level: str = "INFO") -> None: ...

    def append_rest(self, seconds: float) -> None: ...

    def step_to(self, k_end: int, callbacks=None, on_frame=None) -> int: ...

    def halt(self) -> None: ...

    def resume(self) -> None: ...


@dataclass
class _Stats:
    first_audio: float | None = None
    first_motion: float | None = None
    llm_s: float = 0.0
    tokens: int = 0
    raw: str = ""
    busy: dict = field(default_factory=lambda: {"speech": 0.0, "gestures": 0.0, "physics": 0.0})


class Turn:
    """One turn of `session`: `role` "user" (the LLM answers `text`) or "robot" (says it)."""

    def __init__(self, session: TurnHost, role: str, text: str,
                 callbacks: TurnCallbacks | None, pause: float) -> None:  # fmt: skip
        self.session, self.role, self.text, self.pause = session, role, text, pause
        self.cb = callbacks or TurnCallbacks()
        self.synth = session.synthesizer  # loaded before the clock starts
        self.llm = session.llm if role == "user" else None
        self.stop = threading.Event()  # this turn's stages end when it is set (never cleared)
        self.wall0 = time.perf_counter()
        self.stats = _Stats()
        self.streamer = ReplyStreamer()
        self.result = TurnResult(len(session.turns), role, text, "", 0.0, 0.0, 0.0, None, None)
        self.chunks: list = []
        self.t_turn: float | None = None  # session time the speech starts
        self.k0 = 0  # its frame
        self.audio_start: dict[int, object] = {}  # real-time: frame -> chunk to play there
        self.held = 0  # real-time: frames held so far waiting for late phrases
        self.chunk_held: list[int] = []  # `held` when each phrase was played
        # A gesture the user asks for is made while the robot answers (user turns only).
        self.request = session.requests.detect(text) if role == "user" else None
        self.result.request = self.request
        self.persona = Persona(text, requested=self.request is not None)

    # ------------------------------------------------------------------ stages (threads)
    def text_stage(self, put) -> None:
        if self.role == "robot":
            put(self.text)
            self.streamer.sent.append(self.text)
            return
        llm, streamer, persona = self.llm, self.streamer, self.persona
        t0 = time.perf_counter()
        ack = acknowledgement(self.result.index) if self.request is not None else ""
        if ack:
            put(persona.accept(ack))  # said first: the gesture's stroke lands on it
            if self.cb.on_token is not None:
                self.cb.on_token(ack)

        def say(sentence: str) -> None:
            if ack and sentence == FALLBACK_REPLY:
                return  # the LLM wrote nothing after the acknowledgement: that says enough
            spoken = persona.repair(sentence)
            if spoken is not None:
                put(spoken)

        # The LLM answers the message itself; only what it says against the gesture is dropped.
        pieces = llm.stream(self.text)
        try:
            for piece in pieces:
                if self.stop.is_set():
                    break
                if self.cb.on_token is not None:
                    self.cb.on_token(piece)
                for sentence in streamer.feed(piece):
                    say(sentence)
                if streamer.full:
                    break
        finally:
            pieces.close()
        for sentence in streamer.finish(truncated=llm.last_finish == "length"):
            say(sentence)
        if not persona.said:  # every sentence repaired away: still answer
            put(persona.accept(FALLBACK_LINE))
        self.stats.llm_s = time.perf_counter() - t0
        self.stats.tokens = llm.last_tokens
        self.stats.raw = streamer.raw
        self.result.persona_repairs = list(persona.repairs)
        llm.remember(self.text, " ".join(persona.said))

    def speech_stage(self, put, sentences: queue.Queue) -> None:
        tts = self.session.tts
        offset, said = 0.0, 0  # turn time where the next sentence starts; phrases so far
        for s_index, sentence in enumerate(stage_items(sentences, self.stop)):
            try:
                tts.plan(sentence)  # raises now (not mid-stream) if nothing is speakable
            except NothingToSayError:
                continue
            start = offset
            for chunk in timed(tts.stream(sentence), self.stats.busy, "speech"):
                if self.stop.is_set():
                    return
                shifted = dataclasses.replace(
                    chunk, index=said, sentence_index=s_index, offset=chunk.offset + start,
                    words=[w.shifted(start) for w in chunk.words])  # fmt: skip
                if self.stats.first_audio is None:
                    self.stats.first_audio = time.perf_counter() - self.wall0
                put(shifted)
                said += 1
                offset = shifted.end
        if not said:
            raise SessionError(f"nothing to say in {self.text!r}" if self.role == "robot"
                               else "the reply has no speakable words")  # fmt: skip

    def motion_stage(self, put, phrases: queue.Queue) -> None:
        asked = self.request.label if self.request is not None else None
        turn, busy = self.synth.turn(requested=asked), self.stats.busy
        for chunk in stage_items(phrases, self.stop):
            t0 = time.perf_counter()
            piece = turn.add(chunk)
            busy["gestures"] += time.perf_counter() - t0
            if self.stats.first_motion is None:
                self.stats.first_motion = time.perf_counter() - self.wall0
            put((chunk, piece))
        if not self.stop.is_set():
            t0 = time.perf_counter()
            piece = turn.finish()
            busy["gestures"] += time.perf_counter() - t0
            put((None, piece))

    # ------------------------------------------------------------------ the main thread
    def run(self) -> TurnResult:
        session = self.session
        q_text: queue.Queue = queue.Queue()
        q_speech: queue.Queue = queue.Queue()
        q_motion: queue.Queue = queue.Queue()
        pool = session.stage_pool
        threads = [run_stage(pool, self.text_stage, q_text),
                   run_stage(pool, lambda put: self.speech_stage(put, q_text), q_speech),
                   run_stage(pool, lambda put: self.motion_stage(put, q_speech), q_motion)]
        session.turns.append(self.result)
        interrupted = False
        try:
            waiting, poll = None, POLL_S
            if session.player is not None:
                waiting, poll = self._idle_while_waiting, HOLD_POLL_S
            for chunk, piece in stage_items(q_motion, self.stop, waiting, poll):
                self._play(chunk, piece)
            wait_futures(threads, timeout=5.0)
        except BaseException:
            interrupted = True  # Ctrl-C or a stage's error: stop the stages, keep what was said
            self.stop.set()
            session.halt()
            raise
        finally:
            self._finish()
            if interrupted:
                wait_futures(threads, timeout=2.0)
                session.resume()  # the session itself can go on (or close) after this turn
        return self.result

    def _idle_while_waiting(self) -> None:
        """Real-time: the robot stands on at rest while the reply is being written, and holds
        its pose for a frame when the next phrase is late."""
        session = self.session
        if self.t_turn is None:
            session.append_rest(POLL_S)
        else:
            session.reference.hold(1)
            self.held += 1
        session.step_to(session.reference.end, self.cb)

    def _play(self, chunk, piece) -> None:
        """One phrase's motion (chunk None: the return to rest) onto the reference, stepped."""
        session, result = self.session, self.result
        fps = session.fps
        if self.t_turn is None:
            # Speech starts at the turn's first frame, or after the motion's lead-in
            # (the preparation of a gesture on the first words).
            self.k0 = session.reference.end + int(round(piece.lead_in * fps))
            self.t_turn = result.start = self.k0 / fps
            label = "user" if self.role == "user" else "robot"
            session.log_event(self.t_turn, f"turn {result.index + 1} ({label}): {self.text}",
                              kind="turn")  # fmt: skip
        t_phrase = self.t_turn + self.held / fps  # a late phrase plays later by the frames held
        if chunk is not None:
            self._log_phrase(chunk, t_phrase)
        for ev in piece.events:
            ts = t_phrase + ev.stroke
            result.gestures.append((ts, ev))
            session.log_event(ts, f"{ev.label} on '{ev.anchor_word}' (score {ev.score:.2f})",
                              kind="gesture")  # fmt: skip
            if self.cb.on_gesture is not None:
                self.cb.on_gesture(ts, ev)
        if piece.motion is not None:
            session.reference.append(piece.motion)
        t0 = time.perf_counter()
        hook = self._player_hook()
        if chunk is None:  # the return to rest: add the pause, then step to its end
            session.append_rest(max(self.pause, 0.0) + FUTURE_FRAMES / fps)
            result.falls += session.step_to(session.reference.end - 1 - FUTURE_FRAMES, self.cb,
                                            hook)  # fmt: skip
        else:
            result.falls += session.step_to(session.reference.end, self.cb, hook)
        self.stats.busy["physics"] += time.perf_counter() - t0

    def _log_phrase(self, chunk, t_phrase: float) -> None:
        """Words (at `t_phrase`, the turn's speech start plus the frames held) and audio."""
        session = self.session
        self.chunks.append(chunk)
        self.chunk_held.append(self.held)
        if self.cb.on_sentence is not None:
            self.cb.on_sentence(chunk.text)
        if session.recorder is not None:
            for w in chunk.words:
                session.recorder.log_word(t_phrase + w.start, w.text)
        if session.player is not None:
            self.audio_start[self.k0 + self.held + int(round(chunk.offset * session.fps))] = chunk

    def _player_hook(self) -> Callable[[int], None] | None:
        player = self.session.player
        if player is None:
            return None

        def hook(k: int) -> None:
            chunk = self.audio_start.pop(k, None)
            if chunk is not None:
                player.play(chunk.audio, chunk.sample_rate)

        return hook

    def _finish(self) -> None:
        result, stats, chunks = self.result, self.stats, self.chunks
        result.wall_s = time.perf_counter() - self.wall0
        result.first_audio_s = stats.first_audio
        result.first_motion_s = stats.first_motion
        result.llm_tokens = stats.tokens
        result.llm_s = stats.llm_s
        stages = {"llm": stats.llm_s, **stats.busy}
        result.stage_s = {k: round(v, 4) for k, v in stages.items()}
        result.raw_reply = stats.raw
        result.reply = " ".join(c.text for c in chunks) if chunks else self.streamer.reply
        result.words = sum(len(c.words) for c in chunks)
        if chunks:
            utterance = assemble(chunks, chunks[0].sample_rate)
            result.speech_s = utterance.duration
            recorder = self.session.recorder
            if recorder is not None and self.t_turn is not None:
                audio = played_audio(chunks, self.chunk_held, utterance.sample_rate,
                                     self.session.fps)  # fmt: skip
                recorder.log_audio(self.t_turn, audio, utterance.sample_rate)
        # Frames are sent every FLUSH_FRAMES and on close, not at each turn's end: a flush
        # costs ~45 ms however few frames it holds (two calls per body and joint), and short
        # turns made it 6 % of a turn's wall time.


def played_audio(chunks: list, held: list[int], sample_rate: int, fps: float) -> np.ndarray:
    """A turn's audio as it played in real time: each phrase after the frames the robot held
    (`held[i]` frames before phrase i, counted from the turn's start), silence there."""
    pieces, done = [], 0
    for chunk, frames in zip(chunks, held):
        gap = int(round((frames - done) * sample_rate / fps))
        if gap > 0:
            pieces.append(np.zeros(gap, np.float32))
        pieces.append(np.asarray(chunk.audio, np.float32))
        done = frames
    return np.concatenate(pieces) if pieces else np.zeros(0, np.float32)
