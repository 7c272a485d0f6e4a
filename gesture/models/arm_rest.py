"""Arms at rest between gestures: the home pose and a breath, where the decoded arm is near home.

Why a rendering step and not a token: at the 6 levels the Motion-GPT speaks, the tokenizer
reconstructs each 80 ms step to about 0.013 rad per joint, with errors independent from one
step to the next. A resting speaker's arms move by their breathing, 8-12 mrad at about 0.25 Hz.
Decoded, the recording's own resting arms therefore wobble at a median 0.48 rad/s against the
recorded 0.054 (docs/experiments/2026-12-18-stillness-between-gestures.md): no token sequence
can express rest. The tokens can say *that* an arm rests, by decoding near home; `ArmRest`
then renders that rest exactly, as the corpus composes it (home plus the rest stance's breath,
gesture.corpus.rest), and passes the offset of an arm that gestures unchanged. The breath (a
few mrad) is added on every frame, as the corpus adds it under its gestures too.

Per arm, with d the norm of its 7 joints' offset from home, the output offset is w(d) times
the decoded one, w rising smoothly from 0 at `inner` to 1 at `outer`. The map is continuous and
monotone in d, so an arm leaving home starts a little late and catches up, without a jump.
The breath is the corpus's model (its gains and rate range, rate drifting by 12 %, amplitude
swelling) in closed form in the frame index, where the corpus sums the rate over a whole take:
streamed pieces join seamlessly, and one seed gives one speaker.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from control.joints import LEFT_ARM_JOINTS, RIGHT_ARM_JOINTS
from control.motion import REFERENCE_FPS
from gesture.corpus.rest import BREATH_GAINS, BREATH_RATE_HZ

ARMS = (list(LEFT_ARM_JOINTS), list(RIGHT_ARM_JOINTS))
_ARM_BREATH = np.zeros_like(BREATH_GAINS)
_ARM_BREATH[ARMS[0] + ARMS[1]] = BREATH_GAINS[ARMS[0] + ARMS[1]]


@dataclass(frozen=True)
class RestConfig:
    inner: float = 0.05  # rad: an arm this close to home (norm over its 7 joints) rests
    outer: float = 0.15  # rad: from here on the decoded arm passes unchanged
    breathe: bool = True  # add the rest stance's breath to the arms (the waist is generated)

    def __post_init__(self) -> None:
        if not 0.0 <= self.inner < self.outer:
            raise ValueError(f"need 0 <= inner < outer, got {self.inner}, {self.outer}")


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class ArmRest:
    """Renders rest for one speaker (see the module docstring)."""

    def __init__(self, home: np.ndarray, cfg: RestConfig = RestConfig(), seed: int = 0):
        self.home = np.asarray(home, dtype=np.float64)
        self.cfg = cfg
        rng = np.random.default_rng(seed)
        # The rest stance's breath: rate around 0.25 Hz drifting by 12 %, amplitude swelling.
        self._f0 = rng.uniform(*BREATH_RATE_HZ)
        self._rate_period = rng.uniform(15, 30)
        self._rate_phase = rng.uniform(0, 2 * np.pi)
        self._phase0 = rng.uniform(0, 2 * np.pi)
        self._amp = rng.uniform(0.7, 1.3)
        self._amp_period = rng.uniform(10, 20)

    def breath(self, frames: np.ndarray) -> np.ndarray:
        """The breath (about -1.3 .. 1.3) at frame indices `frames` (50 fps)."""
        t = np.asarray(frames, dtype=np.float64) / REFERENCE_FPS
        w = 2 * np.pi / self._rate_period
        # Phase = 2 pi * integral of f0 (1 + 0.12 sin(w t + p)) dt, in closed form.
        integral = self._f0 * (t - 0.12 / w * (np.cos(w * t + self._rate_phase)
                                               - np.cos(self._rate_phase)))  # fmt: skip
        amp = self._amp * (1.0 + 0.2 * np.sin(2 * np.pi * t / self._amp_period))
        return amp * np.sin(2 * np.pi * integral + self._phase0)

    def rest_weight(self, rows: np.ndarray) -> np.ndarray:
        """(n, 2) how much of each arm's decoded offset from home passes (0 rests, 1 moves)."""
        cfg = self.cfg
        d = np.stack([np.linalg.norm(rows[:, a] - self.home[a], axis=1) for a in ARMS], axis=1)
        return _smoothstep((d - cfg.inner) / (cfg.outer - cfg.inner))

    def apply(self, rows: np.ndarray, first_frame: int = 0,
              keep: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Joint rows (n, 29) whose frame indices start at `first_frame` -> with rest rendered.

        `keep` (n,), 0..1: a share of each frame's offset that passes whatever the arm's
        distance from home, e.g. a semantic gesture's blend weight, so that its preparation
        leaves home on time."""
        out = np.array(rows, dtype=np.float64, copy=True)
        if not len(out):
            return out
        w = self.rest_weight(out)
        if keep is not None:
            keep = np.asarray(keep, dtype=np.float64)
            if keep.shape != (len(out),):
                raise ValueError(f"keep must be ({len(out)},), got {keep.shape}")
            w = np.maximum(w, np.clip(keep, 0.0, 1.0)[:, None])
        for k, a in enumerate(ARMS):
            out[:, a] = self.home[a] + w[:, k : k + 1] * (out[:, a] - self.home[a])
        if self.cfg.breathe:
            b = self.breath(first_frame + np.arange(len(out)))
            out += b[:, None] * _ARM_BREATH[None]
        return out
