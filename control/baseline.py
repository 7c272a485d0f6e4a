"""Baseline tracking controller: PD with a target velocity plus whole-body inverse dynamics.

PD alone cannot hold the G1 up with real gains (it topples about the ankles in about 1.2 s).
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

from control.command import MotorTargets
from control.joints import GainSet, gains
from control.motion.rotations import quat_conj, quat_mul, quat_to_rotvec, rotvec_between
from control.reference import ReferenceFrame
from control.robot import RobotIndex
from control.sim import G1Sim


@dataclass(frozen=True)
class BaselineConfig:
    # Soft virtual springs on the pelvis (1/s^2, 1/s): stiffer ones ask the feet for wrenches
    # they cannot give on brisk gestures (measured on held-out gestures and G1 Moves).
    base_kp_pos: float = 20.0
    base_kd_pos: float = 8.0
    base_kp_height: float = 20.0
    base_kd_height: float = 8.0
    base_kp_rot: float = 20.0
    base_kd_rot: float = 8.0
    moment_weight: float = 30.0  # how much costlier a foot moment is than a foot force
    max_joint_acc: float = 20.0  # rad/s^2 of reference acceleration fed forward
    balance_com: bool = True  # spring the centre of mass (not the pelvis) over the soles
    com_pelvis_blend: float = 0.0  # 0: pure CoM balance; 1: also pull the pelvis home
    feed_forward: bool = True


class WholeBodyID:
    """Steps 1-4 above for one robot state; shared by the controller and the batched trainer."""

    def __init__(self, model: mujoco.MjModel, config: BaselineConfig = BaselineConfig()):
        self.config = config
        self.index = RobotIndex.of(model)
        # The inverse-dynamics copy sees no contacts or constraints: feet wrenches are ours.
        self.model = copy.copy(model)
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        self.data = mujoco.MjData(self.model)
        nv = model.nv
        self._jacp = np.zeros((3, nv))
        self._jacr = np.zeros((3, nv))
        self._jac = np.zeros((12, nv))
        self._full_m = np.zeros((nv, nv))
        feet = set(self.index.feet)
        self._sole_geoms = np.array([g for g in range(model.ngeom)
                                     if model.geom_bodyid[g] in feet
                                     and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE])  # fmt: skip
        self._inv_soles = 1.0 / max(1, len(self._sole_geoms))
        w = np.array([1.0, 1.0, 1.0] + [config.moment_weight] * 3)
        self._inv_weight = 1.0 / np.concatenate([w, w])

    def torques(self, qpos: np.ndarray, qvel: np.ndarray, ref: ReferenceFrame,
                feet_loaded: tuple[bool, bool]) -> np.ndarray:  # fmt: skip
        """Joint torques (29,) that hold the measured pose up with the reference accelerations."""
        return self.torques_batch(
            qpos[None], qvel[None], ref.joint_acc[None], ref.root_pos[None],
            ref.root_quat[None], np.array([feet_loaded], dtype=bool),
        )[0]  # fmt: skip

    def torques_batch(self, qpos: np.ndarray, qvel: np.ndarray, joint_acc: np.ndarray,
                      ref_root_pos: np.ndarray, ref_root_quat: np.ndarray,
                      feet_loaded: np.ndarray) -> np.ndarray:  # fmt: skip
        """The same for B robots at once: (B,36), (B,35), (B,29), (B,3), (B,4), (B,2) -> (B,29).

        Inverse dynamics is linear in the accelerations, so MuJoCo runs once per robot with
        the joint accelerations only; the base acceleration's share (M[:, :6] a_base) and the
        foot-wrench split are then done for all robots together in numpy.
        """
        cfg, d, m, idx = self.config, self.data, self.model, self.index
        n, nv = len(qpos), m.nv
        qfrc0 = np.empty((n, nv))
        m_base = np.empty((n, nv, 6))
        jac = np.empty((n, 12, nv))
        com = np.empty((n, 3))
        jac_com = np.empty((n, 3, nv))
        support = np.empty((n, 3))
        full_m = self._full_m
        acc = np.clip(joint_acc, -cfg.max_joint_acc, cfg.max_joint_acc)
        for i in range(n):
            d.qpos[:] = qpos[i]
            d.qvel[:] = qvel[i]
            d.qacc[:] = 0.0
            # Brisk references ask for accelerations the motors cannot give; feeding them
            # forward in full makes the legs push the robot off the floor.
            d.qacc[idx.dof_adr] = acc[i]
            mujoco.mj_inverse(m, d)
            qfrc0[i] = d.qfrc_inverse
            mujoco.mj_fullM(m, d, full_m)
            m_base[i] = full_m[:, :6]
            for k, body in enumerate(idx.feet):
                mujoco.mj_jacBody(m, d, self._jacp, self._jacr, body)
                jac[i, 6 * k : 6 * k + 3] = self._jacp
                jac[i, 6 * k + 3 : 6 * k + 6] = self._jacr
            if cfg.balance_com:
                com[i] = d.subtree_com[idx.pelvis]
                mujoco.mj_jacSubtreeCom(m, d, self._jacp, idx.pelvis)
                jac_com[i] = self._jacp
                support[i] = d.geom_xpos.take(self._sole_geoms, axis=0).sum(axis=0) * self._inv_soles
        # Base acceleration: spring-damper toward the reference pelvis pose (world frame for
        # position, pelvis frame for rotation, matching the free joint's dofs).
        a_base = np.zeros((n, 6))
        pos_err = ref_root_pos - qpos[:, :3]
        if cfg.balance_com:
            # Keep the whole-body centre of mass over the middle of the soles: the pelvis
            # moves against the swing of the arms and waist instead of being held still.
            com_vel = np.einsum("bij,bj->bi", jac_com, qvel)
            target = support[:, :2] + cfg.com_pelvis_blend * pos_err[:, :2]
            a_base[:, :2] = cfg.base_kp_pos * (target - com[:, :2]) - cfg.base_kd_pos * com_vel[:, :2]
        else:
            a_base[:, :2] = cfg.base_kp_pos * pos_err[:, :2] - cfg.base_kd_pos * qvel[:, :2]
        a_base[:, 2] = cfg.base_kp_height * pos_err[:, 2] - cfg.base_kd_height * qvel[:, 2]
        if n == 1:  # the controller's case: plain floats beat a dozen tiny numpy calls
            rot_err = np.array([rotvec_between(qpos[0, 3:7], ref_root_quat[0])])
        else:
            rot_err = quat_to_rotvec(quat_mul(quat_conj(qpos[:, 3:7]), ref_root_quat))
        a_base[:, 3:] = cfg.base_kp_rot * rot_err - cfg.base_kd_rot * qvel[:, 3:6]
        tau_full = qfrc0 + np.einsum("bij,bj->bi", m_base, a_base)
        # Smallest (weighted) foot wrenches that supply the base wrench; unloaded feet get none.
        loaded = np.where(feet_loaded.any(axis=1, keepdims=True), feet_loaded, True)
        inv_w = self._inv_weight[None] * np.repeat(loaded.astype(float), 6, axis=1)  # (B,12)
        a = np.transpose(jac[:, :, :6], (0, 2, 1))  # (B, 6, 12)
        aw = a * inv_w[:, None, :]
        gram = aw @ np.transpose(a, (0, 2, 1)) + 1e-9 * np.eye(6)
        if n == 1:
            lam = np.linalg.solve(gram[0], tau_full[0, :6])[None, :, None]
        else:
            lam = np.linalg.solve(gram, tau_full[:, :6, None])  # (B, 6, 1)
        f = inv_w * (np.transpose(a, (0, 2, 1)) @ lam)[:, :, 0]
        tau = tau_full - np.einsum("bkj,bk->bj", jac, f)
        return tau[:, idx.dof_adr]


class BaselineController:
    """PD + whole-body inverse dynamics; zero learned parameters."""

    name = "baseline"

    def __init__(self, sim: G1Sim, config: BaselineConfig = BaselineConfig(),
                 gain_set: GainSet | None = None):  # fmt: skip
        self.sim = sim
        self.config = config
        g = gains(gain_set or sim.config.robot.gain_set)
        self.kp, self.kd = g.kp, g.kd
        self.id = WholeBodyID(sim.model, config)

    def reset(self) -> None:
        """Nothing to forget between episodes: the controller is stateless."""

    def feed_forward(self, ref: ReferenceFrame) -> np.ndarray:
        sim = self.sim
        return self.id.torques(sim.data.qpos, sim.data.qvel, ref, sim.feet_loaded())

    def motor_targets(self, ref: ReferenceFrame) -> MotorTargets:
        """The reference as PD targets, the inverse dynamics as the feed-forward torque."""
        tau = self.feed_forward(ref) if self.config.feed_forward else np.zeros_like(ref.joint_pos)
        return MotorTargets(ref.joint_pos, ref.joint_vel, tau)

    def targets(self, ref: ReferenceFrame) -> np.ndarray:
        """Servo targets (29,) for this control step."""
        return self.motor_targets(ref).servo_targets(self.kp, self.kd)


class PDController:
    """Plain PD on the reference (what falls over): the floor every controller must beat."""

    name = "pd"

    def __init__(self, sim: G1Sim, gain_set: GainSet | None = None):
        g = gains(gain_set or sim.config.robot.gain_set)
        self.kp, self.kd = g.kp, g.kd

    def reset(self) -> None:
        """Stateless."""

    def motor_targets(self, ref: ReferenceFrame) -> MotorTargets:
        return MotorTargets(ref.joint_pos, ref.joint_vel, np.zeros_like(ref.joint_pos))

    def targets(self, ref: ReferenceFrame) -> np.ndarray:
        return self.motor_targets(ref).servo_targets(self.kp, self.kd)
