"""What a bootstrap worker loads once and every take of it reuses.

`Resources` holds the speaker (a `TakeSpeaker` passed in by the caller; None where only motion
is composed again, as `recompose_take` does), the gesture library and its meaning cues, the G1
self-collision checker, the weight-shift kinematics and the joint limits. `Resources.load`
builds them; the library is the built-in one unless a library directory is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gesture.corpus.cues import Cue, library_cues
from gesture.corpus.rest import WeightShift
from gesture.corpus.speech import TakeSpeaker

if TYPE_CHECKING:
    from control.clearance import SelfCollisionChecker
    from gesture.library import GestureLibrary


@dataclass
class Resources:
    """What a worker loads once: the speaker, library, cues and the G1 model checks."""

    speaker: TakeSpeaker | None
    library: GestureLibrary
    cues: list[Cue]
    checker: SelfCollisionChecker
    shift: WeightShift
    limits: np.ndarray

    @classmethod
    def load(cls, speaker: TakeSpeaker | None = None, library: str | None = None,
             speech: bool = True) -> Resources:  # fmt: skip
        """Load everything but the speaker; `speech=False` leaves the speaker out."""
        from control.clearance import SelfCollisionChecker
        from control.robot import joint_limits
        from gesture.library import load_library

        lib = load_library(library)
        checker = SelfCollisionChecker()
        return cls(
            speaker=speaker if speech else None,
            library=lib,
            cues=library_cues(lib),
            checker=checker,
            shift=WeightShift(),
            limits=joint_limits(),
        )
