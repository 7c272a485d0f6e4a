"""Speech to a G1 reference motion: retrieval + Motion-GPT beats + latent fusion.

`GestureSynthesizer.turn()` streams one spoken turn piece by piece (the TTS's phrases): each
`add(chunk)` returns the motion of exactly that piece of audio, continuing from what was sent
before, so the robot can move to phrase 1 while phrase 2 is being synthesized. Per piece:

1. audio features of the piece (computed with 1 s of the preceding audio as context);
2. Motion-GPT continues the turn's beat tokens over the new frames (`gesture.models.motion_gpt`);
3. the retriever picks gestures for the piece's clauses and their anchor words; each stroke is
   planned on the anchor's prominent syllable (`gesture.fusion.place`), no gesture label twice
   in a turn and none closer than `min_gap_s` to the previous one;
4. fusion decodes the upper body; legs and root stay at the standing stance (the tracker keeps
   balance, the gestures are the arms and waist);
5. arms the beats leave near home rest there and breathe (`gesture.models.arm_rest`), the
   hands are kept clear of the body, joint limits and the slew limit are applied.

Pieces are decoded with all latents known so far; a later piece can therefore decode the seam
frames slightly differently from what was sent, and the difference is faded out over
`seam_s` so the reference never jumps. A turn starts from the rest pose and `finish()` returns
to it with a minimum-jerk retraction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from control.errors import UserError
from control.joints import ARM_JOINTS, HOME_PELVIS_HEIGHT, WAIST_JOINTS, home_pose
from control.motion import REFERENCE_FPS, G1Motion, minimum_jerk
from gesture.audio_features import extract, word_prominence
from gesture.fusion import FusionConfig, LatentFuser, Placement, place
from gesture.library import GestureLibrary, load_library
from gesture.models.arm_rest import ArmRest, RestConfig
from gesture.models.motion_gpt import GUIDANCE, TEMPERATURE, TOP_K
from gesture.models.rvq import DOWNSAMPLE, MotionTokenizer

FPS = REFERENCE_FPS
class SynthesisError(UserError):
    """Gesture synthesis cannot run (a model is missing or the input is unusable)."""


@dataclass(frozen=True)
class GestureEvent:
    """One gesture of a turn; times in seconds of turn time."""

    label: str
    kind: str  # "semantic": a library gesture
    anchor_word: str
    start: float
    stroke: float
    end: float
    score: float
    blend: str = "latent"  # latent | motion (see gesture.fusion)


@dataclass
class Synthesis:
    motion: G1Motion | None  # 50 fps reference of exactly this piece (None: under one frame)
    events: list[GestureEvent] = field(default_factory=list)
    # The first piece of a turn may start moving before the speech does (a gesture on the first
    # words needs its preparation): the motion begins `lead_in` seconds before the audio.
    lead_in: float = 0.0


@dataclass(frozen=True)
class SynthesisConfig:
    fusion: FusionConfig = FusionConfig()
    min_gap_s: float = 2.0  # between the strokes of two semantic gestures of a turn
    context_s: float = 1.0  # preceding audio given to the feature extractor
    seam_s: float = 0.2  # a decoding difference at a piece seam fades out over this
    start_s: float = 0.4  # from the rest pose into the beat motion at a turn's start
    finish_s: float = 0.6  # back to rest after the last piece
    lead_in_s: float = 0.8  # at most this much motion before a turn's speech starts
    waist_scale: float = 1.0  # scales the generated waist motion (beats only)
    temperature: float | tuple[float, ...] = TEMPERATURE  # Motion-GPT sampling (or per level)
    top_k: int = TOP_K
    guidance: float = GUIDANCE  # classifier-free guidance on the audio (1: none)
    # rad/s, a slew limit on the reference: at 10, 4 of 30 synthesized turns toppled the
    # baseline (2 the policy); at 7, none of 30, but a 158 s monologue without punctuation
    # toppled the policy twice; at 5, none (scripts/long_turn.py, docs/experiments).
    max_joint_speed: float = 5.0
    # Forearms and hands kept this far (m) from the body and each other (control.clearance):
    # fused gestures can pass the wrists through each other, and the simulated robot's hands
    # then collide. None: no guard.
    hand_clearance_m: float | None = 0.02
    # Arms near home rest there and breathe (gesture.models.arm_rest): the tokenizer cannot
    # express rest. None: the decoded arms as they are.
    rest: RestConfig | None = RestConfig()


def stance_motion(upper: np.ndarray, fps: float = FPS) -> G1Motion:
    """A standing G1Motion whose waist and arms follow `upper` (n, 29) joint rows."""
    n = len(upper)
    q = np.repeat(home_pose()[None], n, 0)
    cols = list(WAIST_JOINTS) + list(ARM_JOINTS)
    q[:, cols] = upper[:, cols]
    pos = np.tile([0.0, 0.0, HOME_PELVIS_HEIGHT], (n, 1))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return G1Motion(fps, pos, quat, q, source="g1talk synthesize")


def rest_motion(seconds: float) -> G1Motion:
    """The standing rest pose for `seconds` (idle between turns)."""
    n = max(1, int(round(seconds * FPS)))
    return stance_motion(np.repeat(home_pose()[None], n, 0))


def _limits() -> np.ndarray:
    from control.robot import joint_limits

    return joint_limits()


class GestureSynthesizer:
    """Loads the gesture models once; `turn()` starts a new spoken turn."""

    def __init__(self, library: GestureLibrary | None = None, *, seed: int = 0,
                 beats: bool = True, config: SynthesisConfig = SynthesisConfig(),
                 tokenizer: MotionTokenizer | None = None, retriever=None,
                 beat_generator=None):  # fmt: skip
        from gesture.retrieval import GestureRetriever

        self.library = library if library is not None else load_library()
        self.config = config
        self.seed = seed
        self.beat_generator = beat_generator
        if beats and beat_generator is None:
            from gesture.models.motion_gpt import BeatGenerator

            self.beat_generator = BeatGenerator.load(tokenizer=tokenizer)
        if tokenizer is None:
            tokenizer = (self.beat_generator.tokenizer if self.beat_generator is not None
                         else MotionTokenizer.load()[0])  # fmt: skip
        self.tokenizer = tokenizer
        self.retriever = retriever if retriever is not None else GestureRetriever(self.library)
        self.fuser = LatentFuser(tokenizer, config.fusion)
        self.limits = _limits()
        self.clearance = None
        if config.hand_clearance_m is not None:
            from control.clearance import ClearanceConfig, HandClearance

            self.clearance = HandClearance(ClearanceConfig(margin=config.hand_clearance_m))
        self._turns = 0
        # Rest-pose tokens: the base motion when beats are off, and the padding of a turn.
        # Only as many levels as the beat stream speaks, so the two join in one code array.
        rest = rest_motion(2.0)
        levels = (self.beat_generator.levels if self.beat_generator is not None
                  else tokenizer.cfg.levels)  # fmt: skip
        self._rest_codes = {p: c[:levels] for p, c in tokenizer.encode(rest).items()}

    @property
    def beats(self) -> bool:
        return self.beat_generator is not None

    def turn(self, lead_in_s: float | None = None, requested: str | None = None,
             ) -> TurnSynthesizer:  # fmt: skip
        """A new turn; `lead_in_s` (default: the config's) bounds motion before the speech;
        `requested`, a label the user asked for, is made on the turn's first spoken piece."""
        self._turns += 1
        lead = self.config.lead_in_s if lead_in_s is None else lead_in_s
        return TurnSynthesizer(self, seed=self.seed + self._turns - 1, lead_in_s=lead,
                               requested=requested)  # fmt: skip


class TurnSynthesizer:
    """One turn, piece by piece: `add(chunk)` for each spoken piece, then `finish()`."""

    def __init__(self, synth: GestureSynthesizer, seed: int = 0, lead_in_s: float = 0.0,
                 requested: str | None = None):  # fmt: skip
        self.synth = synth
        self._requested = requested
        # Internal time runs `origin` seconds ahead of turn time: room for a preparation that
        # starts before the first word. Placements are in internal time, events in turn time.
        self._lead = max(0, int(round(lead_in_s * FPS)))
        self.origin = self._lead / FPS
        self.first_frame: int | None = None  # internal frame of the first frame sent
        self.cfg = synth.config
        self.sample_rate: int | None = None
        self._audio = np.zeros(0, np.float32)
        self._features = np.zeros((0, 0), np.float32)
        self._onsets: list[float] = []
        self._codes = {"body": None, "arms": None}  # (levels, tokens) so far
        self._stream = (synth.beat_generator.stream(seed=seed, temperature=self.cfg.temperature,
                                                    top_k=self.cfg.top_k,
                                                    guidance=self.cfg.guidance)
                        if synth.beat_generator is not None else None)  # fmt: skip
        self.placements: list[Placement] = []
        self.events: list[GestureEvent] = []
        self._frames = 0  # internal frames done so far
        self._sent = False  # any motion sent yet
        self._last = home_pose().copy()  # the last joint row sent
        self._finished = False
        # Seeded per synthesizer, not per turn: one speaker keeps one way of breathing.
        self._rest = ArmRest(home_pose(), self.cfg.rest, synth.seed) if self.cfg.rest else None

    # -- audio
    def _append_audio(self, audio: np.ndarray, sample_rate: int, offset: float) -> None:
        if self.sample_rate is None:
            self.sample_rate = int(sample_rate)
        elif int(sample_rate) != self.sample_rate:
            raise SynthesisError(f"a piece at {sample_rate} Hz in a turn at {self.sample_rate} Hz")
        expected = int(round((offset + self.origin) * self.sample_rate))
        have = len(self._audio)
        if expected > have:  # a pause between pieces: silence
            self._audio = np.concatenate([self._audio, np.zeros(expected - have, np.float32)])
        elif expected < have:
            self._audio = self._audio[:expected]
        self._audio = np.concatenate([self._audio, np.asarray(audio, np.float32).reshape(-1)])

    def _piece_features(self, lo: int, hi: int):
        sr = self.sample_rate
        ctx = int(round(self.cfg.context_s * FPS))
        a = max(0, lo - ctx)
        seg = self._audio[int(round(a / FPS * sr)) : int(round(hi / FPS * sr))]
        feats = extract(seg, sr)
        f = feats.features[lo - a :]
        if len(f) < hi - lo:
            f = np.concatenate([f, np.repeat(f[-1:], hi - lo - len(f), 0)])
        onsets = [a / FPS + t for t in feats.onset_times if a / FPS + t >= lo / FPS]
        return feats, f[: hi - lo], onsets, a / FPS

    # -- beat tokens
    def _tokens(self) -> int:
        c = self._codes["arms"]
        return 0 if c is None else c.shape[1]

    def _extend_tokens(self, hi: int) -> None:
        need = int(math.ceil(hi / DOWNSAMPLE)) + 2 - self._tokens()  # +2: decoder look-ahead
        if need <= 0:
            return
        start = self._tokens() * DOWNSAMPLE
        n = need * DOWNSAMPLE
        if self._stream is not None:
            f = self._features[start : start + n]
            if len(f) < n:
                f = np.concatenate([f, np.repeat(f[-1:], n - len(f), 0)])
            new = self._stream.generate(f)
        else:
            new = {p: _repeat_codes(self.synth._rest_codes[p], need) for p in ("body", "arms")}
        for p in ("body", "arms"):
            piece = np.asarray(new[p], np.int64)[:, :need]
            cur = self._codes[p]
            self._codes[p] = piece if cur is None else np.concatenate([cur, piece], axis=1)

    # -- gestures
    def _retrieve(self, text: str, words: Sequence, feats, feats_start: float
                  ) -> list[Placement]:  # fmt: skip
        """Placed gestures for a piece; `feats` cover the audio from `feats_start` (turn time)."""
        if not text.strip() or not words:
            return []
        local = [_Shifted(w, -feats_start) for w in words]
        prom = {i: p for i, p in enumerate(word_prominence(feats, local))}
        used = {p.label for p in self.placements}
        out = []
        earliest = self._frames / FPS
        if self._requested is not None:
            asked = self._requested_placement(words, prom, feats_start, earliest)
            if asked is not None:
                out.append(asked)
                used.add(asked.label)
        for r in self.synth.retriever.retrieve(text, words):
            if r.label in used:
                continue
            i = r.anchor_index
            syllable = (prom[i].peak_time + feats_start) if i in prom else r.time
            strokes = [p.stroke for p in self.placements + out]
            if any(abs(syllable - s) < self.cfg.min_gap_s for s in strokes):
                continue
            entry = self.synth.library.lookup(r.entry_name)[0]
            p = place(entry, syllable, np.asarray(self._onsets), earliest, self.cfg.fusion,
                      anchor_word=r.anchor_word, score=r.score)  # fmt: skip
            if p is not None:
                out.append(p)
                used.add(p.label)
        return out

    def _requested_placement(self, words: Sequence, prom: dict, feats_start: float,
                             earliest: float) -> Placement | None:  # fmt: skip
        """The asked-for gesture on the first piece, its stroke on the latest word that leaves
        it room (the acknowledgement's end: "Sure, watch this")."""
        label, self._requested = self._requested, None  # one try: the first spoken piece
        entries = self.synth.retriever.library.lookup(label)
        if not entries:  # not in the library, or not executable
            return None
        for i in range(len(words) - 1, -1, -1):
            syllable = (prom[i].peak_time + feats_start) if i in prom else words[i].stress_time
            p = place(entries[0], syllable, np.asarray(self._onsets), earliest, self.cfg.fusion,
                      anchor_word=words[i].text, score=1.0)  # fmt: skip
            if p is not None:
                return p
        return None

    # -- pieces
    def add(self, chunk) -> Synthesis:
        """The motion of one spoken piece (agent.speech.tts.SpeechChunk or anything with its fields)."""
        return self.add_audio(chunk.text, chunk.audio, chunk.sample_rate, chunk.words,
                              chunk.offset)  # fmt: skip

    def add_audio(self, text: str, audio: np.ndarray, sample_rate: int, words: Sequence,
                  offset: float) -> Synthesis:  # fmt: skip
        """Like `add`: `words` in turn time, `offset` the piece's start in turn time."""
        if self._finished:
            raise SynthesisError("this turn is finished; start a new one with turn()")
        if np.asarray(audio).size == 0:
            return Synthesis(None, [])
        self._append_audio(audio, sample_rate, offset)
        words = [_Shifted(w, self.origin) for w in words]
        lo = self._frames
        hi = max(lo, int(round(len(self._audio) / self.sample_rate * FPS)))
        if hi == lo:
            return Synthesis(None, [])
        feats, f, onsets, feats_start = self._piece_features(lo, hi)
        if self._features.shape[1] != f.shape[1]:
            self._features = np.zeros((0, f.shape[1]), np.float32)
        # Frames already generated past `lo` used padded features; replace them with real ones.
        self._features = np.concatenate([self._features[:lo], f])
        self._onsets += onsets
        self._extend_tokens(hi)
        new = self._retrieve(text, words, feats, feats_start)
        first = len(self.placements)
        self.placements += new
        lead_in = 0.0
        if self.first_frame is None:  # start moving early only as far as a preparation needs
            early = [int(math.floor(p.start * FPS)) for p in new]
            lo = max(0, min([self._lead] + early))
            self.first_frame = lo
            lead_in = (self._lead - lo) / FPS
        upper = self._decode(lo, hi)
        events = []
        o = self.origin
        for k, p in enumerate(new, start=first):
            ev = GestureEvent(p.label, "semantic", p.anchor_word, round(p.start - o, 3),
                              round(p.stroke - o, 3), round(p.end - o, 3), round(p.score, 4),
                              self._modes.get(k, "latent"))  # fmt: skip
            events.append(ev)
        self.events += events
        self._frames = hi
        return Synthesis(stance_motion(upper), events, lead_in)

    def _beat_waist(self, lo: int, hi: int) -> np.ndarray:
        """Waist joints (hi - lo, 3) of the beat motion: only the tokens around [lo, hi) are
        decoded (with context), not the whole turn again for every piece."""
        tok, cfg = self.synth.tokenizer, self.cfg
        codes = self._codes["body"]
        t0 = max(0, lo // DOWNSAMPLE - 8)
        t1 = min(codes.shape[1], int(math.ceil(hi / DOWNSAMPLE)) + 2)
        body = tok.features_of_latent("body", tok.latent_of_codes("body", codes[:, t0:t1]))
        rows = body[lo - t0 * DOWNSAMPLE : hi - t0 * DOWNSAMPLE, -len(WAIST_JOINTS) :]
        home = home_pose()[list(WAIST_JOINTS)]
        return home + cfg.waist_scale * (rows - home)

    def _decode(self, lo: int, hi: int) -> np.ndarray:
        synth, cfg = self.synth, self.cfg
        tok = synth.tokenizer
        z_arms = tok.latent_of_codes("arms", self._codes["arms"])
        home = home_pose()
        waist = self._beat_waist(max(0, lo - 1), hi)  # from lo - 1: the seam check below
        piece = synth.fuser.fuse(z_arms, waist[lo - max(0, lo - 1) :], self.placements, lo, hi)
        self._modes = piece.modes
        rows = np.repeat(home[None], hi - lo, 0)
        rows[:, list(ARM_JOINTS)] = piece.arms
        rows[:, list(WAIST_JOINTS)] = piece.waist
        rows = self._rested(rows, lo)
        # Continuity with what was already sent (or with the rest pose at the turn start).
        n = hi - lo
        if not self._sent:
            k = np.arange(n) / max(cfg.start_s * FPS, 1)
            fade = 1.0 - minimum_jerk(k)
            rows = rows + fade[:, None] * (self._last[None] - rows[:1])
        else:
            # The decoder's view of frame lo-1 now, against what was actually sent.
            prev = synth.fuser.fuse(z_arms, waist[:1], self.placements, lo - 1, lo)
            prev_row = home.copy()
            prev_row[list(ARM_JOINTS)] = prev.arms[0]
            prev_row[list(WAIST_JOINTS)] = prev.waist[0]
            prev_row = self._rested(prev_row[None], lo - 1)[0]
            k = np.arange(1, n + 1) / max(cfg.seam_s * FPS, 1)
            fade = 0.5 * (1.0 + np.cos(math.pi * np.clip(k, 0.0, 1.0)))
            rows = rows + fade[:, None] * (self._last - prev_row)[None]
        rows = self._guarded(rows)
        self._last = rows[-1].copy()
        self._sent = True
        return rows

    def _rested(self, rows: np.ndarray, lo: int) -> np.ndarray:
        """Rest rendered on rows of frames lo.., semantic gestures' offsets passing unchanged."""
        if self._rest is None:
            return rows
        t = np.arange(lo, lo + len(rows)) / FPS
        semantic = np.zeros(len(rows))
        for p in self.placements:
            semantic = np.maximum(semantic, p.weight(t, self.cfg.fusion))
        return self._rest.apply(rows, lo, keep=semantic)

    def _guarded(self, rows: np.ndarray) -> np.ndarray:
        """Hands kept clear of the body, joint limits, then the slew limit from what was sent.

        After a seam the fade carries the previous piece's clearance a little while the guard
        clears again, so an arm may stand out a bit further than needed for up to `seam_s`."""
        synth = self.synth
        if synth.clearance is not None:
            rows = synth.clearance.clear(rows)
        lim = synth.limits
        return _rate_limited(np.clip(rows, lim[:, 0], lim[:, 1]), self._last,
                             self.cfg.max_joint_speed / FPS)  # fmt: skip

    def finish(self) -> Synthesis:
        """The gestures still under way play out their retraction over the rest pose, then a
        minimum-jerk return to rest (cutting a raised arm short drops it fast enough to topple
        the robot)."""
        self._finished = True
        pieces = []
        lo = self._frames
        hi = max([lo] + [int(math.ceil(p.end * FPS)) for p in self.placements])
        if hi > lo:
            need = int(math.ceil(hi / DOWNSAMPLE)) + 2 - self._tokens()
            if need > 0:  # silence after the speech: the rest pose under the retraction
                for part in ("body", "arms"):
                    rest = _repeat_codes(self.synth._rest_codes[part], need)
                    self._codes[part] = np.concatenate([self._codes[part], rest], axis=1)
            pieces.append(self._decode(lo, hi))
        # A minimum-jerk move peaks at 1.875 x its mean speed: slow enough for the slew limit.
        far = float(np.abs(home_pose() - self._last).max())
        seconds = max(self.cfg.finish_s, 1.875 * far / self.cfg.max_joint_speed)
        n = max(1, int(round(seconds * FPS)))
        s = minimum_jerk(np.arange(1, n + 1) / n)[:, None]
        back = self._last[None] + s * (home_pose() - self._last)[None]
        if self.synth.clearance is not None:  # the way back may pass a hand by the hip
            lim = self.synth.limits
            back = np.clip(self.synth.clearance.clear(back), lim[:, 0], lim[:, 1])
            back[-1] = home_pose()  # clear of the body by construction (HandClearance)
        pieces.append(back)
        rows = np.concatenate(pieces)
        self._last = home_pose().copy()
        self._frames = hi + n
        return Synthesis(stance_motion(rows), [])


class _Shifted:
    """A timed word moved in time (word_prominence works on piece-local times)."""

    def __init__(self, word, shift: float):
        self.text = word.text
        self.start = word.start + shift
        self.end = word.end + shift
        self.stress_time = getattr(word, "stress_time", word.start) + shift
        stress = getattr(word, "stress", None)
        if stress is not None:
            self.stress = stress


def _rate_limited(rows: np.ndarray, previous: np.ndarray, max_step: float) -> np.ndarray:
    """Rows whose frame-to-frame change never exceeds max_step, starting from `previous`.

    A causal slew limiter makes fast strokes late; limiting the piece backwards first (the
    whole piece is known) lets a fast movement start earlier, and the forward pass then keeps
    the bound and the continuity with the frame sent before.
    """
    out = rows.copy()
    for i in range(len(out) - 2, -1, -1):
        out[i] = out[i + 1] + np.clip(out[i] - out[i + 1], -max_step, max_step)
    last = previous
    for i in range(len(out)):
        last = last + np.clip(out[i] - last, -max_step, max_step)
        out[i] = last
    return out


def _repeat_codes(codes: np.ndarray, n: int) -> np.ndarray:
    """n token columns taken from the middle of a static clip's codes (no edge effects)."""
    mid = codes.shape[1] // 2
    return np.repeat(codes[:, mid : mid + 1], n, axis=1)


def concat_motions(pieces: Sequence[G1Motion]) -> G1Motion:
    pieces = [p for p in pieces if p is not None]
    return G1Motion(
        FPS,
        np.concatenate([p.root_pos for p in pieces]),
        np.concatenate([p.root_quat for p in pieces]),
        np.concatenate([p.joint_pos for p in pieces]),
        source="g1talk synthesize",
    )


def synthesize(text: str, audio: np.ndarray, word_times: Sequence, sample_rate: int = 22050,
               synthesizer: GestureSynthesizer | None = None,
               ) -> tuple[G1Motion, list[GestureEvent]]:  # fmt: skip
    """One whole turn at once: the reference motion (audio + the return to rest) and events."""
    synth = synthesizer or GestureSynthesizer()
    turn = synth.turn(lead_in_s=0.0)  # the motion starts with the audio
    a = turn.add_audio(text, audio, sample_rate, word_times, 0.0)
    b = turn.finish()
    return concat_motions([a.motion, b.motion]), turn.events
