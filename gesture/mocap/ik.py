"""Two-stage differential IK with mink over a clip, one frame after the other.

A `FrameTask` per key body (`_KeyBodyTask`, the same residual computed into preallocated
buffers), `solve_ik` with daqp and damping, joint-range and velocity limits (3*pi rad/s by
default), warm start from the previous frame extrapolated at its velocity. Stage 1 drives the
orientations plus the hand and foot positions, stage 2 all key bodies (GMR's split). The first
frame iterates each stage until its error improves by less than `tol`; later frames take
`max_iters` steps per stage (1 by default: from the warm start a second step changed the hand
error by 0.07 mm on the test clips and cost half again the time; GMR allows up to 10). A frame
that ends in self-collision is solved again from the previous pose with mink's
`CollisionAvoidanceLimit` (arm links vs torso/pelvis/thighs and each other).

Contract: `TwoStageSolver.solve` takes targets (T,K,3) and (T,K,3,3) in the IK model's frame and
returns the model's qpos per frame (T,nq). `warm_up_ik` builds and caches the models and warms
the QP solver, the one-time cost a benchmark leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from control.joints import home_pose
from control.motion.rotations import matrix_to_quat
from gesture.mocap.config import RetargetConfig
from gesture.mocap.ik_model import IKRobot, ik_robot

try:  # mink's compiled Lie-group ops; without them the plain FrameTask residual is used
    from mink.lie import _lie_ops_c as _lie_native
except ImportError:  # pragma: no cover - depends on the mink build
    _lie_native = None


class _KeyBodyTask(mink.FrameTask):
    """mink's FrameTask on one body, with the residual computed into preallocated buffers.

    Same error and Jacobian as FrameTask (mink's own compiled SE(3) ops), minus the per-call
    frame lookups and allocations; this is most of the IK time, so it sets the frame rate.
    """

    def __init__(self, model: mujoco.MjModel, body: str, position_cost: float,
                 orientation_cost: float | np.ndarray, target: np.ndarray):  # fmt: skip
        """target: a (7,) wxyz_xyz array the task reads its target pose from, shared by the
        tasks of a body in both stages and rewritten in place each frame."""
        super().__init__(body, "body", position_cost, orientation_cost)
        self._model = model
        self._id = model.body(body).id
        self._jac_world = np.zeros((6, model.nv))
        self._weighted_jac = np.zeros((6, model.nv))
        # costs are fixed after construction: fold them into the per-call products
        self._neg_cost_col = -self.cost[:, None]
        self._neg_gain_cost = -self.gain * self.cost
        self.transform_target_to_world = mink.SE3(target)

    def compute_qp_residual(self, configuration: mink.Configuration):
        if _lie_native is None:
            return super().compute_qp_residual(configuration)
        data = configuration.data
        xmat = data.xmat[self._id]
        jw = self._jac_world
        mujoco.mj_jacBody(self._model, data, jw[:3], jw[3:], self._id)
        frame = _lie_native.xmat_xpos_to_wxyz_xyz(xmat, data.xpos[self._id])
        target = self.transform_target_to_world.wxyz_xyz
        jlog = _lie_native.se3_jlog(_lie_native.se3_inverse_multiply(target, frame))
        # FrameTask's -cost * jlog @ [R^T Jp; R^T Jr]: the rotation is folded into the 6x6
        # first (both 3-column blocks at once), so only one product has nv columns
        mix = np.matmul(jlog.reshape(6, 2, 3), xmat.reshape(3, 3).T).reshape(6, 6)
        mix *= self._neg_cost_col
        wj = self._weighted_jac
        np.matmul(mix, jw, out=wj)
        return wj, self._neg_gain_cost * _lie_native.se3_rminus(target, frame), 0.0


class _Configuration(mink.Configuration):
    """mink Configuration without the per-solve limit check.

    solve_ik calls check_limits on every solve and, with safety_break off, only logs;
    ConfigurationLimit keeps every iterate inside the ranges already, so the check is skipped.
    """

    def check_limits(self, tol: float = 1e-6, safety_break: bool = True) -> None:
        return None


class _ConfigurationLimit(mink.ConfigurationLimit):
    """mink ConfigurationLimit with its constant G built once (the G1 has only hinges here).

    Same bounds as the parent: gain * (q_max - q) and gain * (q - q_min) per limited dof.
    """

    def __init__(self, model: mujoco.MjModel, gain: float = 0.95):
        super().__init__(model, gain=gain)
        if len(self._ball_qposadr):  # pragma: no cover - the G1 has no ball joints
            raise ValueError("ball joints need mink's own ConfigurationLimit")
        self._g = np.vstack([self.projection_matrix, -self.projection_matrix])
        self._to_upper = np.empty(model.nv)
        self._from_lower = np.empty(model.nv)

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        q = configuration.data.qpos
        mujoco.mj_differentiatePos(self.model, self._to_upper, 1.0, q, self.upper)
        mujoco.mj_differentiatePos(self.model, self._from_lower, 1.0, self.lower, q)
        h = np.concatenate([self._to_upper[self.indices], self._from_lower[self.indices]])
        h *= self.gain
        return mink.Constraint(G=self._g, h=h)


class _VelocityLimit(mink.VelocityLimit):
    """mink VelocityLimit whose constant (G, h) is built once per time step, not per solve."""

    _cached: tuple[float, mink.Constraint] | None = None

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        if self._cached is None or self._cached[0] != dt:
            self._cached = (dt, super().compute_qp_inequalities(configuration, dt))
        return self._cached[1]


class _CollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's collision avoidance with its bound on the displacement solve_ik solves for.

    mink 1.3 divides the allowed approach (distance - minimum) by dt as if the QP variable
    were a velocity, but solve_ik's variable is the displacement dq; at 60 fps that lets a
    hand close 60 times the remaining gap in one step. Evaluating with dt=1 restores the
    intended bound: dq may close at most `gain` of the gap per iteration.
    """

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float):
        return super().compute_qp_inequalities(configuration, 1.0)


