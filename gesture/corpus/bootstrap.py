"""The bootstrap corpus: speech and G1 gestures the project makes from what it owns.

Real paired mocap (ZEGGS, BEAT) is non-commercial, so the shipped gesture models learn from a
corpus generated here, written in the same shard format as `data prepare` (gesture/corpus/dataset.py).

One take (`generate_take`) is a short monologue:
- Text: sentences from gesture/data/bootstrap_sentences.txt (written for g1talk), drawn from
  per-split pools so no sentence is spoken in two splits; pauses between them are random.
- Speech: piper with word timings and stress (agent/speech/tts.py). piper's VITS model draws noise
  from two RandomNormalLike nodes; they get a seed per take (a fresh ONNX session each take),
  so a seed gives the same audio, timings and prominence every run. Speaking rate varies by
  sentence.
- Prosody: 50 fps audio features and per-word prominence (gesture/audio_features.py); accents
  are the prominent words' peak times.
- Motion, the sum of offsets from the home pose (each zero-velocity at its ends, so the sum has
  no velocity jumps):
  - rest: breathing (chest and arms, a few mrad, rate drifting around 15/min), slow weight
    shifts (both hip rolls and the opposite ankle rolls tilt the legs as a parallelogram; the
    pelvis moves sideways by forward kinematics so the feet stay planted), waist drift;
  - semantic gestures: built-in library clips placed at words whose meaning matches the
    library's metadata (meaning phrases, tags, label words, plus a small lexicon of everyday
    words for those keywords), time-stretched a little around the stroke and placed so the
    clip's stroke peak lands on the word's prominence peak;
  - beat gestures: short arm strokes (down, forward, outward or wrist flicks; left, right or
    both hands; size from the take's expressiveness and the word's prominence) grouped into
    gesture units (raise to a hold, strokes, retract); each stroke is a minimum-jerk move whose
    velocity peak sits on the accent (up to 40 ms early, as gestures slightly lead speech).
  Every gesture is checked frame by frame on the G1 model (control.clearance's
  SelfCollisionChecker: forearms and hands against torso, pelvis, thighs and each other) and
  against the joint ranges (2 % margin); an offending gesture is shrunk (x0.6, twice), then
  dropped. Semantic clips and beat units never overlap in time.
- Variation: every random choice comes from generators seeded by (seed, take index), so a seed
  reproduces the corpus (the same bytes and data hash); the take plan (`plan_takes`) is fixed by
  the seed and the sentence file. Per take: length, speaking rate, pauses, and an
  "expressiveness" that sets how often and how big the speaker gestures.

`bootstrap(out, minutes, seed)` generates takes in plan order on a process pool and keeps the
shortest prefix of the plan whose total length reaches `minutes`; takes already on disk are
skipped, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from control.errors import UserError
from control.joints import (
    G1_JOINTS,
    HOME_PELVIS_HEIGHT,
    JOINT_INDEX,
    LEG_JOINTS,
    NUM_JOINTS,
    home_pose,
)
from gesture.corpus.dataset import (
    SPLITS,
    WINDOW_HOP,
    WINDOW_LENGTH,
    TakeInfo,
    TakeRecord,
    WindowSpec,
    finish_corpus,
    start_corpus,
    take_done,
    write_take,
)
from control.motion.keyframes import minimum_jerk
from control.motion import REFERENCE_FPS, G1Motion

if TYPE_CHECKING:
    from gesture.library.model import GestureLibrary, SelfCollisionChecker
SENTENCE_FILE = Path(__file__).parent / "data" / "bootstrap_sentences.txt"
MIN_SENTENCES = 400
SECONDS_PER_WORD = 0.34  # the joe voice at length scale 1, for planning take lengths only
LIMIT_MARGIN = 0.02  # fraction of each joint range a composed motion keeps clear
SHRINK = 0.6  # an offending gesture is scaled by this, up to MAX_SHRINKS times, then dropped
MAX_SHRINKS = 2
BEAT_LEAD = (0.0, 0.04)  # s a stroke's velocity peak comes before its accent
MIN_BEAT_GAP = 0.45  # s between strokes
UNIT_GAP = 1.8  # s: strokes further apart start a new gesture unit
EVENT_GAP = 0.15  # s of rest kept between a gesture unit and a semantic gesture


class BootstrapError(UserError):
    """Bad input to the bootstrap generator (sentence file, settings)."""


# ----------------------------------------------------------------------------- sentences


def load_sentences(path: str | Path | None = None) -> list[str]:
    """Sentences of a text file, one per line (`#` comments and blank lines skipped)."""
    path = Path(path).expanduser() if path is not None else SENTENCE_FILE
    if not path.is_file():
        raise BootstrapError(f"sentence file not found: {path}")
    seen: dict[str, int] = {}
    out = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        text = " ".join(line.split())
        if not text or text.startswith("#"):
            continue
        key = text.lower()
        if key in seen:
            raise BootstrapError(f"{path}:{number}: repeats the sentence of line {seen[key]}")
        seen[key] = number
        out.append(text)
    if not out:
        raise BootstrapError(f"{path} has no sentences")
    return out


def sentence_pools(sentences: Sequence[str], seed: int) -> dict[str, list[str]]:
    """Disjoint train/validation/test pools (80/10/10, at least one each from three on)."""
    n = len(sentences)
    order = np.random.default_rng([seed, 7]).permutation(n)
    n_val = max(1, round(0.1 * n)) if n >= 3 else 0
    n_test = max(1, round(0.1 * n)) if n >= 3 else 0
    pools = {
        "validation": [sentences[k] for k in order[:n_val]],
        "test": [sentences[k] for k in order[n_val : n_val + n_test]],
        "train": [sentences[k] for k in order[n_val + n_test :]],
    }
    for split in ("validation", "test"):
        if not pools[split]:
            pools[split] = pools["train"]  # fewer than 3 sentences: nothing to hold out
    return pools


# ----------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class BootstrapConfig:
    minutes: float = 60.0
    seed: int = 0
    take_seconds: tuple[float, float] = (30.0, 70.0)
    window: int = WINDOW_LENGTH
    hop: int = WINDOW_HOP
    voice: str | None = None  # piper .onnx; None: the packaged joe voice
    library: str | None = None  # gesture library directory; None: the built-in library
    sentences: str | None = None  # sentence file; None: the packaged one

    def __post_init__(self) -> None:
        if not (self.minutes > 0 and math.isfinite(self.minutes)):
            raise BootstrapError(f"--minutes must be positive, got {self.minutes}")
        lo, hi = self.take_seconds
        if not (2.0 <= lo <= hi):
            raise BootstrapError(f"take length range must satisfy 2 <= min <= max s, got {lo}, {hi}")
        WindowSpec(self.window, self.hop)


@dataclass(frozen=True)
class TakePlan:
    """One take, fixed before any audio exists."""

    index: int
    take_id: str
    split: str
    seed: int
    sentences: tuple[str, ...]
    length_scales: tuple[float, ...]
    lead: float  # s of silence before the first sentence
    gaps: tuple[float, ...]  # s of silence between sentences
    tail: float  # s of silence after the last one
    expressiveness: float  # 0..1: how often and how big this speaker gestures
    estimate_s: float


def plan_takes(config: BootstrapConfig, sentences: Sequence[str]) -> Iterator[TakePlan]:
    """The endless, seeded sequence of takes; `bootstrap` uses the prefix it needs."""
    pools = sentence_pools(sentences, config.seed)
    queue_rng = np.random.default_rng([config.seed, 0])
    queues: dict[str, list[str]] = {s: [] for s in SPLITS}

    def draw(split: str) -> str:
        if not queues[split]:
            queues[split] = [pools[split][k] for k in queue_rng.permutation(len(pools[split]))]
        return queues[split].pop()

    block_rng = np.random.default_rng([config.seed, 1])
    block = ["train", "validation", "test"] + ["train"] * 7  # 80/10/10 in every ten takes
    index = 0
    while True:
        order = block if index == 0 else [block[k] for k in block_rng.permutation(len(block))]
        for split in order:
            rng = np.random.default_rng([config.seed, 2, index])
            target = rng.uniform(*config.take_seconds)
            base_rate = rng.uniform(0.95, 1.08)
            lead, tail = rng.uniform(0.3, 0.7), rng.uniform(0.5, 1.0)
            chosen: list[str] = []
            scales: list[float] = []
            gaps: list[float] = []
            estimate = lead + tail
            while not chosen or estimate < target:
                text = draw(split)
                scale = round(float(np.clip(base_rate * rng.uniform(0.94, 1.06), 0.86, 1.2)) / 0.02) * 0.02
                if chosen:
                    gaps.append(float(rng.uniform(0.25, 0.9)))
                    estimate += gaps[-1]
                chosen.append(text)
                scales.append(round(scale, 2))
                estimate += len(text.split()) * SECONDS_PER_WORD * scale
            yield TakePlan(
                index=index,
                take_id=f"boot-{index:05d}",
                split=split,
                seed=int(rng.integers(0, 2**24)),
                sentences=tuple(chosen),
                length_scales=tuple(scales),
                lead=float(lead),
                gaps=tuple(gaps),
                tail=float(tail),
                expressiveness=float(rng.uniform(0.35, 1.0)),
                estimate_s=float(estimate),
            )
            index += 1


# ----------------------------------------------------------------------------- speech


class SeededVoice:
    """The piper voice with its noise generators seeded per take (reproducible speech)."""

    _RANDOM_OPS = ("RandomNormalLike", "RandomNormal", "RandomUniformLike", "RandomUniform")

    def __init__(self, voice: str | Path | None = None):
        import onnx
        from piper.config import PiperConfig
        from piper.patch_voice_with_alignment import add_alignment_output

        from agent.speech.tts import TTSError, resolve_voice_path

        self.path = resolve_voice_path(voice)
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

    def voice(self, seed: int):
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

    def tts(self, length_scale: float, voice) -> object:
        """agent.speech.tts.TTS at a speaking rate, speaking with `voice`."""
        from agent.speech.tts import TTS

        if length_scale not in self._tts:
            self._tts[length_scale] = TTS(self.path, alignments=True, length_scale=length_scale)
        tts = self._tts[length_scale]
        tts.voice = voice
        return tts


@dataclass
class SpokenTake:
    audio: np.ndarray  # float32 mono
    sample_rate: int
    words: list  # agent.speech.tts.Word, absolute times
    sentences: list[dict]  # text, start, end

    @property
    def duration(self) -> float:
        return len(self.audio) / self.sample_rate


def speak_take(plan: TakePlan, voice: SeededVoice) -> SpokenTake:
    """Synthesize the take's sentences with its pauses; times are exact sample counts."""
    piper_voice = voice.voice(plan.seed)
    rate = int(piper_voice.config.sample_rate)
    pieces = [np.zeros(int(round(plan.lead * rate)), np.float32)]
    samples = len(pieces[0])
    words, spans = [], []
    for k, (text, scale) in enumerate(zip(plan.sentences, plan.length_scales)):
        utt = voice.tts(scale, piper_voice).synthesize(text)
        start = samples / rate
        words += [w.shifted(start) for w in utt.words]
        pieces.append(utt.audio.astype(np.float32))
        samples += len(utt.audio)
        spans.append({"text": text, "start": round(start, 4), "end": round(samples / rate, 4)})
        pause = plan.gaps[k] if k < len(plan.gaps) else plan.tail
        pieces.append(np.zeros(int(round(pause * rate)), np.float32))
        samples += len(pieces[-1])
    return SpokenTake(np.concatenate(pieces), rate, words, spans)


