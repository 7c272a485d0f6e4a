"""Controllers by name: what the CLI, the chat and the benchmarks ask for.

`baseline` (PD with a target velocity plus whole-body inverse dynamics), `pd` (PD alone) and
`policy` (the learned MotionTracker on top of the baseline). Every controller has `reset()` and
`targets(frame: ReferenceFrame) -> servo targets (29,)`.

`state` says what the controller reads: "estimated" (the default, what a real G1 can know: an
control.estimation.EstimatedRobot fed by the simulator's IMU and encoders, kept by the
Stepper as `controller.observer`) or "privileged" (the simulator's true state). A robot that
is estimated already (the DDS bridge) is read as it is.
"""

from __future__ import annotations

from control.baseline import BaselineController, PDController
from control.errors import UserError
from control.estimation import STATES, EstimatedRobot
from control.sim import G1Sim

CONTROLLERS = ("baseline", "pd", "policy")


class ControllerError(UserError):
    """An unknown controller name."""


def make_controller(name: str, sim: G1Sim, *, state: str = "estimated", **kwargs):
    """A controller by CLI name on `sim`; `kwargs` go to the policy (e.g. `checkpoint`)."""
    if state not in STATES:
        raise ControllerError(f"unknown state {state!r}; choose one of {', '.join(STATES)}")
    observer = None
    robot = sim
    if state == "estimated" and not isinstance(sim, EstimatedRobot):
        robot = observer = EstimatedRobot(sim.model, sim.config, source=sim)
    if name == "baseline":
        controller = BaselineController(robot)
    elif name == "pd":
        controller = PDController(robot)
    elif name == "policy":
        # torch loads with the policy only: the baseline and PD need none of it.
        from control.tracker.policy import TrackerController

        controller = TrackerController(robot, **kwargs)
    else:
        raise ControllerError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    controller.observer = observer
    return controller
