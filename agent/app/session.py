"""The agent's turn pipeline: LLM -> TTS -> gesture synthesis -> tracker -> sim -> recorder.

A `Session` owns one simulated G1 on one timeline (session time, 50 Hz frames from 0). Each
turn is streamed sentence by sentence through one thread per stage, joined by queues:

    text    (LLM tokens -> cleaned sentences; a robot turn's text as it is)
    speech  (piper: sentence -> phrases with audio and word times, shifted to turn time)
    motion  (GestureSynthesizer: phrase -> the reference motion of exactly that phrase)
    main    (the tracker steps the sim through the reference; the recorder logs it all)

so the robot speaks and moves to sentence 1 while sentence 2 is still being synthesized. The
main thread steps a frame only once the reference exists FUTURE_FRAMES ahead of it (what the
tracker observes), so the physics never depends on thread timing: offline runs are
deterministic. Offline mode steps as fast as it can and only records; real-time mode (`realtime`)
paces the sim on the wall clock, idles at rest while the reply is being written, and plays each
phrase (sounddevice, when an output device exists) when the sim reaches it.

Between turns the robot idles at the standing rest pose. A fall (or an unstable simulation) is
logged as an event; the robot is then reset standing on its soles at the origin, legs at the
home stance and arms where the reference is at that moment, the controller is reset, and the
session goes on.

Recordings are finalized on every exit path, Ctrl-C included: use the session as a context
manager (or call `close()`).
"""

from __future__ import annotations

import dataclasses
import queue
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import wait as wait_futures
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.joints import LEG_JOINTS, home_pose
from control.robot import RobotConfig
from control.motion import G1Motion

FPS = 50.0
FUTURE_FRAMES = 8  # the tracker looks this far ahead (control.rollout.FUTURE_OFFSETS)
FLUSH_FRAMES = 250  # recorder buffers are sent every 5 s of frames
LEAD_IN_S = 0.5  # the robot stands at rest this long before the first turn
TAIL_S = 0.5  # and this long after the last one
_POLL_S = 0.1  # queue waits wake up this often (Ctrl-C, stop requests)


class SessionError(UserError):
    """A turn that cannot be spoken or a session option that cannot be used."""


# ----------------------------------------------------------------------------- options, results


@dataclass(frozen=True)
class SessionConfig:
    controller: str = "policy"  # policy (MotionTracker), baseline, pd
    checkpoint: Path | None = None  # tracker weights (controller "policy")
    voice: str | None = None  # piper .onnx; None: the joe voice
    model: str | Path | None = None  # GGUF path or a known name; None: the default LLM
    prompt_style: str | None = None
    library: Path | None = None  # gesture library folder; None: the built-in one
    beats: bool = True  # Motion-GPT beat gestures (when its checkpoint exists)
    realtime: bool = False
    mute: bool = False  # real-time mode without playing audio
    seed: int = 0
    ghost: bool = True  # record the reference pose as a translucent robot
    # Both cores (idle machine: turn rtf 1.88 vs 1.66, first audio 0.49 vs 0.59 s with one);
    # under load one thread is better, since a spinning llama.cpp thread fights the others.
    llm_threads: int = 2
    robot: RobotConfig = RobotConfig()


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


# ----------------------------------------------------------------------------- reply streaming


_BOUNDARY = re.compile(r"(?<=[.!?])\s+")