# ----------------------------------------------------------------------------- meaning cues

# Tags that describe a gesture's form, not what it means: never a cue.
FORM_TAGS = frozenset({
    "social", "one-handed", "two-handed", "whole-body", "self-touch", "deictic", "open",
    "closed", "space", "palm", "stance", "beat", "energy", "time", "self", "size", "emphasis",
})  # fmt: skip
# Label words that name body parts or shapes ("PALMS UP-HIGH"), or are too common to mean the
# gesture ("waves" on a beach is no greeting).
LABEL_STOP = frozenset({
    "hand", "hands", "arm", "arms", "palm", "palms", "chest", "point", "listener", "forefinger",
    "shoulders", "fold", "lower", "up", "high", "raise", "shape", "level", "self", "clasp",
    "temple", "touch", "head", "chin", "support", "wrist", "check", "time", "measure", "down",
    "fingers", "fist", "scratch", "akimbo", "wave", "high-level",
})  # fmt: skip
DEICTIC = frozenset({"you", "your", "yourself", "me", "myself", "mine", "i"})
# Everyday words for the library's own keywords (its meanings and tags), written for g1talk;
# a gesture is still chosen by its metadata: these only widen what counts as saying it.
LEXICON: dict[str, tuple[str, ...]] = {
    "greeting": ("hello", "hi", "hey there", "good morning", "greetings", "nice to meet you"),
    "farewell": ("goodbye", "bye", "see you", "take care"),
    "thanks": ("thank", "thanks", "appreciate"),
    "gratitude": ("grateful",),
    "respect": ("honour", "honor", "respect"),
    "me": ("me", "mine"),
    "direction": ("that way", "turn left", "turn right", "over there"),
    "whatever": ("whatever", "does not matter", "do not mind"),
    "i don't know": ("do not know", "don't know", "not sure", "no idea", "who knows"),
    "skeptical": ("doubt", "not convinced", "suspicious"),
    "annoyed": ("angry", "annoyed", "frustrating"),
    "stop": ("stop", "wait", "halt", "not allowed"),
    "calm down": ("calm down", "relax", "slow down", "do not worry", "easy"),
    "calm": ("calm",),
    "here you go": ("here you go", "take this"),
    "offer": ("offer", "give"),
    "please": ("please", "begging"),
    "vast": ("vast", "huge", "enormous", "massive", "giant"),
    "growth": ("grow", "grew", "growing", "growth"),
    "everything": ("everything", "everyone", "everybody", "whole"),
    "separate": ("separate", "apart", "split", "different", "divide"),
    "together": ("together", "join", "joined", "unite", "both"),
    "fair": ("fair", "balance", "weigh", "compare", "on one hand", "other hand"),
    "enough": ("enough", "final", "out of the question", "absolutely not"),
    "determination": ("determined", "must", "promise", "never give up", "strong"),
    "victory": ("won", "win", "winning", "victory", "we did it", "hooray"),
    "over here": ("over here", "hey you", "pay attention", "attention"),
    "well done": ("well done", "bravo", "congratulations", "great job"),
    "cold": ("cold", "freezing", "hug", "shaking"),
    "love": ("love", "sincerely", "heart", "with all my heart"),
    "idea": ("idea", "realized", "realize", "i get it", "aha"),
    "confused": ("confused", "strange", "puzzled", "weird", "wonder"),
    "thinking": ("think", "thinking", "hmm", "consider", "ponder", "let me think"),
    "hurry": ("hurry", "late", "quick", "running late", "no time", "look at the time"),
    "tall": ("tall", "taller", "tower", "high"),
    "small": ("small", "tiny", "little", "low"),
    "this big": ("this big", "big", "wide", "large"),
    "boom": ("boom", "exploded", "explode", "wow", "suddenly"),
    "surprise": ("surprise", "surprised", "surprisingly"),
    "falling": ("falling", "fell", "dropped", "drop", "decline", "went down"),
    "increase": ("increase", "rising", "rose", "rise", "went up", "higher", "doubled"),
    "let me explain": ("explain", "basically", "the reason", "in other words"),
    "present": ("here it is", "ta da", "present", "introduce", "new design"),
    "come here": ("come here", "come closer", "follow me", "join us"),
}
_TOKEN = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")
_SUFFIXES = ("ings", "ing", "edly", "ed", "es", "s")


