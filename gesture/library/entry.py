"""One gesture of a library: its SeG label, phase marks and G1 clip (`GestureEntry`).

Entries follow the SeG list's schema (Semantics-Aware Index, Copyright Source, Label,
Description, Contextual Meaning, Example). One label can have several clips (SeG has 544 BVH
files for 208 rows); each clip is one entry named `<LABEL_WITH_UNDERSCORES>-<k>`.

Owns the label normal form (`normalize_label`, `label_stem`), the five phase marks
(`PhaseMarks`, in seconds from the clip start, with their consistency check) and an entry's
line of gestures.jsonl (`GestureEntry.metadata`).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

import numpy as np

from control.motion import G1Motion
from gesture.library.errors import LibraryError

CLIP_DIR = "clips"
PHASE_NAMES = ("prep_start", "stroke_start", "stroke_peak", "stroke_end", "retract_end")
PHASE_SOURCES = ("authored", "auto", "manual")

_SOURCE_MARK = re.compile(r"\s*\[\s*\d+\s*\]\s*$")


# ----------------------------------------------------------------------------- labels


def normalize_label(text: str) -> str:
    """`' hand  wave [1] '` -> `'HAND WAVE'`: SeG source mark stripped, spaces collapsed, upper."""
    return " ".join(_SOURCE_MARK.sub("", str(text)).split()).upper()


def label_stem(label: str) -> str:
    """The SeG file-name form of a label: spaces become underscores (`ARMS_WELCOME`)."""
    return normalize_label(label).replace(" ", "_")


# ----------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class PhaseMarks:
    """Gesture phases in seconds from the clip start (McNeill/Kita phases)."""

    prep_start: float
    stroke_start: float
    stroke_peak: float
    stroke_end: float
    retract_end: float

    def as_tuple(self) -> tuple[float, ...]:
        return tuple(getattr(self, n) for n in PHASE_NAMES)

    def to_dict(self) -> dict[str, float]:
        return {n: round(float(getattr(self, n)), 4) for n in PHASE_NAMES}

    @classmethod
    def from_dict(cls, values: dict, where: str) -> PhaseMarks:
        if not isinstance(values, dict):
            raise LibraryError(f"{where}: 'phases' must be an object with {', '.join(PHASE_NAMES)}")
        missing = [n for n in PHASE_NAMES if n not in values]
        if missing:
            raise LibraryError(f"{where}: phases lack {', '.join(missing)}")
        try:
            return cls(**{n: float(values[n]) for n in PHASE_NAMES})
        except (TypeError, ValueError):
            raise LibraryError(f"{where}: phase marks must be numbers (seconds)") from None

    def problems(self, duration: float) -> list[str]:
        """What is wrong with these marks for a clip of `duration` seconds (empty: fine)."""
        values = self.as_tuple()
        out = []
        if not all(np.isfinite(values)):
            out.append("phase marks must be finite")
        elif any(b < a - 1e-6 for a, b in itertools.pairwise(values)):
            out.append("phase marks must not decrease: " + ", ".join(
                f"{n}={v:.2f}" for n, v in zip(PHASE_NAMES, values)))  # fmt: skip
        elif values[0] < -1e-6 or values[-1] > duration + 1e-6:
            out.append(f"phase marks must lie within the clip [0, {duration:.2f}] s")
        return out


@dataclass
class GestureEntry:
    """One gesture clip with its SeG metadata and phase marks."""

    name: str  # unique in a library; also the clip file stem, e.g. HAND_WAVE-1
    label: str  # normalized SeG label, e.g. HAND WAVE
    motion: G1Motion
    phases: PhaseMarks
    meaning: str = ""  # SeG "Contextual Meaning"
    description: str = ""
    example: str = ""  # an example sentence the gesture goes with
    index: str = ""  # SeG "Semantics-Aware Index"
    source: str = ""  # SeG "Copyright Source", or who authored the clip
    tags: tuple[str, ...] = ()
    phases_from: str = "auto"  # authored (keyframes) | auto (detect_phases) | manual (edited)
    # Whether the MotionTracker executes the clip without falling (None: not checked). A clip it
    # falls on stays in the library, marked, and retrieval never picks it.
    executable: bool | None = None

    @property
    def duration(self) -> float:
        return self.motion.duration

    @property
    def clip_path(self) -> str:
        return f"{CLIP_DIR}/{self.name}.npz"

    def metadata(self) -> dict:
        """The entry's line in gestures.jsonl (without the clip itself)."""
        return {
            "name": self.name,
            "label": self.label,
            "index": self.index,
            "description": self.description,
            "meaning": self.meaning,
            "example": self.example,
            "source": self.source,
            "tags": list(self.tags),
            "clip": self.clip_path,
            "duration_s": round(self.duration, 4),
            "phases": self.phases.to_dict(),
            "phases_from": self.phases_from,
            **({} if self.executable is None else {"executable": self.executable}),
        }
