"""Controllers by name: what the CLI, the chat and the benchmarks ask for.

`baseline` (PD with a target velocity plus whole-body inverse dynamics), `pd` (PD alone) and
`policy` (the learned MotionTracker on top of the baseline). Every controller has `reset()` and
`targets(frame: ReferenceFrame) -> servo targets (29,)`.
"""

from __future__ import annotations

from control.baseline import BaselineController, PDController
from control.errors import UserError
from control.sim import G1Sim

CONTROLLERS = ("baseline", "pd", "policy")


class ControllerError(UserError):
    """An unknown controller name."""


def make_controller(name: str, sim: G1Sim, **kwargs):
    """A controller by CLI name on `sim`; `kwargs` go to the policy (e.g. `checkpoint`)."""
    if name == "baseline":
        return BaselineController(sim)
    if name == "pd":
        return PDController(sim)
    if name == "policy":
        # torch loads with the policy only: the baseline and PD need none of it.
        from control.tracker.policy import TrackerController

        return TrackerController(sim, **kwargs)
    raise ControllerError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