class ReplyStreamer:
    """Turns streamed LLM text into cleaned, speakable sentences as soon as each is complete.

    The cleaning is `agent.app.llm.clean_reply` (markup, links, lists, letters, at most 3 sentences
    and 40 words), applied to the complete sentences so far; `full` becomes True when the
    budget is used up, so the caller can stop the model early.
    """

    def __init__(self) -> None:
        self.raw = ""
        self.sent: list[str] = []
        self.full = False

    def feed(self, piece: str) -> list[str]:
        self.raw += piece
        parts = _BOUNDARY.split(self.raw.lstrip())
        if len(parts) < 2:
            return []
        return self._emit(" ".join(parts[:-1]), complete=False)

    def finish(self, truncated: bool = False) -> list[str]:
        """The rest of the reply (a sentence cut off by the token limit goes if others exist)."""
        from agent.app.llm import FALLBACK_REPLY, clean_reply

        text = self.raw.strip()
        if truncated and not re.search(r"[.!?]\s*$", text):
            parts = _BOUNDARY.split(text)
            if len(parts) > 1 or self.sent:
                text = " ".join(parts[:-1])
        new = self._emit(text, complete=True)
        if not self.sent:
            self.sent.append(FALLBACK_REPLY)
            return [FALLBACK_REPLY]
        if self.sent == [FALLBACK_REPLY] and not new and clean_reply(text) != FALLBACK_REPLY:
            return []
        return new

    def _emit(self, text: str, complete: bool) -> list[str]:
        from agent.app.llm import FALLBACK_REPLY, MAX_SENTENCES, clean_reply

        if self.full or not text.strip():
            return []
        cleaned = clean_reply(text)
        if cleaned == FALLBACK_REPLY:
            return []
        sentences = [s for s in _BOUNDARY.split(cleaned) if s.strip()]
        new = sentences[len(self.sent):]
        self.sent += new
        n_raw = len([s for s in _BOUNDARY.split(text.strip()) if s.strip()])
        if len(self.sent) >= MAX_SENTENCES or (not complete and len(sentences) < n_raw):
            self.full = True  # the sentence or word budget is spent
        return new

    @property
    def reply(self) -> str:
        return " ".join(self.sent)


# ----------------------------------------------------------------------------- the reference


class ReferenceStream:
    """The reference the sim follows, as qpos rows (36) at 50 fps, appended piece by piece."""

    def __init__(self) -> None:
        self._rows = np.zeros((0, 36))
        self._base = 0  # global frame index of _rows[0]

    @property
    def end(self) -> int:
        """Global index one past the last frame appended."""
        return self._base + len(self._rows)

    def append(self, motion: G1Motion) -> None:
        m = motion if abs(motion.fps - FPS) < 1e-6 else motion.resample(FPS)
        self._rows = np.concatenate([self._rows, m.qpos()])

    def row(self, k: int) -> np.ndarray:
        i = min(max(k - self._base, 0), len(self._rows) - 1)
        return self._rows[i]

    def frame(self, k: int, root_offset: np.ndarray):
        """The controllers' ReferenceFrame at global frame k (central-difference derivatives)."""
        from control.baseline import ReferenceFrame
        from control.rollout import FUTURE_OFFSETS

        q = [self.row(k + d)[7:] for d in (-1, 0, 1)]
        vel = (q[2] - q[0]) * (FPS / 2.0)
        acc = (q[2] - 2.0 * q[1] + q[0]) * FPS * FPS
        row = self.row(k)
        future = np.stack([self.row(k + d)[7:] for d in FUTURE_OFFSETS])
        return ReferenceFrame(joint_pos=q[1], joint_vel=vel, joint_acc=acc,
                              root_pos=row[:3] + root_offset, root_quat=row[3:7],
                              future_joint_pos=future)  # fmt: skip

    def trim(self, before: int) -> None:
        """Forget frames before global index `before` (keeping one for the differences)."""
        drop = min(max(before - 1 - self._base, 0), len(self._rows) - 1)
        if drop > 0:
            self._rows = self._rows[drop:]
            self._base += drop


# ----------------------------------------------------------------------------- stages


class _Failed:
    def __init__(self, exc: BaseException):
        self.exc = exc


_DONE = object()


def _stage(pool: ThreadPoolExecutor, work: Callable[[Callable[[object], None]], None],
           out: queue.Queue) -> Future:  # fmt: skip
    """Run `work(put)` on one of the session's stage threads; its end (or error) goes down `out`.

    The threads live as long as the session: a new thread per stage and turn made the C
    allocator hand out fresh arenas and the memory grew turn after turn.
    """

    def run() -> None:
        try:
            work(out.put)
            out.put(_DONE)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread, re-raised there
            out.put(_Failed(exc))

    return pool.submit(run)


