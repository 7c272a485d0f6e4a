"""Replay a reference motion through the simulated G1 into a rerun `.rrd` recording.

`replay_to_recording` tracks a G1Motion in the sim with a named controller (optionally pushed)
and writes the reference (as the ghost) and the simulated robot frame by frame, plus events for
the replay, a fall and an unstable simulation. It returns the rollout's result. With
`clearance` the controller keeps the hands clear of the body (control.clearance); the ghost shows
what it followed, the errors are against the motion as given.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from agent.media.rrd_writer import Recorder
from control.clearance import HandClearance
from control.controllers import make_controller
from control.motion import G1Motion
from control.robot import RobotConfig
from control.rollout import Push, RolloutResult, rollout
from control.sim import G1Sim, SimConfig


@dataclass(frozen=True)
class ReplayOptions:
    controller: str = "baseline"
    robot: RobotConfig = RobotConfig()
    push: Push | None = None
    ghost: bool = True
    checkpoint: Path | None = None  # tracker policy weights (controller "policy")
    clearance: bool = True  # hands kept clear of the body, as deployed


def replay_to_recording(motion: G1Motion, out: Path, options: ReplayOptions = ReplayOptions()
                        ) -> RolloutResult:  # fmt: skip
    """Track `motion` in the sim and write reference vs simulated robot to `out` (.rrd)."""
    sim = G1Sim(SimConfig(robot=options.robot))
    kwargs = {"checkpoint": options.checkpoint} if options.controller == "policy" else {}
    controller = make_controller(options.controller, sim, **kwargs)
    with Recorder(out, sim.model, ghost=options.ghost) as rec:
        rec.log_event(0.0, f"replay {motion.source or 'motion'} with the {options.controller} "
                      f"controller ({motion.duration:.1f} s)", kind="replay")  # fmt: skip

        def on_frame(t, s, ref_qpos):
            rec.log_frame(t, s.data, ref_qpos)

        result = rollout(motion, sim, controller, on_frame=on_frame, stop_on_fall=False,
                         push=options.push,
                         follow=HandClearance().clear_motion(motion) if options.clearance else None)
        if result.fell:
            rec.log_event(result.fall_time, "the robot fell", level="WARN", kind="fall")
        if result.unstable:
            t_end = float(result.times[-1]) if len(result.times) else 0.0
            rec.log_event(t_end, "simulation became unstable and stopped", level="ERROR",
                          kind="sim")  # fmt: skip
    return result