def stem(token: str) -> str:
    """A light stemmer: thanks/thank, stopped/stop, explodes/explode share a stem."""
    for suffix in _SUFFIXES:
        if token.endswith(suffix) and len(token) - len(suffix) >= 3 and not (
                suffix == "s" and token.endswith("ss")):  # fmt: skip
            token = token[: -len(suffix)]
            if suffix in ("ing", "ings", "ed") and len(token) >= 4 and token[-1] == token[-2] \
                    and token[-1] not in "lsz":  # fmt: skip
                token = token[:-1]  # stopp -> stop
            break
    if token.endswith("e") and len(token) >= 5:
        token = token[:-1]  # welcome/welcoming, explode/exploding
    return token


def tokens(text: str) -> list[str]:
    return [stem(t) for t in _TOKEN.findall(text.lower().replace("-", " "))]


@dataclass(frozen=True)
class Cue:
    """Words that call for a library label.

    weight: 3 a phrase of the label's meaning, 2 a tag or label word (or a lexicon word for a
    meaning phrase), 1 a lexicon word for a tag.
    """

    tokens: tuple[str, ...]
    label: str
    weight: int
    deictic: bool


def library_cues(library: GestureLibrary) -> list[Cue]:
    """Cues from every label's metadata (the first clip of a label speaks for all of them)."""
    best: dict[tuple[tuple[str, ...], str], int] = {}
    for label in library.labels:
        entry = library.lookup(label)[0]
        keys: list[tuple[str, int]] = []
        keys += [(p.strip(" !?.").lower(), 3) for p in entry.meaning.split(",")
                 if p.strip(" !?.") and p.strip(" !?.").lower() not in FORM_TAGS]  # fmt: skip
        keys += [(t.lower(), 2) for t in entry.tags if t.lower() not in FORM_TAGS]
        keys += [(w, 2) for w in re.split(r"\s+", label.lower())
                 if w not in LABEL_STOP and len(w) >= 3]  # fmt: skip
        for key, weight in keys:
            # A lexicon word ranks just below the metadata keyword it stands for.
            phrases = [(key, weight)] + [(x, weight - 1) for x in LEXICON.get(key, ())]
            for phrase, w in phrases:
                toks = tuple(tokens(phrase))
                if toks:
                    best[(toks, label)] = max(w, best.get((toks, label), 0))
    return [Cue(toks, label, w, len(toks) == 1 and toks[0] in DEICTIC)
            for (toks, label), w in sorted(best.items())]  # fmt: skip


