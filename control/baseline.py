"""Baseline tracking controller: PD with a target velocity plus whole-body inverse dynamics.

PD alone cannot hold the G1 up with real gains (FACTS.md: it topples about the ankles in ~1.2 s).
Each control step this controller
1. asks for a base acceleration that pulls the pelvis back to its reference pose (a stiff
   virtual spring-damper on position and orientation: the balance feedback),
2. runs `mj_inverse` on a contact-free copy of the model at the measured state with that base
   acceleration and the reference joint accelerations,
3. gives the left-over base wrench to the two feet as the smallest foot wrenches that produce it
   (forces preferred over moments, a foot in the air gets none),
4. maps those foot wrenches through the foot Jacobians into joint torques, and
5. folds the feed-forward torque and the reference velocity into the servo targets:
   ctrl = q_ref + (kd * qd_ref + tau_ff) / kp, so the servos apply
   kp (q_ref - q) + kd (qd_ref - qd) + tau_ff.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from control.joints import GainSet, gains
from control.sim import G1Sim
from gesture.motion import quat_conj, quat_mul, quat_to_rotvec


@dataclass(frozen=True)
class ReferenceFrame:
    """What the robot should do at one control step."""

    joint_pos: np.ndarray  # (29,)
    joint_vel: np.ndarray  # (29,)
    joint_acc: np.ndarray  # (29,)
    root_pos: np.ndarray  # (3,) world
    root_quat: np.ndarray  # (4,) wxyz


@dataclass(frozen=True)
class BaselineConfig:
    base_kp_pos: float = 120.0  # 1/s^2, pelvis position spring (horizontal)
    base_kd_pos: float = 22.0  # 1/s
    base_kp_height: float = 80.0
    base_kd_height: float = 18.0
    base_kp_rot: float = 150.0  # 1/s^2, pelvis orientation spring
    base_kd_rot: float = 25.0
    moment_weight: float = 30.0  # how much costlier a foot moment is than a foot force
    feed_forward: bool = True


class BaselineController:
    """PD + whole-body inverse dynamics; zero learned parameters."""

    name = "baseline"

    def __init__(self, sim: G1Sim, config: BaselineConfig = BaselineConfig(),
                 gain_set: GainSet | None = None):  # fmt: skip
        self.sim = sim
        self.config = config
        g = gains(gain_set or sim.config.robot.gain_set)
        self.kp, self.kd = g.kp, g.kd
        # The inverse-dynamics copy sees no contacts or constraints: feet wrenches are ours.
        self.id_model = copy.copy(sim.model)
        self.id_model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.id_data = mujoco.MjData(self.id_model)
        nv = sim.model.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        w = np.array([1.0, 1.0, 1.0] + [config.moment_weight] * 3)
        self._inv_weight = 1.0 / np.concatenate([w, w])

    def reset(self) -> None:
        """Nothing to forget between episodes: the controller is stateless."""

    def feed_forward(self, ref: ReferenceFrame) -> np.ndarray:
        """Joint torques (29,) that hold the measured pose up with the reference accelerations."""
        sim, cfg, d = self.sim, self.config, self.id_data
        d.qpos[:] = sim.data.qpos
        d.qvel[:] = sim.data.qvel
        qacc = np.zeros(sim.model.nv)
        qacc[sim.index.dof_adr] = ref.joint_acc
        # Base spring-damper toward the reference pelvis pose (world frame for position,
        # pelvis frame for rotation, matching the free joint's dofs).
        pos_err = ref.root_pos - sim.data.qpos[:3]
        vel = sim.data.qvel[:3]
        qacc[0:2] = cfg.base_kp_pos * pos_err[:2] - cfg.base_kd_pos * vel[:2]
        qacc[2] = cfg.base_kp_height * pos_err[2] - cfg.base_kd_height * vel[2]
        q = sim.data.qpos[3:7]
        rot_err_local = quat_to_rotvec(quat_mul(quat_conj(q), ref.root_quat))
        qacc[3:6] = cfg.base_kp_rot * rot_err_local - cfg.base_kd_rot * sim.data.qvel[3:6]
        d.qacc[:] = qacc
        mujoco.mj_inverse(self.id_model, d)
        tau_full = d.qfrc_inverse.copy()

        # Feet in contact share the base wrench.
        jac_feet = []
        for body in sim.index.feet:
            mujoco.mj_jacBody(self.id_model, d, self._jacp, self._jacr, body)
            jac_feet.append(np.vstack([self._jacp, self._jacr]))
        in_contact = self._feet_loaded()
        if not any(in_contact):
            in_contact = [True, True]  # airborne: no good answer, keep the nominal split
        jac = np.vstack(jac_feet)  # (12, nv)
        inv_w = self._inv_weight * np.repeat(np.array(in_contact, dtype=float), 6)
        a = jac[:, :6].T  # (6, 12): how foot wrenches act on the base
        b = tau_full[:6]
        aw = a * inv_w
        f = inv_w * (a.T @ np.linalg.solve(aw @ a.T + 1e-9 * np.eye(6), b))
        tau = tau_full - jac.T @ f
        return tau[sim.index.dof_adr]

    def _feet_loaded(self) -> list[bool]:
        """Which feet touch something (the floor) now."""
        m, d = self.sim.model, self.sim.data
        bodies = m.geom_bodyid[d.contact.geom[: d.ncon]]
        return [bool(np.any(bodies == foot)) for foot in self.sim.index.feet]

    def targets(self, ref: ReferenceFrame) -> np.ndarray:
        """Servo targets (29,) for this control step."""
        ctrl = ref.joint_pos + (self.kd / self.kp) * ref.joint_vel
        if self.config.feed_forward:
            ctrl = ctrl + self.feed_forward(ref) / self.kp
        return ctrl


class PDController:
    """Plain PD on the reference (what falls over): the floor every controller must beat."""

    name = "pd"

    def __init__(self, sim: G1Sim, gain_set: GainSet | None = None):
        g = gains(gain_set or sim.config.robot.gain_set)
        self.kp, self.kd = g.kp, g.kd

    def reset(self) -> None:
        """Stateless."""

    def targets(self, ref: ReferenceFrame) -> np.ndarray:
        return ref.joint_pos + (self.kd / self.kp) * ref.joint_vel