@dataclass
class _Stage:
    tasks: list[_KeyBodyTask]
    keys: np.ndarray  # indices into the key bodies
    pos_ids: np.ndarray  # body ids / key indices with a position cost
    pos_keys: np.ndarray
    ori_ids: np.ndarray
    ori_keys: np.ndarray


class TwoStageSolver:
    """Per-frame two-stage IK over a clip, warm-started from the previous frame."""

    def __init__(self, robot: IKRobot, config: RetargetConfig, twist_known: dict[str, bool]):
        self.robot = robot
        self.config = config
        model = robot.model
        self.cfg = _Configuration(model)
        # one row per key body, wxyz_xyz; every task's target is a view of its row
        self.targets = np.tile([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], (len(robot.keys), 1))
        self.stages: list[_Stage] = []
        for stage in (1, 2):
            tasks, keys, pos_k, ori_k = [], [], [], []
            for k, key in enumerate(robot.keys):
                pc, oc = key.stage1 if stage == 1 else key.stage2
                if pc == 0 and oc == 0:
                    continue
                ocost = np.full(3, oc)
                if key.twist_axis is not None and not twist_known.get(key.side, True):
                    ocost[key.twist_axis] = 0.0  # unknown twist: leave it to the warm start
                tasks.append(_KeyBodyTask(model, key.body, pc, ocost, self.targets[k]))
                keys.append(k)
                if pc > 0:
                    pos_k.append(k)
                if oc > 0:
                    ori_k.append(k)
            ids = robot.key_ids
            self.stages.append(_Stage(tasks, np.array(keys), ids[pos_k], np.array(pos_k, int),
                                      ids[ori_k], np.array(ori_k, int)))  # fmt: skip
        self.limits: list[mink.Limit] = [
            _ConfigurationLimit(model),
            _VelocityLimit(model, {n: config.velocity_limit for n in robot.dof_names}),
        ]
        self.collision_limit = None
        if config.avoid_self_collision:
            arm_l, arm_r = robot.arm_geoms
            self.collision_limit = _CollisionLimit(
                model,
                geom_pairs=[(arm_l + arm_r, robot.body_geoms), (arm_l, arm_r)],
                minimum_distance_from_collisions=0.005,
                collision_detection_distance=0.08,
            )
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in robot.dof_names])
        self.lower = model.jnt_range[[model.joint(n).id for n in robot.dof_names], 0]
        self.upper = model.jnt_range[[model.joint(n).id for n in robot.dof_names], 1]
        self.iterations = 0
        self.collision_frames = 0

    def _stage_error(self, st: _Stage, pos: np.ndarray, rot: np.ndarray) -> float:
        """Unweighted error of a stage: metres of position plus radians of orientation."""
        data = self.cfg.data
        dp = data.xpos[st.pos_ids] - pos[st.pos_keys]
        r = data.xmat[st.ori_ids].reshape(-1, 3, 3)
        cos = 0.5 * (np.einsum("kij,kij->k", r, rot[st.ori_keys]) - 1.0)
        ang = np.arccos(np.clip(cos, -1.0, 1.0))
        return math.sqrt(float(np.sum(dp * dp) + np.sum(ang * ang)))

    def _run_stage(self, st: _Stage, pos, rot, dt: float, iters: int, limits) -> None:
        prev = self._stage_error(st, pos, rot) if iters > 1 else 0.0
        for i in range(iters):
            v = mink.solve_ik(self.cfg, st.tasks, dt, "daqp", damping=self.config.damping,
                              limits=limits)  # fmt: skip
            self.cfg.integrate_inplace(v, dt)
            self.iterations += 1
            if i + 1 == iters:
                break
            err = self._stage_error(st, pos, rot)
            if prev - err < self.config.tol:
                break
            prev = err

    def _in_collision(self) -> bool:
        mujoco.mj_collision(self.robot.model, self.cfg.data)
        return self.cfg.data.ncon > 0

    def solve(self, pos: np.ndarray, rot: np.ndarray, fps: float) -> np.ndarray:
        """Joint solution (T, nq) for target positions (T,K,3) and rotations (T,K,3,3)."""
        robot, cfg, config = self.robot, self.cfg, self.config
        t = len(pos)
        quat = matrix_to_quat(rot)
        poses = np.concatenate([quat, pos], axis=-1)  # (T,K,7) wxyz_xyz
        q = cfg.q.copy()
        home = home_pose()
        for i, a in enumerate(robot.qpos_adr):
            if a >= 0:
                q[a] = home[i]
        if not robot.upper_body:
            q[:3] = pos[0, 0]
            q[3:7] = quat[0, 0]
        cfg.update(q)
        self._home_q = q.copy()
        out = np.empty((t, robot.model.nq))
        dt = 1.0 / fps
        max_step = config.velocity_limit * dt
        a = self.qadr
        for f in range(t):
            self.targets[:] = poses[f]
            first = f == 0
            prev_q = cfg.data.qpos.copy()
            if f >= 2:  # warm start: the previous frame carried on at its velocity
                guess = 2.0 * out[f - 1, a] - out[f - 2, a]
                cfg.data.qpos[a] = np.clip(guess, self.lower, self.upper)
                cfg.update()
            step_dt = 1.0 if first else dt  # the first frame may move freely
            iters = config.first_frame_iters if first else config.max_iters
            for st in self.stages:
                self._run_stage(st, pos[f], rot[f], step_dt, iters, self.limits)
            if not first:
                self._clamp_velocity(prev_q, max_step)
            if self.collision_limit is not None and self._in_collision():
                self.collision_frames += 1
                self._resolve_collision(prev_q, pos[f], rot[f], step_dt, iters, max_step, first)
            out[f] = cfg.data.qpos
        return out

    def _clamp_velocity(self, prev_q: np.ndarray, max_step: float) -> None:
        q = self.cfg.data.qpos
        a = self.qadr
        step = q[a] - prev_q[a]
        if np.any(np.abs(step) > max_step):
            q[a] = prev_q[a] + np.clip(step, -max_step, max_step)
            self.cfg.update()

    def _resolve_collision(self, prev_q, pos, rot, dt, iters, max_step, first) -> None:
        """Solve the frame again from the previous pose with collision avoidance.

        The previous pose is collision-free (by this same rule), and the frame's motion budget
        is split over the sub-steps so no clamp afterwards can push a link back into another.
        If the result still touches, the frame keeps the previous pose.
        """
        start = prev_q if not first else self._home_q
        self.cfg.update(start)
        steps = 2 * iters
        sub_dt = dt / steps  # VelocityLimit then bounds the whole frame's motion
        limits = self.limits + [self.collision_limit]
        st = self.stages[1]
        for _ in range(steps):
            v = mink.solve_ik(self.cfg, st.tasks, sub_dt, "daqp", damping=self.config.damping,
                              limits=limits)  # fmt: skip
            self.cfg.integrate_inplace(v, sub_dt)
            self.iterations += 1
        if self._in_collision():
            self.cfg.update(start)


def warm_up_ik(upper_body: bool = False) -> None:
    """Build and cache the models and warm the QP solver (the one-time cost a benchmark
    leaves out)."""
    robot = ik_robot(upper_body)
    ik_robot(False)  # the metrics always use the full-body model
    solver = TwoStageSolver(robot, RetargetConfig(upper_body=upper_body), {})
    mink.solve_ik(solver.cfg, solver.stages[0].tasks, 0.02, "daqp", limits=solver.limits)