@dataclass(frozen=True)
class CueMatch:
    first_word: int
    last_word: int  # inclusive
    labels: tuple[str, ...]  # the labels of the highest weight for this span
    weight: int
    deictic: bool
    phrase: str


def match_cues(words: Sequence[str], cues: Sequence[Cue]) -> list[CueMatch]:
    """Non-overlapping cue matches in a word sequence, longer phrases first."""
    flat: list[tuple[str, int]] = []
    for i, w in enumerate(words):
        flat += [(t, i) for t in tokens(w)]
    toks = [t for t, _ in flat]
    found: dict[tuple[int, int], list[Cue]] = {}
    for cue in cues:
        n = len(cue.tokens)
        for k in range(len(toks) - n + 1):
            if tuple(toks[k : k + n]) == cue.tokens:
                found.setdefault((k, k + n), []).append(cue)
    taken = np.zeros(len(toks), dtype=bool)
    out = []
    for (a, b), group in sorted(found.items(), key=lambda kv: (-(kv[0][1] - kv[0][0]), kv[0][0])):
        if taken[a:b].any():
            continue
        taken[a:b] = True
        top = max(c.weight for c in group)
        labels = tuple(sorted({c.label for c in group if c.weight == top}))
        out.append(CueMatch(flat[a][1], flat[b - 1][1], labels, top,
                            all(c.deictic for c in group), " ".join(toks[a:b])))  # fmt: skip
    return sorted(out, key=lambda m: m.first_word)


# ----------------------------------------------------------------------------- motion helpers


