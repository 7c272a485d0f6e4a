"""Headless G1 simulation: 50 Hz control steps of 5 ms physics substeps (`SimConfig.physics_dt`),
falls and instability.

`G1Sim.step(ctrl)` takes the 29 actuator targets (rad, G1_JOINTS order) that the position
servos of control.robot track; controllers (control.baseline, control.tracker.policy) compute them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from control.estimation import GRAVITY, RobotMeasurement
from control.command import MotorTargets
from control.joints import NUM_JOINTS, gains, home_pose
from control.motion.rotations import quat_rotate
from control.robot import (
    CONTROL_DT,
    PHYSICS_DT,
    RobotConfig,
    RobotIndex,
    RobotStateAccess,
    load_model,
    robot_contacts,
)

FALL_HEIGHT = 0.55  # m, pelvis below this is a fall
FALL_TILT_DEG = 45.0  # torso tilt from vertical beyond this is a fall
_SOLE_RADIUS = 0.005  # the menagerie's foot spheres
_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])
_BAD_STATE_WARNINGS = np.array([
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
], dtype=int)  # fmt: skip


class SimulationUnstable(RuntimeError):
    """The physics produced non-finite or exploding values; the sim stopped stepping."""


@dataclass(frozen=True)
class SimConfig:
    robot: RobotConfig = field(default_factory=RobotConfig)
    fall_height: float = FALL_HEIGHT
    fall_tilt_deg: float = FALL_TILT_DEG
    # The physics step of a model the sim loads itself (the control period stays 20 ms): the
    # robot sim's 2 ms, for an in-process twin of it.
    physics_dt: float = PHYSICS_DT


@dataclass(frozen=True)
class StepResult:
    time: float
    fell: bool
    unstable: bool


class G1Sim(RobotStateAccess):
    """One simulated G1 on a floor."""

    def __init__(self, config: SimConfig = SimConfig(), model: mujoco.MjModel | None = None):
        self.config = config
        if model is None:
            model = load_model(config.robot)
            model.opt.timestep = config.physics_dt
        self.model = model
        self.data = mujoco.MjData(self.model)
        self.index = RobotIndex.of(self.model)
        dt = self.model.opt.timestep
        self.decimation = round(CONTROL_DT / dt)
        if self.decimation < 1 or abs(self.decimation * dt - CONTROL_DT) > 1e-9:
            raise ValueError(f"a physics step of {dt} s does not divide "
                             f"the {CONTROL_DT} s control period")  # fmt: skip
        self.control_dt = dt * self.decimation
        self._unstable = False
        self._fell = False
        self.latency_substeps = 0  # physics substeps before new targets take effect
        g = gains(self.config.robot.gain_set)
        self._kp, self._kd = g.kp, g.kd
        self.reset()

    # ------------------------------------------------------------------ reset and stepping
    def reset(
        self,
        joint_pos: np.ndarray | None = None,
        root_xy: tuple[float, float] = (0.0, 0.0),
        root_quat: np.ndarray | None = None,
    ) -> None:
        """Put the robot at rest in `joint_pos` (default: home) with its soles on the floor."""
        mujoco.mj_resetData(self.model, self.data)
        q = home_pose() if joint_pos is None else np.asarray(joint_pos, dtype=np.float64)
        self.data.qpos[:3] = [root_xy[0], root_xy[1], 1.0]
        self.data.qpos[3:7] = [1.0, 0.0, 0.0, 0.0] if root_quat is None else root_quat
        self.data.qpos[self.index.qpos_adr] = q
        self.data.qpos[2] += self.floor_clearance_offset()
        self.data.ctrl[self.index.actuator_ids] = q
        mujoco.mj_forward(self.model, self.data)
        self._base_acc = np.zeros(3)  # placed at rest
        self._unstable = False
        self._fell = False

    def floor_clearance_offset(self) -> float:
        """Height change that puts the lowest sole sphere on z = 0 for the current qpos."""
        mujoco.mj_kinematics(self.model, self.data)
        feet = set(self.index.feet)
        lowest = min(
            self.data.geom_xpos[g][2]
            for g in range(self.model.ngeom)
            if self.model.geom_bodyid[g] in feet
            and self.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        )
        return -(lowest - _SOLE_RADIUS)

    def step(self, ctrl: np.ndarray) -> StepResult:
        """Apply actuator targets for one control period (decimation physics substeps)."""
        if self._unstable:
            raise SimulationUnstable("the simulation became unstable; reset() it before stepping")
        ctrl = np.asarray(ctrl, dtype=np.float64)
        if ctrl.shape != (NUM_JOINTS,) or not np.all(np.isfinite(ctrl)):
            raise ValueError(f"ctrl must be 29 finite values, got shape {ctrl.shape}")
        warnings_before = self._bad_state_warnings()
        for k in range(self.decimation):
            if k == self.latency_substeps:  # actuation delay: the new targets arrive late
                self.data.ctrl[self.index.actuator_ids] = ctrl
            before = self.data.qvel[:3].copy()
            mujoco.mj_step(self.model, self.data)
        # The acceleration that moved the base over the last substep, what an accelerometer
        # feels (qacc is the implicit integrator's explicit estimate, not that).
        self._base_acc = (self.data.qvel[:3] - before) / self.model.opt.timestep
        # MuJoCo resets the state itself on NaN/huge values and counts a warning: watch both.
        qvel_max = np.abs(self.data.qvel).max()  # NaN propagates, so this also catches NaN
        if self._bad_state_warnings() > warnings_before or not qvel_max <= 1e3 or not (
            np.isfinite(self.data.qpos).all()
        ):
            self._unstable = True
        elif not self._fell:
            self._fell = self._check_fall()
        return StepResult(time=self.data.time, fell=self._fell, unstable=self._unstable)

    def ready(self) -> bool:
        """Nothing to prepare before a step (a robot on DDS ramps to its first pose here)."""
        return False

    def step_motors(self, targets: MotorTargets) -> StepResult:
        """One control period of the motor law under the robot's gains (control.command)."""
        return self.step(targets.servo_targets(self._kp, self._kd))

    def _bad_state_warnings(self) -> int:
        return int(self.data.warning.number[_BAD_STATE_WARNINGS].sum())

    def _check_fall(self) -> bool:
        if self.data.xpos[self.index.pelvis][2] < self.config.fall_height:
            return True
        return self.torso_tilt_deg() > self.config.fall_tilt_deg

    # ------------------------------------------------------------------ state
    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def fell(self) -> bool:
        return self._fell

    @property
    def unstable(self) -> bool:
        return self._unstable

    def projected_gravity(self) -> np.ndarray:
        """Gravity direction in the pelvis frame (0, 0, -1 when upright)."""
        q = self.root_quat
        conj = q * np.array([1.0, -1.0, -1.0, -1.0])
        return quat_rotate(conj, np.array([0.0, 0.0, -1.0]))

    def torso_tilt_deg(self) -> float:
        z_axis = self.data.xmat[self.index.torso].reshape(3, 3)[:, 2]
        return float(np.degrees(np.arccos(np.clip(z_axis[2], -1.0, 1.0))))

    def body_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """World positions (nbody,3) and wxyz orientations (nbody,4) of every body."""
        return self.data.xpos.copy(), self.data.xquat.copy()

    def measurement(self) -> RobotMeasurement:
        """What the real robot would report now: IMU in the pelvis and joint encoders."""
        quat = self.root_quat
        specific_force = self._base_acc - GRAVITY  # world frame; +9.81 z standing still
        accel = np.empty(3)
        mujoco.mju_rotVecQuat(accel, specific_force, quat * _CONJUGATE)  # into the pelvis frame
        return RobotMeasurement(quat, self.root_ang_vel_local, accel, self.joint_pos,
                                self.joint_vel)  # fmt: skip

    def feet_loaded(self) -> tuple[bool, bool]:
        """Which feet touch something (the floor) now: the simulator's contacts."""
        d = self.data
        if d.ncon == 0:
            return (False, False)
        bodies = set(self.model.geom_bodyid[d.contact.geom[: d.ncon]].ravel().tolist())
        return (self.index.feet[0] in bodies, self.index.feet[1] in bodies)

    def contacts(self) -> list[tuple[str, str, float]]:
        """Active robot-robot contacts (self-collisions)."""
        return robot_contacts(self.model, self.data)

    def apply_push(self, force_xyz: np.ndarray, body: int | None = None) -> None:
        """Set an external force (N, world frame) on a body (default pelvis) until cleared."""
        b = self.index.pelvis if body is None else body
        self.data.xfrc_applied[:] = 0.0
        self.data.xfrc_applied[b, :3] = force_xyz

    def clear_push(self) -> None:
        self.data.xfrc_applied[:] = 0.0
