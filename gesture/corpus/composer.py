"""One bootstrap take's motion: the rest stance plus the gestures that fit on the G1.

`Composer.compose` turns a take's words and their prominence into a 50 fps G1Motion and its
gesture events. The motion is the home pose plus a sum of offsets, each zero-velocity at its
ends so the sum has no velocity jumps: the rest stance (gesture.corpus.rest), semantic gestures
(gesture.corpus.semantic) and beat units (gesture.corpus.beats), which never overlap in time.
Every gesture is checked frame by frame on the G1 model (control.clearance's SelfCollisionChecker:
forearms and hands against torso, pelvis, thighs and each other) and against the joint ranges
(LIMIT_MARGIN of each range kept clear); an offending gesture is shrunk by SHRINK up to
MAX_SHRINKS times, then dropped. The generator passed in makes every random choice, rest first,
then semantic gestures, then beats, so a generator seed gives the same motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.joints import HOME_PELVIS_HEIGHT, NUM_JOINTS, home_pose
from control.motion import REFERENCE_FPS, G1Motion
from gesture.corpus.beats import BeatPlacer
from gesture.corpus.resources import Resources
from gesture.corpus.rest import rest_stance
from gesture.corpus.semantic import SemanticPlacer

LIMIT_MARGIN = 0.02  # fraction of each joint range a composed motion keeps clear
SHRINK = 0.6  # an offending gesture is scaled by this, up to MAX_SHRINKS times, then dropped
MAX_SHRINKS = 2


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

    def compose(self, words, prominence, num_frames: int) -> ComposedMotion:
        t = np.arange(num_frames) / REFERENCE_FPS
        duration = (num_frames - 1) / REFERENCE_FPS
        base, root = rest_stance(self.rng, self.res.shift, t)
        semantic = SemanticPlacer(self.res.library, self.res.cues, self.rng, self.e, self.home)
        gestures = semantic.place(words, prominence, duration, t)
        beats = BeatPlacer(self.rng, self.e, self.home)
        gestures += beats.place(words, prominence, duration, t, gestures)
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
