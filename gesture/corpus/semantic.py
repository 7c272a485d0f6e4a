"""Semantic gestures of a bootstrap take: library clips placed on the words that mean them.

`SemanticPlacer.place` finds the cue matches of a take's words (gesture.corpus.cues), keeps
each with a probability set by the cue's weight and the take's expressiveness (a deictic cue
only on a prominent word, and rarely), picks one of the matched labels and one of its clips,
and times the clip (stretched by 0.9..1.1) so its stroke peak lands on the prominence peak of
the span's most prominent word. A clip stays 0.05 s inside the take, 0.25 s clear of the other
semantic gestures, and a label waits 6 s before it is used again. Clips add waist and arm
offsets from home (legs keep the stance); a clip that does not start and end at home is faded
in and out over 0.3 s. Random choices come from the generator passed in, in a fixed order.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from control.joints import LEG_JOINTS
from control.motion import REFERENCE_FPS
from control.motion.keyframes import minimum_jerk
from gesture.corpus.cues import Cue, match_cues
from gesture.corpus.tracks import Gesture

if TYPE_CHECKING:
    from gesture.library import GestureLibrary


class SemanticPlacer:
    """Places library clips on a take's meaning cues (see the module docstring)."""

    def __init__(self, library: GestureLibrary, cues: list[Cue], rng: np.random.Generator,
                 expressiveness: float, home: np.ndarray):  # fmt: skip
        self.library = library
        self.cues = cues
        self.rng = rng
        self.e = expressiveness
        self.home = home

    def place(self, words, prominence, duration: float, t: np.ndarray) -> list[Gesture]:
        """Library gestures for a take's words at frame times `t` (duration s), in cue order."""
        rng = self.rng
        matches = match_cues([w.text for w in words], self.cues)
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
            entries = self.library.lookup(label)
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
