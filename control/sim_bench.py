"""The simulation benchmark (`g1talk bench sim`): the baseline holds the home pose, then follows
the bundled wave; falls, speed on one core, and the arms' tracking error."""

from __future__ import annotations

import time

import torch

from control.controllers import make_controller
from control.motion import G1Motion
from control.motion.keyframes import BUNDLED_MOTION
from control.robot import RobotConfig
from control.rollout import rollout
from control.sim import G1Sim, SimConfig


def run_sim_bench(hold_seconds: float = 10.0, controller: str = "baseline",
                  robot: RobotConfig = RobotConfig()) -> dict:  # fmt: skip
    """The benchmark's metrics (one thread)."""
    torch.set_num_threads(1)
    cfg = robot
    sim = G1Sim(SimConfig(robot=cfg))
    ctl = make_controller(controller, sim)
    stand = G1Motion.standing(hold_seconds)
    wave = G1Motion.load(BUNDLED_MOTION)
    steps = 0
    t0 = time.perf_counter()
    hold = rollout(stand, sim, ctl)
    steps += len(hold.times)
    follow = None
    if not hold.fell:
        follow = rollout(wave, sim, ctl, start_from_reference=False)
        steps += len(follow.times)
    wall = time.perf_counter() - t0
    simulated = steps * sim.control_dt
    fell = hold.fell or (follow is not None and follow.fell)
    return {
        "seconds": round(hold_seconds, 3),
        "fell": bool(fell),
        "rtf": round(simulated / wall, 2),
        "control_step_ms": round(1e3 * wall / max(steps, 1), 4),
        "controller": controller,
        "gains": cfg.gain_set.value,
        "simulated_s": round(simulated, 2),
        "hold_pelvis_min_m": round(float(hold.sim_root_pos[:, 2].min()), 4),
        "follow_joint_rmse_mean": round(float(follow.joint_rmse.mean()), 5) if follow else None,
        "follow_arm_rmse_mean": round(float(follow.joint_rmse[15:].mean()), 5) if follow else None,
    }