def _timed(items: Iterator, busy: dict, key: str) -> Iterator:
    """The items of an iterator, adding the time spent producing each to busy[key]."""
    while True:
        t0 = time.perf_counter()
        item = next(items, _END)
        busy[key] += time.perf_counter() - t0
        if item is _END:
            return
        yield item


_END = object()


def _items(q: queue.Queue, stop: threading.Event,
           on_wait: Callable[[], None] | None = None) -> Iterator[object]:  # fmt: skip
    """Items of a stage queue until its end; re-raises a stage's exception."""
    while True:
        try:
            item = q.get(timeout=_POLL_S)
        except queue.Empty:
            if stop.is_set():
                return
            if on_wait is not None:
                on_wait()
            continue
        if item is _DONE:
            return
        if isinstance(item, _Failed):
            raise item.exc
        yield item


# ----------------------------------------------------------------------------- the session


class Session:
    """One simulated G1 talking, turn after turn, on one recorded timeline."""

    def __init__(self, config: SessionConfig = SessionConfig(), record: str | Path | None = None,
                 *, report: Callable[[str], None] | None = None, synthesizer=None,
                 llm=None):  # fmt: skip
        """`synthesizer` / `llm`: already loaded models to use instead of loading new ones."""
        from agent.speech.tts import get_tts
        from control.rollout import make_controller
        from control.sim import G1Sim, SimConfig

        self.config = config
        self.report = report or (lambda message: print(message, file=sys.stderr))
        self.sim = G1Sim(SimConfig(robot=config.robot))
        kwargs = {"checkpoint": config.checkpoint} if config.controller == "policy" else {}
        self.controller = make_controller(config.controller, self.sim, **kwargs)
        self.tts = get_tts(config.voice)
        self.recorder = None
        self.record_path = Path(record) if record is not None else None
        if self.record_path is not None:
            from agent.media.rrd_writer import Recorder

            self.recorder = Recorder(self.record_path, self.sim.model, ghost=config.ghost)
        self._synth = synthesizer
        self._llm = llm
        self.player = None
        if config.realtime:
            from agent.speech.audio_out import Player

            self.player = Player(mute=config.mute, report=self.report)
        self.ref = ReferenceStream()
        self.k = 0  # global index of the frame the sim is at
        self.turns: list[TurnResult] = []
        self.falls = 0
        self.events: list[tuple[float, str, str]] = []  # (time, kind, text)
        self._frames_since_flush = 0
        self._wall0: float | None = None  # real-time: wall clock of session time 0
        self._closed = False
        # One thread per stage (text, speech, motion), kept for the whole session.
        self._pool = ThreadPoolExecutor(3, thread_name_prefix="g1talk-stage")
        self._stop = threading.Event()  # stops the stepping (Ctrl-C, errors, stop())
        self._turn_stop: threading.Event | None = None
        # The robot starts at rest, standing; the reference root is anchored where it stands.
        from gesture.synthesize import rest_motion

        lead = rest_motion(LEAD_IN_S)
        self.ref.append(lead)
        self.sim.reset(self.ref.row(0)[7:])
        self.controller.reset()
        self.root_offset = self.sim.root_pos - self.ref.row(0)[:3]
        self.root_offset[:2] = 0.0
        self._log_frame(0)
        self.log_event(0.0, "session start: the G1 stands at rest", kind="session")

    # ------------------------------------------------------------------ lazy models
    @property
    def synthesizer(self):
        """The gesture synthesizer (loads the retriever and the models once per process)."""
        if self._synth is None:
            self._synth = get_synthesizer(self.config.library, self.config.beats,
                                          self.config.seed, self.report)  # fmt: skip
        return self._synth

    @property
    def llm(self):
        if self._llm is None:
            from agent.app.llm import LLMConfig, LocalLLM

            self._llm = LocalLLM(LLMConfig(model=self.config.model, style=self.config.prompt_style,
                                           threads=self.config.llm_threads,
                                           seed=self.config.seed))  # fmt: skip
        return self._llm

    def warm(self, llm: bool = False) -> None:
        """Load the models and run each once (the first call of a model is slow), untimed."""
        chunk = next(iter(self.tts.stream("Hello.")))
        turn = self.synthesizer.turn()
        turn.add(chunk)
        turn.finish()
        if llm:
            self.llm.count_tokens("hello")

    # ------------------------------------------------------------------ time
    @property
    def time(self) -> float:
        """Session time of the frame the sim is at, s."""
        return self.k / FPS

    # ------------------------------------------------------------------ logging
    def log_event(self, t: float, text: str, kind: str = "info", level: str = "INFO") -> None:
        self.events.append((t, kind, text))
        if self.recorder is not None:
            self.recorder.log_event(t, text, level=level, kind=kind)

    def _log_frame(self, k: int) -> None:
        if self.recorder is None:
            return
        q = self.ref.row(k).copy()
        q[:3] += self.root_offset
        self.recorder.log_frame(k / FPS, self.sim.data, q)
        self._frames_since_flush += 1
        if self._frames_since_flush >= FLUSH_FRAMES:
            self.recorder.flush()
            self._frames_since_flush = 0

    # ------------------------------------------------------------------ stepping
    def _step_to(self, k_end: int, callbacks: TurnCallbacks | None = None,
                 on_frame: Callable[[int], None] | None = None) -> int:  # fmt: skip
        """Step the sim up to frame k_end (never past the reference's look-ahead); falls handled.

        Returns the number of falls (or instabilities) that happened.
        """
        falls = 0
        k_end = min(k_end, self.ref.end - 1 - FUTURE_FRAMES)
        while self.k < k_end:
            if self._stop.is_set():
                break
            k = self.k + 1
            if self.player is not None:
                self._pace(k)
            if on_frame is not None:
                on_frame(k)
            result = self.sim.step(self.controller.targets(self.ref.frame(k, self.root_offset)))
            self.k = k
            if result.fell or result.unstable:
                falls += 1
                self._recover(k, unstable=result.unstable, callbacks=callbacks)
            self._log_frame(k)
        self.ref.trim(self.k - 2)
        return falls

    def _pace(self, k: int) -> None:
        """Real-time mode: wait until frame k's wall time (re-anchor when running late)."""
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0 = now - k / FPS
        due = self._wall0 + k / FPS
        if due > now:
            time.sleep(due - now)
        elif now - due > 0.25:  # a stall (synthesis behind): carry on from now, no rush
            self._wall0 = now - k / FPS

    def _recover(self, k: int, unstable: bool, callbacks: TurnCallbacks | None) -> None:
        t = k / FPS
        what = "the simulation became unstable" if unstable else "the robot fell"
        kind = "sim" if unstable else "fall"
        self.falls += 1
        self.log_event(t, f"{what}; reset standing at the origin, the session goes on",
                       kind=kind, level="WARN")  # fmt: skip
        if callbacks is not None and callbacks.on_event is not None:
            callbacks.on_event(t, kind, what)
        stance = self.ref.row(k)[7:].copy()
        stance[list(LEG_JOINTS)] = home_pose()[list(LEG_JOINTS)]
        self.sim.reset(stance)
        self.controller.reset()

    def idle(self, seconds: float) -> None:
        """The robot stands at rest for `seconds` of session time."""
        from gesture.synthesize import rest_motion

        if seconds <= 0:
            return
        self.ref.append(rest_motion(seconds))
        self._step_to(self.ref.end - 1 - FUTURE_FRAMES)

    # ------------------------------------------------------------------ turns
    def say(self, text: str, callbacks: TurnCallbacks | None = None, pause: float = 0.0
            ) -> TurnResult:  # fmt: skip
        """The robot says `text` verbatim, gesturing."""
        return self._turn("robot", text, callbacks, pause)

    def respond(self, message: str, callbacks: TurnCallbacks | None = None, pause: float = 0.0
                ) -> TurnResult:  # fmt: skip
        """The LLM answers `message`; the robot says the reply, gesturing."""
        return self._turn("user", message, callbacks, pause)

    def _turn(self, role: str, text: str, callbacks: TurnCallbacks | None, pause: float
              ) -> TurnResult:  # fmt: skip
        if self._closed:
            raise SessionError("the session is closed")
        cb = callbacks or TurnCallbacks()
        synth = self.synthesizer  # loaded before the clock starts
        llm = self.llm if role == "user" else None
        tts = self.tts
        index = len(self.turns)
        stop = threading.Event()  # this turn's stages end when it is set (never cleared)
        self._turn_stop = stop
        wall0 = time.perf_counter()
        busy = {"speech": 0.0, "gestures": 0.0, "physics": 0.0}  # stage -> working seconds
        stats = {"first_audio": None, "first_motion": None, "llm_s": 0.0, "tokens": 0, "raw": "",
                 "busy": busy}  # fmt: skip
        streamer = ReplyStreamer()
        q_text: queue.Queue = queue.Queue()
        q_speech: queue.Queue = queue.Queue()
        q_motion: queue.Queue = queue.Queue()

        def text_stage(put) -> None:
            if role == "robot":
                put(text)
                streamer.sent.append(text)
                return
            t0 = time.perf_counter()
            pieces = llm.stream(text)
            try:
                for piece in pieces:
                    if stop.is_set():
                        break
                    if cb.on_token is not None:
                        cb.on_token(piece)
                    for sentence in streamer.feed(piece):
                        put(sentence)
                    if streamer.full:
                        break
            finally:
                pieces.close()
            for sentence in streamer.finish(truncated=llm.last_finish == "length"):
                put(sentence)
            stats["llm_s"] = time.perf_counter() - t0
            stats["tokens"] = llm.last_tokens
            stats["raw"] = streamer.raw
            llm.remember(text, streamer.reply)

        def speech_stage(put) -> None:
            from agent.speech.tts import NothingToSayError

            offset, said = 0.0, 0  # turn time where the next sentence starts; phrases so far
            for s_index, sentence in enumerate(_items(q_text, stop)):
                try:
                    tts.plan(sentence)  # raises now (not mid-stream) if nothing is speakable
                except NothingToSayError:
                    continue
                start = offset
                for chunk in _timed(tts.stream(sentence), busy, "speech"):
                    if stop.is_set():
                        return
                    shifted = dataclasses.replace(
                        chunk, index=said, sentence_index=s_index, offset=chunk.offset + start,
                        words=[w.shifted(start) for w in chunk.words])  # fmt: skip
                    if stats["first_audio"] is None:
                        stats["first_audio"] = time.perf_counter() - wall0
                    put(shifted)
                    said += 1
                    offset = shifted.end
            if not said:
                raise SessionError(f"nothing to say in {text!r}" if role == "robot"
                                   else "the reply has no speakable words")  # fmt: skip

        def motion_stage(put) -> None:
            turn = synth.turn()
            for chunk in _items(q_speech, stop):
                t0 = time.perf_counter()
                piece = turn.add(chunk)
                busy["gestures"] += time.perf_counter() - t0
                if stats["first_motion"] is None:
                    stats["first_motion"] = time.perf_counter() - wall0
                put((chunk, piece))
            if not stop.is_set():
                t0 = time.perf_counter()
                piece = turn.finish()
                busy["gestures"] += time.perf_counter() - t0
                put((None, piece))

        threads = [_stage(self._pool, text_stage, q_text),
                   _stage(self._pool, speech_stage, q_speech),
                   _stage(self._pool, motion_stage, q_motion)]  # fmt: skip
        result = TurnResult(index, role, text, "", 0.0, 0.0, 0.0, None, None)
        self.turns.append(result)
        chunks: list = []
        t_turn: float | None = None
        audio_start: dict[int, object] = {}  # real-time: frame -> chunk to play there

        def idle_while_waiting() -> None:  # real-time: the robot stands on while the reply comes
            if t_turn is None:
                self.ref.append(_rest(_POLL_S))
                self._step_to(self.ref.end, cb)

        interrupted = False
        try:
            waiting = idle_while_waiting if self.player is not None else None
            for chunk, piece in _items(q_motion, stop, waiting):
                if t_turn is None:
                    # Speech starts at the turn's first frame, or after the motion's lead-in
                    # (the preparation of a gesture on the first words).
                    lead = int(round(piece.lead_in * FPS))
                    t_turn = (self.ref.end + lead) / FPS
                    result.start = t_turn
                    k0 = self.ref.end + lead
                    label = "user" if role == "user" else "robot"
                    self.log_event(t_turn, f"turn {index + 1} ({label}): {text}", kind="turn")
                if chunk is not None:
                    chunks.append(chunk)
                    if cb.on_sentence is not None:
                        cb.on_sentence(chunk.text)
                    for w in chunk.words:
                        if self.recorder is not None:
                            self.recorder.log_word(t_turn + w.start, w.text)
                    if self.player is not None:
                        audio_start[k0 + int(round(chunk.offset * FPS))] = chunk
                for ev in piece.events:
                    ts = t_turn + ev.stroke
                    result.gestures.append((ts, ev))
                    self.log_event(ts, f"{ev.label} on '{ev.anchor_word}' (score {ev.score:.2f})",
                                   kind="gesture")  # fmt: skip
                    if cb.on_gesture is not None:
                        cb.on_gesture(ts, ev)
                if piece.motion is not None:
                    self.ref.append(piece.motion)
                t0 = time.perf_counter()
                if chunk is None:  # the return to rest: add the pause, then step to its end
                    self.ref.append(_rest(max(pause, 0.0) + FUTURE_FRAMES / FPS))
                    result.falls += self._step_to(self.ref.end - 1 - FUTURE_FRAMES, cb,
                                                  self._player_hook(audio_start))  # fmt: skip
                else:
                    result.falls += self._step_to(self.ref.end, cb, self._player_hook(audio_start))
                busy["physics"] += time.perf_counter() - t0
            wait_futures(threads, timeout=5.0)
        except BaseException:
            interrupted = True  # Ctrl-C or a stage's error: stop the stages, keep what was said
            stop.set()
            self._stop.set()
            raise
        finally:
            self._finish_turn(result, chunks, t_turn, stats, streamer, wall0)
            if interrupted:
                wait_futures(threads, timeout=2.0)
                self._stop.clear()  # the session itself can go on (or close) after this turn
        return result

    def _player_hook(self, audio_start: dict[int, object]):
        if self.player is None:
            return None

        def hook(k: int) -> None:
            chunk = audio_start.pop(k, None)
            if chunk is not None:
                self.player.play(chunk.audio, chunk.sample_rate)

        return hook

    def _finish_turn(self, result: TurnResult, chunks: list, t_turn: float | None, stats: dict,
                     streamer: ReplyStreamer, wall0: float) -> None:  # fmt: skip
        from agent.speech.tts import assemble

        result.wall_s = time.perf_counter() - wall0
        result.first_audio_s = stats["first_audio"]
        result.first_motion_s = stats["first_motion"]
        result.llm_tokens = stats["tokens"]
        result.llm_s = stats["llm_s"]
        stages = {"llm": stats["llm_s"], **stats["busy"]}
        result.stage_s = {k: round(v, 4) for k, v in stages.items()}
        result.raw_reply = stats["raw"]
        result.reply = " ".join(c.text for c in chunks) if chunks else streamer.reply
        result.words = sum(len(c.words) for c in chunks)
        if chunks:
            utterance = assemble(chunks, chunks[0].sample_rate)
            result.speech_s = utterance.duration
            if self.recorder is not None and t_turn is not None:
                self.recorder.log_audio(t_turn, utterance.audio, utterance.sample_rate)
        # Frames are sent every FLUSH_FRAMES and on close, not at each turn's end: a flush
        # costs ~45 ms however few frames it holds (two calls per body and joint), and short
        # turns made it 6 % of a turn's wall time.

    def stop(self) -> None:
        """Ask a running turn to stop at the next frame (from another thread)."""
        self._stop.set()
        if self._turn_stop is not None:
            self._turn_stop.set()

    # ------------------------------------------------------------------ dialogue files
    def run_dialogue(self, dialogue, callbacks: TurnCallbacks | None = None) -> list[TurnResult]:
        if dialogue.title:
            self.log_event(self.time, f"dialogue: {dialogue.title}", kind="session")
        out = []
        for turn in dialogue.turns:
            try:
                if turn.role == "user":
                    out.append(self.respond(turn.text, callbacks, pause=turn.pause))
                else:
                    out.append(self.say(turn.text, callbacks, pause=turn.pause))
            except SessionError as exc:
                where = f"{dialogue.path}:{turn.line}" if dialogue.path else f"line {turn.line}"
                raise SessionError(f"{where}: {exc}") from None
        return out

    # ------------------------------------------------------------------ lifecycle
    def close(self, graceful: bool = True) -> None:
        """Idle a moment at rest (if `graceful`) and finalize the recording; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            if graceful and not self._stop.is_set():
                self.ref.append(_rest(TAIL_S + FUTURE_FRAMES / FPS))
                self._step_to(self.ref.end - 1 - FUTURE_FRAMES)
                self.log_event(self.time, f"session end: {len(self.turns)} turns, "
                               f"{self.falls} falls", kind="session")  # fmt: skip
        finally:
            self._pool.shutdown(wait=False, cancel_futures=True)
            if self.player is not None:
                self.player.wait()
            if self.recorder is not None:
                self.recorder.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(graceful=exc_type is None)


_SYNTHESIZERS: dict[tuple, object] = {}
_SYNTH_LOCK = threading.Lock()


def get_synthesizer(library: Path | None = None, beats: bool = True, seed: int = 0,
                    report: Callable[[str], None] | None = None):  # fmt: skip
    """One GestureSynthesizer per (library, beats, seed) and process (loading takes seconds).

    Without a Motion-GPT checkpoint the beats are turned off (reported once): semantic gestures
    from the library only.
    """
    from gesture.synthesize import GestureSynthesizer

    key = (str(Path(library).resolve()) if library else None, beats, seed)
    with _SYNTH_LOCK:
        if key not in _SYNTHESIZERS:
            lib = None
            if library is not None:
                from gesture.library.model import load_library

                lib = load_library(library)
            synth = None
            if beats:
                try:
                    synth = GestureSynthesizer(lib, seed=seed, beats=True)
                except UserError as exc:  # no Motion-GPT checkpoint: semantic gestures only
                    if report is not None:
                        report(f"note: beat gestures off ({exc})")
            if synth is None:
                synth = GestureSynthesizer(lib, seed=seed, beats=False)
            _SYNTHESIZERS[key] = synth
        return _SYNTHESIZERS[key]


def _rest(seconds: float) -> G1Motion:
    from gesture.synthesize import rest_motion

    return rest_motion(seconds)


# ----------------------------------------------------------------------------- entry points


def run_dialogue(dialogue_path: str | Path, rrd_path: str | Path,
                 config: SessionConfig = SessionConfig(),
                 callbacks: TurnCallbacks | None = None) -> list[TurnResult]:  # fmt: skip
    """Run a dialogue file into a recording (what `g1talk run` and `g1talk render X.yaml` use)."""
    from agent.app.dialogue import load_dialogue

    dialogue = load_dialogue(dialogue_path)
    with Session(config, rrd_path) as session:
        return session.run_dialogue(dialogue, callbacks)
