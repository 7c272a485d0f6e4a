"""Checking gesture clips: joint limits, self-collision, phases, and a rollout in the sim.

`validate_entry` checks one entry against `ValidationOptions`: joint limits with a margin,
self-collision in every frame (control.clearance), consistent phase marks, optionally the home
pose at both ends and a duration range, and optionally a rollout through the simulation with a
controller from control.rollout, counting falls. `EntryReport` holds what one entry got wrong,
`LibraryReport` the reports of a library and the `bench library` metrics.
`BUILTIN_VALIDATION` is the stricter rule set the built-in library is authored to.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from control.clearance import SelfCollisionChecker
from control.controllers import make_controller
from control.joints import home_pose
from control.robot import joint_limits
from control.rollout import rollout
from control.sim import G1Sim
from gesture.library.entry import GestureEntry

LIMIT_MARGIN = 0.05  # fraction of each joint range a library clip keeps clear at both ends
BUILTIN_DURATION_RANGE = (1.2, 4.0)  # s, every built-in gesture from home back to home


@dataclass
class EntryReport:
    """Validation of one entry."""

    name: str
    label: str
    duration: float
    limit_violations: list[str] = field(default_factory=list)
    self_collision_frames: int = 0
    collision_pairs: set[tuple[str, str]] = field(default_factory=set)
    fell: bool | None = None  # None: not simulated
    fall_time: float | None = None
    problems: list[str] = field(default_factory=list)  # phases, home pose, duration
    marked: bool = False  # the entry is marked not executable (kept, never retrieved)

    @property
    def ok(self) -> bool:
        return (not self.limit_violations and not self.self_collision_frames
                and not self.fell and not self.problems)  # fmt: skip

    def summary(self) -> str:
        if self.ok:
            return "ok"
        parts = list(self.problems) + self.limit_violations[:2]
        if self.self_collision_frames:
            pairs = ", ".join(f"{a}/{b}" for a, b in sorted(self.collision_pairs)[:3])
            parts.append(f"self-collision in {self.self_collision_frames} frames ({pairs})")
        if self.fell:
            parts.append(f"the robot fell at {self.fall_time:.2f} s")
        return "; ".join(parts)


@dataclass
class LibraryReport:
    """The entry reports of a whole library."""

    entries: list[EntryReport]

    @property
    def ok(self) -> bool:
        return all(e.ok for e in self.entries)

    def metrics(self) -> dict:
        """The `bench library` metrics (limit_violations counts entry-joint pairs)."""
        durations = [e.duration for e in self.entries]
        return {
            "entries": len(self.entries),
            "labels": len({e.label for e in self.entries}),
            "limit_violations": sum(len(e.limit_violations) for e in self.entries),
            "self_collision_frames": sum(e.self_collision_frames for e in self.entries),
            "falls": sum(bool(e.fell) for e in self.entries),
            "marked": sum(e.marked for e in self.entries),
            "mean_duration_s": round(float(np.mean(durations)), 3) if durations else 0.0,
        }


@dataclass(frozen=True)
class ValidationOptions:
    """What `validate_entry` checks."""

    margin: float = LIMIT_MARGIN
    simulate: bool = True  # run every clip through the sim with `controller` and count falls
    controller: str = "policy"  # the MotionTracker, which executes every gesture on the robot
    require_home: bool = False  # clips must start and end at the home pose (built-in library)
    home_tolerance: float = 0.02  # rad
    duration_range: tuple[float, float] | None = None  # s, e.g. (1.2, 4.0) for the built-in


BUILTIN_VALIDATION = ValidationOptions(require_home=True, duration_range=BUILTIN_DURATION_RANGE)


def validate_entry(entry: GestureEntry, options: ValidationOptions = ValidationOptions(),
                   checker: SelfCollisionChecker | None = None) -> EntryReport:  # fmt: skip
    """Joint limits (with margin), self-collision per frame, phases, and optionally a rollout."""
    m = entry.motion
    report = EntryReport(entry.name, entry.label, m.duration, marked=entry.executable is False)
    report.limit_violations = m.validate(joint_limits(), options.margin)
    checker = checker or SelfCollisionChecker()
    report.self_collision_frames, report.collision_pairs = checker.colliding_frames(m)
    report.problems += entry.phases.problems(m.duration)
    if options.require_home:
        home = home_pose()
        for where, q in (("start", m.joint_pos[0]), ("end", m.joint_pos[-1])):
            err = float(np.abs(q - home).max())
            if err > options.home_tolerance:
                report.problems.append(f"does not {where} at the home pose ({err:.3f} rad off)")
    if options.duration_range is not None:
        lo, hi = options.duration_range
        if not lo - 1e-6 <= m.duration <= hi + 1e-6:
            report.problems.append(f"lasts {m.duration:.2f} s, outside {lo}-{hi} s")
    if options.simulate:
        sim = G1Sim()
        result = rollout(m, sim, make_controller(options.controller, sim))
        report.fell = bool(result.fell or result.unstable)
        report.fall_time = result.fall_time if result.fell else (
            float(result.times[-1]) if result.unstable and len(result.times) else None)  # fmt: skip
    return report
