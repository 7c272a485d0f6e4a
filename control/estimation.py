"""The base state a real G1 can know: IMU plus leg kinematics, through a linear Kalman filter.

The robot reports joint encoders and an IMU in the pelvis (orientation, gyro, accelerometer),
never its base position or linear velocity. `BaseEstimator` gives those from what it reports:

- orientation and angular velocity are the IMU's,
- the pelvis position and velocity p, v are a linear Kalman filter's state. It predicts with the
  accelerometer's specific force turned into world acceleration (R a_imu + g) and corrects with
  the leg kinematics of the stance feet: a foot in stance stays where it touched down, so
  p = f - R r(q) and v = -(J(q) dq + w x R r) for that foot's latched world point f and its
  position r relative to the pelvis (MuJoCo's forward kinematics on the measured joints).
- A foot is in stance while its estimated sole is within `STANCE_HEIGHT` of the floor; a foot
  that lands is latched where it landed. (A chi-square gate that let go of a foot whose
  kinematics disagreed with the filter made the tracker fall on 6 of 51 clips instead of 1.)

`EstimatedRobot` is what the controllers read instead of the simulator: a MuJoCo model and a
`data` whose qpos / qvel / body poses are the measured joints and the estimated base, with the
same accessors as control.sim.G1Sim (joint_pos, root_pos, feet_loaded, ...). The in-process
sim path and the DDS bridge both feed it a `RobotMeasurement`, so every benchmark measures the
controller a real G1 can run.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from control.joints import NUM_JOINTS
from control.motion.rotations import quat_normalize, quat_to_matrix
from control.robot import CONTROL_DT, RobotIndex, RobotStateAccess

GRAVITY = np.array([0.0, 0.0, -9.81])
# What a controller reads: the estimate (what a real G1 can know) or the simulator's truth.
STATES = ("estimated", "privileged")
STANCE_HEIGHT = 0.03  # m: a sole this close to the floor carries weight
_SOLE_RADIUS = 0.005


@dataclass(frozen=True)
class RobotMeasurement:
    """What the robot reports at one instant (LowState, or the simulator's sensors)."""

    quat: np.ndarray  # (4,) wxyz pelvis orientation from the IMU
    gyro: np.ndarray  # (3,) rad/s, pelvis frame
    accel: np.ndarray  # (3,) m/s^2 specific force, pelvis frame (+9.81 z standing still)
    joint_pos: np.ndarray  # (29,) G1_JOINTS order
    joint_vel: np.ndarray  # (29,)


@dataclass(frozen=True)
class EstimatorConfig:
    accel_noise: float = 2.0  # m/s^2: the prediction's process noise
    position_noise: float = 0.003  # m: leg-kinematics position measurement
    velocity_noise: float = 0.05  # m/s: leg-kinematics velocity measurement


def _rows(a) -> np.ndarray:
    return np.atleast_2d(np.asarray(a, float))


class BaseEstimator:
    """Pelvis position and velocity from IMU and stance-leg kinematics (module docstring), for
    `count` robots at once: one on a robot, every environment in training, so the policy learns
    on the estimate it will read."""

    def __init__(self, model: mujoco.MjModel, config: EstimatorConfig = EstimatorConfig(),
                 count: int = 1):  # fmt: skip
        self.model = model
        self.config = config
        self.count = count
        self.index = RobotIndex.of(model)
        self._kin = mujoco.MjData(model)  # pelvis at the origin, for the feet relative to it
        soles = [self._sole_geoms(foot) for foot in self.index.feet]
        self._sole_list = np.concatenate(soles)
        self._sole_foot = np.repeat([0, 1], [len(g) for g in soles])
        self.x = np.zeros((count, 6))  # p, v (world)
        self.P = np.tile(np.eye(6), (count, 1, 1))
        self.latched = np.zeros((count, 2, 3))  # each stance foot's world point
        self.in_stance = np.zeros((count, 2), bool)  # reset() stands the robots

    def _sole_geoms(self, body: int) -> np.ndarray:
        m = self.model
        return np.array([g for g in range(m.ngeom) if m.geom_bodyid[g] == body
                         and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE])  # fmt: skip

    def _relative(self, meas: RobotMeasurement, rows: np.ndarray):
        """For robots `rows`, per foot (n, 2, ...): its point relative to the pelvis (world
        axes), that point's velocity from the joints and the base rotation, and its lowest
        sole's height above the pelvis."""
        d, idx, m = self._kin, self.index, self.model
        quat, gyro = quat_normalize(_rows(meas.quat)), _rows(meas.gyro)
        q, dq = _rows(meas.joint_pos), _rows(meas.joint_vel)
        n = len(rows)
        pos, jac = np.zeros((n, 2, 3)), np.zeros((n, 2, 3, m.nv))
        qvel, soles_z = np.zeros((n, m.nv)), np.zeros((n, len(self._sole_list)))
        qvel[:, 3:6] = gyro[rows]
        qvel[:, idx.dof_adr] = dq[rows]
        d.qpos[:3] = 0.0
        for i, r in enumerate(rows):  # MuJoCo's kinematics per robot; the algebra batched after
            d.qpos[3:7] = quat[r]
            d.qpos[idx.qpos_adr] = q[r]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            for k, foot in enumerate(idx.feet):
                mujoco.mj_jac(m, d, jac[i, k], None, d.xpos[foot], foot)
            pos[i] = d.xpos[list(idx.feet)]
            soles_z[i] = d.geom_xpos[self._sole_list, 2]
        vel = np.einsum("bkij,bj->bki", jac, qvel)
        low = np.stack([soles_z[:, self._sole_foot == k].min(axis=1) for k in (0, 1)], axis=1)
        return pos, vel, low - _SOLE_RADIUS

    def reset(self, meas: RobotMeasurement, xy=(0.0, 0.0), rows=None) -> None:
        """Start robots `rows` (default all) standing: the lowest sole on the floor, the pelvis
        above `xy` ((2,) or (n, 2)). `meas` holds every robot's report."""
        rows = np.arange(self.count) if rows is None else np.asarray(rows, int)
        if len(rows) == 0:
            return
        pos, _, low = self._relative(meas, rows)
        p = np.zeros((len(rows), 3))
        p[:, :2] = np.broadcast_to(np.asarray(xy, float), (len(rows), 2))
        p[:, 2] = -low.min(axis=1)
        self.x[rows] = np.concatenate([p, np.zeros((len(rows), 3))], axis=1)
        self.P[rows] = np.diag([1e-4] * 3 + [1e-2] * 3)
        self.latched[rows] = p[:, None, :] + pos
        self.in_stance[rows] = True

    def update(self, meas: RobotMeasurement, dt: float) -> None:
        """One filter step for every robot: predict over `dt` with the IMU, correct with the
        stance feet."""
        c = self.config
        R = quat_to_matrix(quat_normalize(_rows(meas.quat)))
        a = np.einsum("bij,bj->bi", R, _rows(meas.accel)) + GRAVITY
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        self.x = self.x @ F.T + np.concatenate([0.5 * dt * dt * a, dt * a], axis=1)
        G = np.vstack([0.5 * dt * dt * np.eye(3), dt * np.eye(3)])
        self.P = F @ self.P @ F.T + (c.accel_noise**2) * (G @ G.T)
        pos, vel, low = self._relative(meas, np.arange(self.count))
        sole_z = self.x[:, 2:3] + low  # (B, 2)
        on_floor = sole_z < STANCE_HEIGHT
        landed = on_floor & ~self.in_stance  # touched down: latch where it landed
        points = self.x[:, None, :3] + pos
        points[..., 2] -= sole_z
        self.latched[landed] = points[landed]
        self.in_stance = on_floor
        for k in (0, 1):
            rows = np.flatnonzero(on_floor[:, k])
            if len(rows):
                z = np.concatenate([self.latched[rows, k] - pos[rows, k], -vel[rows, k]], axis=1)
                self._correct(rows, z)

    def _correct(self, rows: np.ndarray, z: np.ndarray) -> None:
        """Kalman update of robots `rows` with one stance foot's kinematics z = (p, v)."""
        c = self.config
        Rm = np.diag([c.position_noise**2] * 3 + [c.velocity_noise**2] * 3)
        P = self.P[rows]
        K = P @ np.linalg.inv(P + Rm)
        self.x[rows] = self.x[rows] + np.einsum("bij,bj->bi", K, z - self.x[rows])
        self.P[rows] = (np.eye(6) - K) @ P

    @property
    def position(self) -> np.ndarray:
        """(count, 3) world pelvis positions."""
        return self.x[:, :3].copy()

    @property
    def velocity(self) -> np.ndarray:
        """(count, 3) world pelvis velocities."""
        return self.x[:, 3:].copy()

    @property
    def stance(self) -> tuple[bool, bool]:
        """The first robot's feet in stance."""
        return (bool(self.in_stance[0, 0]), bool(self.in_stance[0, 1]))


class EstimatedRobot(RobotStateAccess):
    """The robot as its controller knows it: measured joints, IMU and estimated base.

    Has the read side of control.sim.G1Sim (model, data, index, config, the
    control.robot.RobotStateAccess accessors, feet_loaded) so every controller runs on it
    unchanged.
    """

    def __init__(self, model: mujoco.MjModel, config, source=None,
                 estimator: EstimatorConfig = EstimatorConfig()):  # fmt: skip
        """`source.measurement()` gives the robot's report (`sync`); `config` is the
        control.sim.SimConfig whose gain set the controllers read."""
        self.model = model
        self.config = config
        self.source = source
        self.data = mujoco.MjData(model)
        self.index = RobotIndex.of(model)
        self.estimator = BaseEstimator(model, estimator)
        self.last_measurement: RobotMeasurement | None = None

    def restart(self, xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start estimating anew from the source's report, the pelvis above (x, y)."""
        self.start(self.source.measurement(), xy)

    def sync(self, dt: float) -> None:
        """One estimator step on the source's latest report, `dt` after the previous one."""
        self.update(self.source.measurement(), dt)

    def start(self, meas: RobotMeasurement, xy: tuple[float, float] = (0.0, 0.0)) -> None:
        """Start estimating from `meas`, standing, the pelvis above (x, y)."""
        self.estimator.reset(meas, xy)
        self._publish(meas)

    def update(self, meas: RobotMeasurement, dt: float) -> None:
        if self.last_measurement is None:
            self.start(meas)
            return
        self.estimator.update(meas, dt)
        self._publish(meas)

    def _publish(self, meas: RobotMeasurement) -> None:
        """Write the estimate into `data` and run the kinematics the controllers read."""
        self.last_measurement = meas
        d, idx, est = self.data, self.index, self.estimator
        d.qpos[:3] = est.x[0, :3]
        d.qpos[3:7] = quat_normalize(meas.quat)
        d.qpos[idx.qpos_adr] = meas.joint_pos
        d.qvel[:3] = est.x[0, 3:]
        d.qvel[3:6] = meas.gyro
        d.qvel[idx.dof_adr] = meas.joint_vel
        mujoco.mj_kinematics(self.model, d)

    def feet_loaded(self) -> tuple[bool, bool]:
        return self.estimator.stance

    @property
    def control_dt(self) -> float:
        return getattr(self.source, "control_dt", CONTROL_DT)


def check_measurement(meas: RobotMeasurement) -> bool:
    """True when every reported value is finite and the shapes are the G1's."""
    parts = (meas.quat, meas.gyro, meas.accel, meas.joint_pos, meas.joint_vel)
    shapes = ((4,), (3,), (3,), (NUM_JOINTS,), (NUM_JOINTS,))
    return all(np.shape(p) == s and np.all(np.isfinite(p)) for p, s in zip(parts, shapes))
