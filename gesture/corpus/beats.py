"""Beat gestures of a bootstrap take: short arm strokes on the accents of its speech.

`BeatPlacer.place` puts a stroke on prominent words (more often the more expressive the take),
its velocity peak up to 40 ms before the accent (gestures slightly lead speech), at least
MIN_BEAT_GAP apart and clear of the semantic gestures. Strokes within UNIT_GAP of each other,
not split by a semantic gesture, form a gesture unit: the arms rise to a hold pose, stroke
(down, forward, outward or a wrist flick; left, right or both hands; size from the take's
expressiveness and the word's prominence), return near the hold between strokes and retract to
home. Each move is a minimum-jerk keyframe segment, so a unit starts and ends at rest. Random
choices come from the generator passed in, in a fixed order.
"""

from __future__ import annotations

import numpy as np

from control.joints import JOINT_INDEX, NUM_JOINTS
from control.motion import REFERENCE_FPS
from gesture.corpus.tracks import Gesture, keyframe_track

BEAT_LEAD = (0.0, 0.04)  # s a stroke's velocity peak comes before its accent
MIN_BEAT_GAP = 0.45  # s between strokes
UNIT_GAP = 1.8  # s: strokes further apart start a new gesture unit
EVENT_GAP = 0.15  # s of rest kept between a gesture unit and a semantic gesture


class BeatPlacer:
    """Places beat gesture units on a take's accents (see the module docstring)."""

    def __init__(self, rng: np.random.Generator, expressiveness: float, home: np.ndarray):
        self.rng = rng
        self.e = expressiveness
        self.home = home

    def place(self, words, prominence, duration: float, t: np.ndarray,
              semantic: list[Gesture]) -> list[Gesture]:  # fmt: skip
        """Beat units for a take's prominent words, clear of its `semantic` gestures."""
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
                j = JOINT_INDEX[f"{side}_{part}"]
                out[j] = (value - self.home[j]) * scale
        return out
