"""The agent's session: one G1 talking turn after turn on one recorded timeline.

A `Session` owns the simulated robot, its controller, the reference it follows (session time,
50 Hz frames from 0), the speech and gesture models and the recording. Each turn (`say`,
`respond`) is streamed phrase by phrase through the stages of `agent.app.turn.Turn`, so the robot
speaks and moves to sentence 1 while sentence 2 is still being synthesized. The robot steps
through the shared `control.stepper.Stepper`, a frame only once the reference exists
FUTURE_FRAMES ahead of it (what the tracker observes), so the physics never depends on thread
timing: offline runs are deterministic. Offline mode steps as fast as it can and only records;
real-time mode (`realtime`) paces the sim on the wall clock, idles at rest while the reply is
being written, holds the robot's pose while a phrase is late (agent.app.turn) and plays each
phrase (sounddevice, when an output device exists) when the sim reaches it.

Between turns the robot idles at the standing rest pose. A fall (or an unstable simulation) is
logged as an event; the robot is then reset standing on its soles at the origin, legs at the
home stance and arms where the reference is at that moment, the controller is reset, and the
session goes on.

Recordings are finalized on every exit path, Ctrl-C included: use the session as a context
manager (or call `close()`).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from agent.app.dialogue import load_dialogue
from agent.app.llm import LLMConfig, LocalLLM
from agent.app.turn import SessionError, Turn, TurnCallbacks, TurnResult
from agent.media import Recorder
from agent.speech import Player, get_tts
from control.controllers import make_controller
from control.errors import UserError
from control.joints import LEG_JOINTS, home_pose
from control.reference import FUTURE_FRAMES, ReferenceStream
from control.robot import RobotConfig
from control.sim import G1Sim, SimConfig
from control.stepper import Step, Stepper
from gesture.library import load_library
from gesture.retrieval import RequestDetector
from gesture.synthesize import GestureSynthesizer, rest_motion

__all__ = ["Session", "SessionConfig", "SessionError", "TurnCallbacks", "TurnResult",
           "get_synthesizer", "run_dialogue"]

FPS = 50.0
FLUSH_FRAMES = 250  # recorder buffers are sent every 5 s of frames
LEAD_IN_S = 0.5  # the robot stands at rest this long before the first turn
TAIL_S = 0.5  # and this long after the last one


# ----------------------------------------------------------------------------- options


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
    # "sim" (the in-process MuJoCo G1) or "dds[:INTERFACE]" (a G1 over Unitree's DDS topics:
    # the robot, or `g1talk robot sim` on lo); a non-loopback interface needs real_robot.
    link: str = "sim"
    dds_domain: int | None = None  # None: 1 on lo, 0 elsewhere (the robot's)
    real_robot: bool = False


class Session:
    """One simulated G1 talking, turn after turn, on one recorded timeline."""

    fps = FPS

    def __init__(self, config: SessionConfig = SessionConfig(), record: str | Path | None = None,
                 *, report: Callable[[str], None] | None = None, synthesizer=None,
                 llm=None):  # fmt: skip
        """`synthesizer` / `llm`: already loaded models to use instead of loading new ones."""
        self.config = config
        self.report = report or (lambda message: print(message, file=sys.stderr))
        self.sim = open_robot(config)
        self.sim_is_robot = config.link != "sim"
        try:
            self._setup(config, record, synthesizer, llm)
        except BaseException:
            self._release_robot()
            raise

    def _release_robot(self) -> None:
        """A robot on DDS is left damped and its command process ended (the sim has nothing to
        release)."""
        close = getattr(self.sim, "close", None)
        if close is not None:
            close()

    def _setup(self, config: SessionConfig, record, synthesizer, llm) -> None:
        """Everything of __init__ after the robot is open."""
        kwargs = {"checkpoint": config.checkpoint} if config.controller == "policy" else {}
        self.controller = make_controller(config.controller, self.sim, **kwargs)
        self.tts = get_tts(config.voice)
        self.recorder = None
        self.record_path = Path(record) if record is not None else None
        if self.record_path is not None:
            self.recorder = Recorder(self.record_path, self.sim.model, ghost=config.ghost)
        self._synth = synthesizer
        self._requests = None
        self._llm = llm
        self.player = None
        if config.realtime:
            self.player = Player(mute=config.mute, report=self.report)
        self.reference = ReferenceStream(FPS)
        self.stepper = Stepper(self.sim, self.controller, self.reference)
        self.turns: list[TurnResult] = []
        self.falls = 0
        self.events: list[tuple[float, str, str]] = []  # (time, kind, text)
        self._frames_since_flush = 0
        # (reference qpos, robot joint_pos) per frame when a list: bench dds compares runs.
        self.trace: list | None = None
        self._wall0: float | None = None  # real-time: wall clock of session time 0
        self._closed = False
        # One thread per stage (text, speech, motion), kept for the whole session: a new thread
        # per stage and turn made the C allocator hand out fresh arenas, turn after turn.
        # On a DDS robot the stages yield the CPU to the control threads and the robot
        # (a nicer thread priority; the 500 Hz command loop keeps the default).
        self.stage_pool = ThreadPoolExecutor(3, thread_name_prefix="g1talk-stage",
                                             initializer=_yield_cpu if self.sim_is_robot else None)
        self._stop = threading.Event()  # stops the stepping (Ctrl-C, errors, stop())
        self._turn: Turn | None = None
        # The robot starts at rest, standing; the reference root is anchored where it stands.
        self.reference.append(rest_motion(LEAD_IN_S))
        self.sim.reset(self.reference.row(0)[7:])
        self.controller.reset()
        self.stepper.anchor()
        self._log_frame(0)
        self.log_event(0.0, "session start: the G1 stands at rest", kind="session")

    # ------------------------------------------------------------------ lazy models
    @property
    def requests(self):
        """The gesture-request detector over the synthesizer's retriever (made once)."""
        if self._requests is None:
            self._requests = RequestDetector(self.synthesizer.retriever)
        return self._requests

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
            # On a DDS robot one LLM thread: two would take both cores from the control loop.
            threads = 1 if self.sim_is_robot else self.config.llm_threads
            self._llm = LocalLLM(LLMConfig(model=self.config.model, style=self.config.prompt_style,
                                           threads=threads,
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
    def k(self) -> int:
        """Global index of the frame the sim is at."""
        return self.stepper.k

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
        if self.trace is None and self.recorder is None:
            return
        ref = self.stepper.reference_qpos(k)
        if self.trace is not None:
            self.trace.append((ref, self.sim.joint_pos))
        if self.recorder is None:
            return
        self.recorder.log_frame(k / FPS, self.sim.data, ref)
        self._frames_since_flush += 1
        if self._frames_since_flush >= FLUSH_FRAMES:
            self.recorder.flush()
            self._frames_since_flush = 0

    # ------------------------------------------------------------------ stepping
    def append_rest(self, seconds: float) -> None:
        """Append `seconds` of the standing rest pose to the reference."""
        self.reference.append(rest_motion(seconds))

    def step_to(self, k_end: int, callbacks: TurnCallbacks | None = None,
                on_frame: Callable[[int], None] | None = None) -> int:  # fmt: skip
        """Step the sim up to frame k_end (never past the reference's look-ahead); falls handled.

        Returns the number of falls (or instabilities) that happened.
        """
        falls = 0

        def before(k: int) -> bool:
            if self._stop.is_set():
                return False
            if self.player is not None:
                self._pace(k)
            if on_frame is not None:
                on_frame(k)
            return True

        def after(step: Step) -> bool:
            nonlocal falls
            if step.result.fell or step.result.unstable:
                falls += 1
                self._recover(step.k, unstable=step.result.unstable, callbacks=callbacks)
            self._log_frame(step.k)
            return True

        self.stepper.run(min(k_end, self.reference.end - 1 - FUTURE_FRAMES), before=before,
                         after=after)  # fmt: skip
        self.reference.trim(self.k - 2)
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
        stance = self.reference.row(k)[7:].copy()
        stance[list(LEG_JOINTS)] = home_pose()[list(LEG_JOINTS)]
        self.sim.reset(stance)
        self.controller.reset()
        self.stepper.restart_state()

    def idle(self, seconds: float) -> None:
        """The robot stands at rest for `seconds` of session time."""
        if seconds <= 0:
            return
        self.append_rest(seconds)
        self.step_to(self.reference.end - 1 - FUTURE_FRAMES)

    # ------------------------------------------------------------------ turns
    def say(self, text: str, callbacks: TurnCallbacks | None = None, pause: float = 0.0
            ) -> TurnResult:  # fmt: skip
        """The robot says `text` verbatim, gesturing."""
        return self._run_turn("robot", text, callbacks, pause)

    def respond(self, message: str, callbacks: TurnCallbacks | None = None, pause: float = 0.0
                ) -> TurnResult:  # fmt: skip
        """The LLM answers `message`; the robot says the reply, gesturing."""
        return self._run_turn("user", message, callbacks, pause)

    def _run_turn(self, role: str, text: str, callbacks: TurnCallbacks | None, pause: float
                  ) -> TurnResult:  # fmt: skip
        if self._closed:
            raise SessionError("the session is closed")
        self._turn = Turn(self, role, text, callbacks, pause)
        return self._turn.run()

    def halt(self) -> None:
        """Stop stepping now (a turn was interrupted)."""
        self._stop.set()

    def resume(self) -> None:
        """Allow stepping again after an interrupted turn."""
        self._stop.clear()

    def stop(self) -> None:
        """Ask a running turn to stop at the next frame (from another thread)."""
        self._stop.set()
        if self._turn is not None:
            self._turn.stop.set()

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
            if graceful and not self._stop.is_set() and getattr(self.sim, "fault", None) is None:
                self.append_rest(TAIL_S + FUTURE_FRAMES / FPS)
                self.step_to(self.reference.end - 1 - FUTURE_FRAMES)
                self.log_event(self.time, f"session end: {len(self.turns)} turns, "
                               f"{self.falls} falls", kind="session")  # fmt: skip
        finally:
            self._release_robot()  # a robot on DDS: damped before anything else
            self.stage_pool.shutdown(wait=False, cancel_futures=True)
            if self.player is not None:
                self.player.wait()
            if self.recorder is not None:
                self.recorder.close()

    def __enter__(self) -> Session:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(graceful=exc_type is None)


REAL_ROBOT_CHECKLIST = (
    "Before g1talk drives a real G1:\n"
    "  1. the robot hangs in its gantry, feet just touching the floor, space around it clear;\n"
    "  2. its own controller is released: debug mode from the remote (Unitree's manual), or the\n"
    "     SDK's motion-switcher service;\n"
    "  3. someone holds the emergency stop; Ctrl-C damps every motor.")


STAGE_NICENESS = 19  # the speech, text and gesture stages: the leftover CPU is theirs
MAIN_NICENESS = 5  # the main thread, and every thread it starts (model thread pools)


def _yield_cpu(niceness: int = STAGE_NICENESS) -> None:
    """Lower this thread's scheduling priority (Linux: nice is per thread and inherited by the
    threads it starts; a no-op elsewhere)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), niceness)
    except (AttributeError, OSError):
        pass


def open_robot(config: SessionConfig):
    """The session's robot: the in-process sim, or a G1 on DDS (connected, not yet ramped)."""
    if config.link == "sim":
        return G1Sim(SimConfig(robot=config.robot))
    if not (config.link == "dds" or config.link.startswith("dds:")):
        raise SessionError(f"--robot {config.link!r}: use sim, dds or dds:INTERFACE")
    from control.unitree.bridge import DdsRobot
    from control.unitree.channel import DdsConfig

    dds = DdsConfig.parse(config.link, config.dds_domain)
    if not dds.loopback and not config.real_robot:
        raise SessionError(f"--robot {config.link} drives a real robot: check this, then add "
                           f"--real-robot.\n{REAL_ROBOT_CHECKLIST}")  # fmt: skip
    if not dds.loopback:
        print(REAL_ROBOT_CHECKLIST, file=sys.stderr)
    robot = DdsRobot(dds, SimConfig(robot=config.robot))
    robot.connect()
    # The command process keeps the default priority; this process and the model thread pools
    # it starts from now on yield to it (and, on loopback, to the robot sim).
    _yield_cpu(MAIN_NICENESS)
    return robot


_SYNTHESIZERS: dict[tuple, object] = {}
_SYNTH_LOCK = threading.Lock()


def get_synthesizer(library: Path | None = None, beats: bool = True, seed: int = 0,
                    report: Callable[[str], None] | None = None):  # fmt: skip
    """One GestureSynthesizer per (library, beats, seed) and process (loading takes seconds).

    Without a Motion-GPT checkpoint the beats are turned off (reported once): semantic gestures
    from the library only.
    """
    key = (str(Path(library).resolve()) if library else None, beats, seed)
    with _SYNTH_LOCK:
        if key not in _SYNTHESIZERS:
            lib = None
            if library is not None:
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


# ----------------------------------------------------------------------------- entry points


def run_dialogue(dialogue_path: str | Path, rrd_path: str | Path,
                 config: SessionConfig = SessionConfig(),
                 callbacks: TurnCallbacks | None = None) -> list[TurnResult]:  # fmt: skip
    """Run a dialogue file into a recording (what `g1talk run` and `g1talk render X.yaml` use)."""
    dialogue = load_dialogue(dialogue_path)
    with Session(config, rrd_path) as session:
        return session.run_dialogue(dialogue, callbacks)