def keyframe_track(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Minimum-jerk interpolation through keyframes (K,) x (K,D), held before and after."""
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if len(times) == 1:
        return np.broadcast_to(values[0], (len(t), values.shape[1])).copy()
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[seg + 1] - times[seg], 1e-9)
    s = minimum_jerk((t - times[seg]) / span)[:, None]
    return values[seg] + (values[seg + 1] - values[seg]) * s


def _drift(rng: np.random.Generator, duration: float, hold: tuple[float, float],
           move: tuple[float, float], sample: Callable[[float], float]) -> tuple[list, list]:
    """Keyframes of a slow hold-and-move signal; `sample(previous)` draws the next value."""
    times, values = [0.0], [sample(0.0)]
    t = 0.0
    while t < duration:
        t += rng.uniform(*hold)
        times.append(t)
        values.append(values[-1])
        t += rng.uniform(*move)
        times.append(t)
        values.append(sample(values[-1]))
    return times, values


def _j(name: str) -> int:
    return JOINT_INDEX[name]


class WeightShift:
    """Pelvis displacement (y, z) for a leg tilt theta (both hip rolls +theta, ankle rolls
    -theta) that keeps the feet where they stand, by forward kinematics of the G1."""

    GRID = np.linspace(-0.06, 0.06, 25)

    def __init__(self, model=None):
        import mujoco

        from control.robot import FOOT_BODIES, load_model

        model = model if model is not None else load_model()
        data = mujoco.MjData(model)
        jid = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_joint")
               for n in G1_JOINTS]  # fmt: skip
        adr = np.array([model.jnt_qposadr[j] for j in jid])
        feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in FOOT_BODIES]
        shifts = []
        for theta in self.GRID:
            q = home_pose()
            for side in ("left", "right"):
                q[_j(f"{side}_hip_roll")] += theta
                q[_j(f"{side}_ankle_roll")] -= theta
            data.qpos[:] = 0.0
            data.qpos[:3] = (0.0, 0.0, HOME_PELVIS_HEIGHT)
            data.qpos[3] = 1.0
            data.qpos[adr] = q
            mujoco.mj_kinematics(model, data)
            shifts.append(np.mean([data.xpos[f] for f in feet], axis=0))
        shifts = np.array(shifts)
        self.foot = shifts - shifts[len(self.GRID) // 2]

    def root_offset(self, theta: np.ndarray) -> np.ndarray:
        """(T,3) pelvis offset that cancels the feet's motion for leg tilts theta (T,)."""
        return -np.stack([np.interp(theta, self.GRID, self.foot[:, k]) for k in range(3)], axis=1)


@dataclass
class Gesture:
    """One gesture of a take: its offsets come from `build(scale)` on the frames [a, b)."""

    kind: str  # beat | semantic
    start: float  # s, active span (rest outside)
    end: float
    build: Callable[[float], tuple[int, np.ndarray]]
    events: Callable[[float], list[dict]]
    scale: float = 1.0


@dataclass
class Resources:
    """What a worker loads once: the seeded voice, library, cues and the G1 model checks."""

    voice: SeededVoice | None
    library: GestureLibrary
    cues: list[Cue]
    checker: SelfCollisionChecker
    shift: WeightShift
    limits: np.ndarray

    @classmethod
    def load(cls, voice: str | None = None, library: str | None = None,
             speech: bool = True) -> Resources:  # fmt: skip
        from control.robot import joint_limits
        from gesture.library.model import SelfCollisionChecker, load_library

        lib = load_library(library)
        checker = SelfCollisionChecker()
        return cls(
            voice=SeededVoice(voice) if speech else None,
            library=lib,
            cues=library_cues(lib),
            checker=checker,
            shift=WeightShift(),
            limits=joint_limits(),
        )


# ----------------------------------------------------------------------------- the composer


@dataclass
class ComposedMotion:
    motion: G1Motion
    events: list[dict]
    dropped: int  # gestures removed for limits or self-collision
    shrunk: int


class Composer:
    """Turns one take's words and prominence into a G1 motion (see the module docstring)."""

    def __init__(self, resources: Resources, rng: np.random.Generator, expressiveness: float):
        self.res = resources
        self.rng = rng
        self.e = float(np.clip(expressiveness, 0.0, 1.0))
        self.home = home_pose()

    # -- rest
    def rest(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint offsets (T,29) and root positions (T,3) of the rest stance."""
        rng, n, duration = self.rng, len(t), float(t[-1]) if len(t) else 0.0
        off = np.zeros((n, NUM_JOINTS))
        # Breathing: rate drifting around 0.25 Hz, amplitude swelling slowly.
        f0 = rng.uniform(0.2, 0.3)
        rate = f0 * (1.0 + 0.12 * np.sin(2 * np.pi * t / rng.uniform(15, 30) + rng.uniform(0, 6.3)))
        phase = 2 * np.pi * np.cumsum(rate) / REFERENCE_FPS + rng.uniform(0, 6.3)
        amp = rng.uniform(0.7, 1.3) * (1.0 + 0.2 * np.sin(2 * np.pi * t / rng.uniform(10, 20)))
        breath = amp * np.sin(phase)
        off[:, _j("waist_pitch")] -= 0.006 * breath
        for side, sign in (("left", 1.0), ("right", -1.0)):
            off[:, _j(f"{side}_shoulder_roll")] += sign * 0.008 * breath
            off[:, _j(f"{side}_shoulder_pitch")] -= 0.01 * breath
            off[:, _j(f"{side}_elbow")] -= 0.012 * breath
        # Weight shifts: the legs tilt as a parallelogram, the pelvis follows sideways.
        def next_theta(prev: float) -> float:
            side = -np.sign(prev) if prev and rng.uniform() < 0.8 else rng.choice([-1.0, 1.0])
            return float(side * rng.uniform(0.008, 0.03))

        kt, kv = _drift(rng, duration, (3.0, 9.0), (0.8, 1.6), next_theta)
        theta = keyframe_track(np.array(kt), np.array(kv)[:, None], t)[:, 0]
        for side in ("left", "right"):
            off[:, _j(f"{side}_hip_roll")] += theta
            off[:, _j(f"{side}_ankle_roll")] -= theta
        root = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1)) + self.res.shift.root_offset(theta)
        # Waist drift: small turns and leans that come and go.
        for joint, lo, hi in (("waist_yaw", -0.05, 0.05), ("waist_roll", -0.015, 0.015),
                              ("waist_pitch", -0.01, 0.03)):  # fmt: skip
            kt, kv = _drift(rng, duration, (2.0, 6.0), (1.0, 2.0),
                            lambda _p, lo=lo, hi=hi: rng.uniform(lo, hi))  # fmt: skip
            off[:, _j(joint)] += keyframe_track(np.array(kt), np.array(kv)[:, None], t)[:, 0]
        return off, root

    # -- semantic gestures
    def semantic(self, words, prominence, duration: float, t: np.ndarray) -> list[Gesture]:
        rng = self.rng
        matches = match_cues([w.text for w in words], self.res.cues)
        chosen: list[Gesture] = []
        spans: list[tuple[float, float]] = []
        last_label: dict[str, float] = {}
        for m in matches:
            # The word of the span that stands out most carries the stroke.
            k = max(range(m.first_word, m.last_word + 1), key=lambda i: prominence[i].score)
            p = prominence[k]
            if m.deictic:
                if not p.prominent or rng.uniform() > 0.35:
                    continue
            elif rng.uniform() > (0.55 + 0.35 * self.e if m.weight >= 2 else 0.3 + 0.3 * self.e):
                continue
            label = m.labels[int(rng.integers(len(m.labels)))]
            if p.peak_time - last_label.get(label, -1e9) < 6.0:
                continue  # the same gesture twice in a row looks mechanical
            entries = self.res.library.lookup(label)
            entry = entries[int(rng.integers(len(entries)))]
            stretch = float(rng.uniform(0.9, 1.1))
            anchor = p.peak_time
            start = anchor - entry.phases.stroke_peak * stretch
            a_start = start + entry.phases.prep_start * stretch
            a_end = start + entry.phases.retract_end * stretch
            if a_start < 0.05 or a_end > duration - 0.05:
                continue
            if any(a_start < e + 0.25 and a_end > s - 0.25 for s, e in spans):
                continue
            spans.append((a_start, a_end))
            last_label[label] = anchor
            chosen.append(self._clip_gesture(entry, start, stretch, a_start, a_end, t, label, m,
                                             k, words[k].text, anchor))  # fmt: skip
        return chosen

    def _clip_gesture(self, entry, start, stretch, a_start, a_end, t, label, match, k, word,
                      anchor) -> Gesture:  # fmt: skip
        clip = entry.motion
        d = clip.joint_pos - self.home
        d[:, list(LEG_JOINTS)] = 0.0  # clips add waist and arms; the legs keep the stance
        # A clip that does not start and end at home (an imported one) is faded in and out.
        fade = 0.3
        if np.abs(d[0]).max() > 0.02 or np.abs(d[-1]).max() > 0.02:
            tau = clip.times
            w = np.minimum(minimum_jerk(tau / fade), minimum_jerk((clip.duration - tau) / fade))
            d = d * w[:, None]
        end = start + clip.duration * stretch
        a = max(0, int(np.ceil(start * REFERENCE_FPS - 1e-9)))
        b = min(len(t), int(np.floor(end * REFERENCE_FPS + 1e-9)) + 1)
        tau = (t[a:b] - start) / stretch * clip.fps
        i0 = np.clip(np.floor(tau).astype(int), 0, clip.num_frames - 1)
        i1 = np.clip(i0 + 1, 0, clip.num_frames - 1)
        frac = (tau - i0)[:, None]
        base = d[i0] * (1 - frac) + d[i1] * frac

        def build(scale: float) -> tuple[int, np.ndarray]:
            return a, base * scale

        def events(scale: float) -> list[dict]:
            return [{
                "kind": "semantic", "label": label, "clip": entry.name, "word": word,
                "word_index": k, "cue": match.phrase, "time": round(anchor, 4),
                "start": round(a_start, 4), "end": round(a_end, 4),
                "scale": round(scale, 3), "stretch": round(stretch, 3),
            }]  # fmt: skip

        return Gesture("semantic", a_start, a_end, build, events,
                       scale=float(self.rng.uniform(0.85, 1.0)))  # fmt: skip

    # -- beat gestures
    def beats(self, words, prominence, duration: float, t: np.ndarray,
              semantic: list[Gesture]) -> list[Gesture]:  # fmt: skip
        rng = self.rng
        blocked = sorted((g.start - EVENT_GAP, g.end + EVENT_GAP) for g in semantic)
        p_beat = 0.45 + 0.45 * self.e
        strokes: list[tuple[float, int, float]] = []  # (velocity peak time, word, accent)
        for k, p in enumerate(prominence):
            if not p.prominent or rng.uniform() > p_beat:
                continue
            tp = p.peak_time - rng.uniform(*BEAT_LEAD)
            if any(s - 0.35 < tp < e + 0.35 for s, e in blocked):
                continue
            if strokes and tp - strokes[-1][0] < MIN_BEAT_GAP:
                continue
            strokes.append((tp, k, p.peak_time))
        # Gesture units: strokes close together, not split by a semantic gesture.
        units: list[list[tuple[float, int, float]]] = []
        for s in strokes:
            if units and s[0] - units[-1][-1][0] <= UNIT_GAP and not any(
                    units[-1][-1][0] < b0 and b1 < s[0] for b0, b1 in blocked):  # fmt: skip
                units[-1].append(s)
            else:
                units.append([s])
        out: list[Gesture] = []
        for unit in units:
            after = out[-1].end + 0.1 if out else 0.05
            g = self._unit(unit, words, prominence, duration, t, blocked, after)
            if g is not None:
                out.append(g)
        return out

    def _unit(self, unit, words, prominence, duration, t, blocked,
              after: float) -> Gesture | None:  # fmt: skip
        rng, e = self.rng, self.e
        side = rng.choice(["right", "left", "both"], p=[0.4, 0.25, 0.35])
        style = rng.choice(["down", "forward", "out", "flick"], p=[0.45, 0.2, 0.2, 0.15])
        size = float(np.clip(rng.uniform(0.15, 0.75) + 0.3 * (e - 0.5), 0.0, 1.0))
        other = float(rng.uniform(0.7, 1.0))  # the second hand of a two-handed unit
        dur = [float(rng.uniform(0.16, 0.26)) for _ in unit]
        ret = [float(rng.uniform(0.25, 0.4)) for _ in unit]
        prep = float(rng.uniform(0.3, 0.5))
        retract = float(rng.uniform(0.45, 0.8))
        amps = [float(np.clip(0.4 + 1.5 * (prominence[k].score - 0.6), 0.4, 1.0)
                      * rng.uniform(0.8, 1.1) * (0.55 + 0.45 * e)) for _, k, _ in unit]  # fmt: skip
        drift = [rng.normal(0.0, 0.03, 2) for _ in unit]
        hold = self._hold(size)
        lower = max([b1 for b0, b1 in blocked if b1 <= unit[0][0]] + [after])
        upper = min([b0 for b0, b1 in blocked if b0 >= unit[-1][0]] + [duration - 0.05])
        # Drop strokes from either end until the unit's preparation and retraction fit.
        while unit:
            before = unit[0][0] - dur[0] / 2 - lower
            if before < 0.25:
                unit, dur, ret, amps, drift = unit[1:], dur[1:], ret[1:], amps[1:], drift[1:]
                continue
            after_last = upper - (unit[-1][0] + dur[-1] / 2 + ret[-1])
            if after_last < 0.35:
                unit, dur, ret, amps, drift = unit[:-1], dur[:-1], ret[:-1], amps[:-1], drift[:-1]
                continue
            prep, retract = min(prep, before), min(retract, after_last)
            break
        if not unit:
            return None
        for k in range(len(unit) - 1):  # each return must end before the next stroke starts
            room = (unit[k + 1][0] - dur[k + 1] / 2) - (unit[k][0] + dur[k] / 2) - 0.02
            ret[k] = float(min(ret[k], max(room, 0.05)))
        sides = ["left", "right"] if side == "both" else [side]
        # The second hand of a two-handed unit strokes a little less than the leading one.
        gains = {s: (other if side == "both" and s == "left" else 1.0) for s in sides}

        def keyframes(scale: float) -> tuple[list[float], list[np.ndarray]]:
            times = [unit[0][0] - dur[0] / 2 - prep]
            poses = [np.zeros(NUM_JOINTS)]
            current = self._arms(hold, sides, gains, scale)
            for k, (tp, _, _) in enumerate(unit):
                times.append(tp - dur[k] / 2)
                poses.append(current)
                stroke = self._arms(hold, sides, gains, scale, style, amps[k])
                times.append(tp + dur[k] / 2)
                poses.append(stroke)
                moved = {**hold, "sp": hold["sp"] + drift[k][0] * size,
                         "el": hold["el"] + drift[k][1] * size}  # fmt: skip
                current = self._arms(moved, sides, gains, scale)
                times.append(tp + dur[k] / 2 + ret[k])
                poses.append(current)
            times.append(times[-1] + retract)
            poses.append(np.zeros(NUM_JOINTS))
            return times, poses

        t_first, t_last = unit[0][0] - dur[0] / 2 - prep, unit[-1][0] + dur[-1] / 2 + ret[-1] + retract
        a = max(0, int(np.ceil(t_first * REFERENCE_FPS)))
        b = min(len(t), int(np.floor(t_last * REFERENCE_FPS)) + 1)

        def build(scale: float) -> tuple[int, np.ndarray]:
            times, poses = keyframes(scale)
            return a, keyframe_track(np.array(times), np.stack(poses), t[a:b])

        def events(scale: float) -> list[dict]:
            return [{
                "kind": "beat", "side": side, "style": style, "word": words[k].text,
                "word_index": k, "time": round(tp, 4), "accent": round(acc, 4),
                "amplitude": round(amps[i] * scale, 3), "start": round(t_first, 4),
                "end": round(t_last, 4),
            } for i, (tp, k, acc) in enumerate(unit)]  # fmt: skip

        return Gesture("beat", t_first, t_last, build, events)

    def _hold(self, size: float) -> dict[str, float]:
        """A hold pose in gesture space, in the left arm's sign convention (absolute angles)."""
        rng = self.rng
        return {
            "sp": -0.05 - 0.4 * size + rng.normal(0.0, 0.03),
            "roll": 0.12 + 0.18 * rng.uniform(),
            "yaw": rng.uniform(-0.15, 0.25),
            "el": 0.65 - 0.45 * size + rng.normal(0.0, 0.05),
            "wroll": rng.uniform(-0.6, 0.3),
        }

    def _arms(self, hold: dict[str, float], sides: list[str], gains: dict[str, float],
              scale: float, style: str | None = None, amp: float = 0.0) -> np.ndarray:  # fmt: skip
        """Offsets (29,) from home of the hold pose (plus a stroke of `style` and `amp`)."""
        out = np.zeros(NUM_JOINTS)
        for side in sides:
            sign = 1.0 if side == "left" else -1.0  # roll, yaw and wrist roll mirror
            g = gains[side]
            a = amp * g
            pose = {
                "shoulder_pitch": hold["sp"], "shoulder_roll": sign * hold["roll"],
                "shoulder_yaw": sign * hold["yaw"], "elbow": hold["el"],
                "wrist_roll": sign * hold["wroll"], "wrist_pitch": 0.0, "wrist_yaw": 0.0,
            }  # fmt: skip
            if style == "down":
                pose["elbow"] += 0.3 * a
                pose["shoulder_pitch"] += 0.1 * a
            elif style == "forward":
                pose["shoulder_pitch"] -= 0.15 * a
                pose["elbow"] += 0.22 * a
            elif style == "out":
                pose["shoulder_roll"] += sign * 0.18 * a
                pose["shoulder_yaw"] += sign * 0.15 * a
                pose["elbow"] += 0.1 * a
            elif style == "flick":
                pose["wrist_yaw"] -= 0.35 * a
                pose["elbow"] += 0.1 * a
            for part, value in pose.items():
                j = _j(f"{side}_{part}")
                out[j] = (value - self.home[j]) * scale
        return out

    # -- everything
    def compose(self, words, prominence, num_frames: int) -> ComposedMotion:
        t = np.arange(num_frames) / REFERENCE_FPS
        duration = (num_frames - 1) / REFERENCE_FPS
        base, root = self.rest(t)
        gestures = self.semantic(words, prominence, duration, t)
        gestures += self.beats(words, prominence, duration, t, gestures)
        gestures.sort(key=lambda g: g.start)
        lo, hi = self.res.limits[:, 0], self.res.limits[:, 1]
        span = hi - lo
        lo, hi = lo + LIMIT_MARGIN * span, hi - LIMIT_MARGIN * span
        joint_pos = self.home + base
        kept, dropped, shrunk = [], 0, 0
        for g in gestures:
            scale = g.scale
            for attempt in range(MAX_SHRINKS + 1):
                a, offsets = g.build(scale)
                q = joint_pos[a : a + len(offsets)] + offsets
                if self._fits(q, lo, hi):
                    joint_pos[a : a + len(offsets)] = q
                    g.scale = scale
                    kept.append(g)
                    shrunk += attempt > 0
                    break
                scale *= SHRINK
            else:
                dropped += 1
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (num_frames, 1))
        motion = G1Motion(REFERENCE_FPS, root, quat, joint_pos, source="bootstrap")
        events = [ev for g in kept for ev in g.events(g.scale)]
        return ComposedMotion(motion, events, dropped, shrunk)

    def _fits(self, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
        """Inside the joint ranges (with margin) and free of self-collision on every frame."""
        if np.any(q < lo) or np.any(q > hi):
            return False
        checker = self.res.checker
        qpos = np.zeros(7 + NUM_JOINTS)
        qpos[2], qpos[3] = HOME_PELVIS_HEIGHT, 1.0
        for row in q:
            qpos[7:] = row
            if checker.contacts(qpos):
                return False
        return True


# ----------------------------------------------------------------------------- one take


def _word_rows(words, prominence) -> list[dict]:
    return [{
        "text": w.text, "start": round(w.start, 4), "end": round(w.end, 4),
        "stress_time": round(w.stress_time, 4), "stress": int(w.stress),
        "score": round(p.score, 4), "peak_time": round(p.peak_time, 4),
        "prominent": bool(p.prominent),
    } for w, p in zip(words, prominence)]  # fmt: skip


def generate_take(plan: TakePlan, resources: Resources) -> TakeRecord:
    """Speech, features, prominence and motion of one planned take."""
    from gesture.audio_features import extract, word_prominence

    spoken = speak_take(plan, resources.voice)
    feats = extract(spoken.audio, spoken.sample_rate)
    prominence = word_prominence(feats, spoken.words)
    composed = Composer(resources, _motion_rng(plan.seed), plan.expressiveness).compose(
        spoken.words, prominence, feats.num_frames
    )
    return TakeRecord(
        take_id=plan.take_id,
        split=plan.split,
        motion=composed.motion,
        audio=feats.features,
        words=_word_rows(spoken.words, prominence),
        accents=[p.peak_time for p in prominence if p.prominent],
        accent_source="words",
        events=composed.events,
        text=" ".join(plan.sentences),
        source={
            "kind": "bootstrap", "plan_index": plan.index, "seed": plan.seed,
            "sentences": spoken.sentences, "length_scales": list(plan.length_scales),
            "expressiveness": round(plan.expressiveness, 3), "voice": resources.voice.path.name,
            "gestures_dropped": composed.dropped, "gestures_shrunk": composed.shrunk,
        },
    )


def _motion_rng(take_seed: int, draw: int = 0) -> np.random.Generator:
    """The composer's generator for a take; draw 0 is the one the take was made with."""
    return np.random.default_rng([take_seed, 11 + draw])


def recompose_take(info: TakeInfo, resources: Resources, draw: int) -> G1Motion:
    """A bootstrap take's motion composed again from its recorded words, prominence and
    expressiveness with another random draw (draw 0 gives the recorded motion back).

    Other draws are what a perfect model of the corpus process would produce for the same
    speech: `bench gpt` scores them as the floor of the per-take FGD.
    """
    from agent.speech.tts import Word
    from gesture.audio_features import WordProminence

    if info.source.get("kind") != "bootstrap":
        raise BootstrapError(f"take {info.take_id} is not a bootstrap take")
    words = [Word(w["text"], w["start"], w["end"], w["stress_time"], w["stress"])
             for w in info.words]  # fmt: skip
    # The composer reads times, scores and the prominent flag, not the energy or pitch.
    prominence = [WordProminence(w["text"], w["start"], w["end"], w["score"], w["peak_time"],
                                 0.0, float("nan"), w["prominent"]) for w in info.words]  # fmt: skip
    composer = Composer(resources, _motion_rng(info.source["seed"], draw),
                        info.source["expressiveness"])  # fmt: skip
    return composer.compose(words, prominence, info.num_frames).motion


# ----------------------------------------------------------------------------- the corpus

_WORKER: Resources | None = None


def _init_worker(voice: str | None, library: str | None) -> None:
    global _WORKER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER = Resources.load(voice, library)


def _work(plan: TakePlan, root: str, window: tuple[int, int]) -> tuple[int, str, float, int, float]:
    """Generate and write one take in a worker: (index, id, duration s, events, seconds)."""
    start = time.perf_counter()
    record = generate_take(plan, _WORKER)
    write_take(root, record, WindowSpec(*window))
    return (plan.index, plan.take_id, record.motion.duration, len(record.events),
            time.perf_counter() - start)  # fmt: skip


@dataclass
class BootstrapProgress:
    """Reported after each take: seconds of corpus done out of the target."""

    take_id: str
    done_s: float
    target_s: float
    made: int
    skipped: int
    take_s: float = 0.0  # the take's length
    compute_s: float = 0.0


@dataclass
class BootstrapResult:
    root: Path
    take_ids: list[str]
    minutes: float
    made: int
    skipped: int
    seconds: float
    manifest: Path
    splits: dict = field(default_factory=dict)


def _sha256_text(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def bootstrap(
    out: str | Path,
    minutes: float = 60.0,
    seed: int = 0,
    *,
    workers: int | None = None,
    take_seconds: tuple[float, float] = (30.0, 70.0),
    window: WindowSpec | None = None,
    voice: str | Path | None = None,
    library: str | Path | None = None,
    sentences: str | Path | None = None,
    progress: Callable[[BootstrapProgress], None] | None = None,
    resources: Resources | None = None,
) -> BootstrapResult:
    """Generate (or resume) the bootstrap corpus in `out`; see the module docstring.

    `resources` (loaded with the same voice and library) saves loading them again when
    `workers` is 1, e.g. in tests; worker processes always load their own.
    """
    t_start = time.perf_counter()
    window = window or WindowSpec()
    config = BootstrapConfig(
        minutes=float(minutes), seed=int(seed), take_seconds=tuple(map(float, take_seconds)),
        window=window.length, hop=window.hop,
        voice=str(Path(voice).expanduser().resolve()) if voice else None,
        library=str(Path(library).expanduser().resolve()) if library else None,
        sentences=str(Path(sentences).expanduser().resolve()) if sentences else None,
    )  # fmt: skip
    text = load_sentences(config.sentences)
    sentence_file = Path(config.sentences) if config.sentences else SENTENCE_FILE
    cfg = {**asdict(config), "take_seconds": list(config.take_seconds),
           "sentences_sha256": _sha256_text(sentence_file)}  # fmt: skip
    root = start_corpus(out, "bootstrap", cfg)
    workers = max(1, int(workers if workers is not None else min(2, os.cpu_count() or 1)))
    target = config.minutes * 60.0
    plans = plan_takes(config, text)
    by_index: dict[int, TakePlan] = {}
    done: dict[int, float] = {}
    made = skipped = 0

    def prefix() -> int | None:
        """Last index of the shortest complete prefix reaching the target, if there is one."""
        total, k = 0.0, 0
        while k in done:
            total += done[k]
            if total >= target:
                return k
            k += 1
        return None

    def report(plan: TakePlan, take_s: float, compute_s: float) -> None:
        if progress is not None:
            total = sum(done.values())
            progress(BootstrapProgress(plan.take_id, min(total, target), target, made, skipped,
                                       take_s, compute_s))  # fmt: skip

    def next_plan() -> TakePlan | None:
        """The next plan that still needs work (takes on disk are counted and skipped)."""
        nonlocal skipped
        while True:
            plan = next(plans)
            by_index[plan.index] = plan
            meta = take_done(root, plan.take_id)
            if meta is None:
                return plan
            done[plan.index] = float(meta["duration_s"])
            skipped += 1
            report(plan, done[plan.index], 0.0)
            if prefix() is not None:
                return None

    if workers == 1:
        res = resources or Resources.load(config.voice, config.library)
        while prefix() is None:
            plan = next_plan()
            if plan is None:
                break
            t0 = time.perf_counter()
            record = generate_take(plan, res)
            write_take(root, record, window)
            done[plan.index] = record.motion.duration
            made += 1
            report(plan, done[plan.index], time.perf_counter() - t0)
    else:
        import multiprocessing

        from gesture.audio_features import warm_numba_cache

        warm_numba_cache()  # the workers then load librosa's kernels, none writes them
        ctx = multiprocessing.get_context("spawn")  # no forked copies of threads or sessions
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(config.voice, config.library)) as pool:  # fmt: skip
            running: dict[Future, TakePlan] = {}
            exhausted = False
            while prefix() is None:
                estimate = sum(done.values()) + sum(p.estimate_s for p in running.values())
                while not exhausted and len(running) < 2 * workers and (
                        estimate < target or not running):  # fmt: skip
                    plan = next_plan()
                    if plan is None:
                        exhausted = True
                        break
                    running[pool.submit(_work, plan, str(root), (window.length, window.hop))] = plan
                    estimate += plan.estimate_s
                if prefix() is not None or not running:
                    break
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in finished:
                    plan = running.pop(fut)
                    index, _, duration, _, compute = fut.result()
                    done[index] = duration
                    made += 1
                    report(plan, duration, compute)
            for fut in running:
                fut.cancel()
    last = prefix()
    if last is None:
        raise BootstrapError("the take plan ended before the corpus reached its length")
    ids = [by_index[k].take_id for k in range(last + 1)]
    manifest = finish_corpus(
        root, "bootstrap", cfg, window, ids,
        extra={"bootstrap": {"sentences": len(text), "voice": Path(
            config.voice).name if config.voice else "joe (packaged)",
            "library": config.library or "built-in"}},
    )  # fmt: skip
    m = json.loads(manifest.read_text())
    return BootstrapResult(root, ids, sum(done[k] for k in range(last + 1)) / 60.0, made,
                           skipped, time.perf_counter() - t_start, manifest, m["splits"])  # fmt: skip
