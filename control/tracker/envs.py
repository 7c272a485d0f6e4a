"""Batched MuJoCo tracking environments for training the MotionTracker on a CPU.

All envs step together: the inverse-dynamics baseline runs per env (nominal model, as a real
controller would), then one threaded `mujoco.rollout` call advances every env by one control
period (4 substeps, per-env action latency and pushes inside the control array). Rewards and
observations are vectorised numpy. Each env carries its own randomised MjModel copy.

With `state="estimated"` the policy and the baseline read what a real G1 can know: the pelvis
position and velocity and the stance feet from control.estimation.BaseEstimator (one filter per
env, fed the IMU and joint encoders of the env's last substep), the truth only for the critic,
the reward and the fall test.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from control.baseline import BaselineConfig, WholeBodyID
from control.estimation import GRAVITY, STATES, BaseEstimator, RobotMeasurement
from control.joints import ARM_JOINTS, LEG_JOINTS, NUM_JOINTS, WAIST_JOINTS, GainSet, gains
from control.motion.rotations import quat_conj, quat_mul, quat_rotate, quat_to_rotvec
from control.reference import FUTURE_OFFSETS, joint_derivatives
from control.robot import (
    CONTROL_DECIMATION,
    FOOT_BODIES,
    FOOT_FRICTION,
    RobotConfig,
    RobotIndex,
    build_spec,
)
from control.tracker.clips import Clip
from control.tracker.policy import ObsInputs, action_scale, observe

KEY_BODIES = ("pelvis", "torso_link", "left_elbow_link", "right_elbow_link",
              "left_wrist_yaw_link", "right_wrist_yaw_link",
              "left_ankle_roll_link", "right_ankle_roll_link")  # fmt: skip
_PELVIS_K, _TORSO_K = 0, 1
_HANDS_ARMS_K = [2, 3, 4, 5]


@dataclass
class Randomization:
    """Domain randomization ranges (multiplicative unless noted); all off with `none()`."""

    friction: tuple[float, float] = (0.6, 1.3)
    mass: tuple[float, float] = (0.9, 1.1)
    torso_com_m: float = 0.02  # +- metres
    kp: tuple[float, float] = (0.9, 1.1)
    kd: tuple[float, float] = (0.9, 1.1)
    latency_substeps: tuple[int, int] = (0, 2)  # 0-10 ms at 5 ms substeps
    push_prob: float = 0.5  # per episode
    push_force_n: tuple[float, float] = (10.0, 60.0)
    push_duration_s: float = 0.2
    obs_noise: float = 1.0  # scale of the observation noise vector

    @classmethod
    def none(cls) -> Randomization:
        return cls(friction=(1.0, 1.0), mass=(1.0, 1.0), torso_com_m=0.0, kp=(1.0, 1.0),
                   kd=(1.0, 1.0), latency_substeps=(0, 0), push_prob=0.0, obs_noise=0.0)  # fmt: skip


def sole_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of the sole contact spheres of both feet."""
    feet = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f) for f in FOOT_BODIES}
    return np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in feet
                     and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE])  # fmt: skip


def randomize_model(model: mujoco.MjModel, nominal: mujoco.MjModel, rng: np.random.Generator,
                    rand: Randomization) -> None:  # fmt: skip
    """Resample `model`'s physical parameters around `nominal`'s (same structure)."""
    torso = mujoco.mj_name2id(nominal, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    model.body_mass[:] = nominal.body_mass * rng.uniform(*rand.mass, size=nominal.nbody)
    model.body_ipos[:] = nominal.body_ipos
    model.body_ipos[torso] += rng.uniform(-rand.torso_com_m, rand.torso_com_m, 3)
    model.geom_friction[:] = nominal.geom_friction
    model.geom_friction[sole_geoms(nominal), 0] = FOOT_FRICTION * rng.uniform(*rand.friction)
    kp = nominal.actuator_gainprm[:, 0] * rng.uniform(*rand.kp, size=nominal.nu)
    kd = -nominal.actuator_biasprm[:, 2] * rng.uniform(*rand.kd, size=nominal.nu)
    model.actuator_gainprm[:, 0] = kp
    model.actuator_biasprm[:, 1] = -kp
    model.actuator_biasprm[:, 2] = -kd


@dataclass
class RewardConfig:
    arm_sigma: float = 0.3  # mean squared joint error (rad^2) scale; sharpened during training
    waist_sigma: float = 0.03
    leg_sigma: float = 0.05
    anchor_pos_sigma: float = 0.01  # m^2
    anchor_rot_sigma: float = 0.1  # rad^2
    body_pos_sigma: float = 0.004  # m^2, elbows and hands
    w_arm: float = 1.0
    w_waist: float = 0.5
    w_leg: float = 0.3
    w_anchor_pos: float = 0.5
    w_anchor_rot: float = 0.5
    w_body_pos: float = 0.5
    w_action_rate: float = 0.01
    # The residual's size, sum of tanh(a)^2: zero output is the baseline, so the policy
    # should only move off it where that pays (without this term, at 8 M samples, its
    # held-out joint RMSE was 0.073 rad against the baseline's 0.051).
    w_action_size: float = 0.05
    w_joint_limit: float = 2.0
    fall_height_err: float = 0.25  # m: anchor height error that ends an episode
    fall_rot_err: float = 0.8  # rad: anchor orientation error that ends an episode


@dataclass
class ClipBank:
    """All clips' frames concatenated, with what rewards and observations need per frame."""

    names: list[str]
    start: np.ndarray  # (C,) first global frame of each clip
    length: np.ndarray  # (C,)
    joint_pos: np.ndarray  # (F, 29)
    joint_vel: np.ndarray
    joint_acc: np.ndarray
    root_pos: np.ndarray  # (F, 3)
    root_quat: np.ndarray  # (F, 4)
    body_pos: np.ndarray  # (F, K, 3) key bodies, world
    torso_quat: np.ndarray  # (F, 4)

    @classmethod
    def build(cls, clips: list[Clip], model: mujoco.MjModel, control_dt: float) -> ClipBank:
        idx = RobotIndex.of(model)
        d = mujoco.MjData(model)
        bodies = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in KEY_BODIES]
        parts = {k: [] for k in ("q", "qd", "qdd", "rp", "rq", "bp", "tq")}
        starts, lengths, total = [], [], 0
        for clip in clips:
            m = clip.motion.resample(1.0 / control_dt)
            joint_vel, joint_acc = joint_derivatives(m.joint_pos, m.dt)
            n = m.num_frames
            bp = np.zeros((n, len(bodies), 3))
            tq = np.zeros((n, 4))
            for k in range(n):
                d.qpos[:3], d.qpos[3:7] = m.root_pos[k], m.root_quat[k]
                d.qpos[idx.qpos_adr] = m.joint_pos[k]
                mujoco.mj_kinematics(model, d)
                bp[k] = d.xpos[bodies]
                tq[k] = d.xquat[idx.torso]
            for key, arr in zip(parts, (m.joint_pos, joint_vel, joint_acc, m.root_pos,
                                        m.root_quat, bp, tq)):  # fmt: skip
                parts[key].append(arr)
            starts.append(total)
            lengths.append(n)
            total += n
        cat = {k: np.concatenate(v) for k, v in parts.items()}
        return cls([c.name for c in clips], np.array(starts), np.array(lengths), cat["q"],
                   cat["qd"], cat["qdd"], cat["rp"], cat["rq"], cat["bp"], cat["tq"])  # fmt: skip


def training_model(config: RobotConfig = RobotConfig()) -> mujoco.MjModel:
    """The sim model plus the sensors the batched envs read (key body poses, sole touch)."""
    spec = build_spec(config)
    # Geoms that never collide only cost memory here (each env holds a model copy):
    # drop them and the meshes nothing else uses. Bodies keep their explicit inertials.
    for geom in list(spec.geoms):
        if geom.contype == 0 and geom.conaffinity == 0:
            spec.delete(geom)
    used = {g.meshname for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_MESH}
    for mesh in list(spec.meshes):
        if mesh.name not in used:
            spec.delete(mesh)
    for b in KEY_BODIES:
        s = spec.add_sensor()
        s.name = f"pos_{b}"
        s.type = mujoco.mjtSensor.mjSENS_FRAMEPOS
        s.objtype = mujoco.mjtObj.mjOBJ_XBODY  # the body's frame (BODY is its inertial frame)
        s.objname = b
    s = spec.add_sensor()
    s.name = "quat_torso"
    s.type = mujoco.mjtSensor.mjSENS_FRAMEQUAT
    s.objtype = mujoco.mjtObj.mjOBJ_XBODY
    s.objname = "torso_link"
    for foot in FOOT_BODIES:
        site = spec.body(foot).add_site()
        site.name = f"sole_{foot}"
        site.type = mujoco.mjtGeom.mjGEOM_BOX
        site.size = np.array([0.1, 0.045, 0.012])
        site.pos = np.array([0.035, 0.0, -0.03])
        s = spec.add_sensor()
        s.name = f"touch_{foot}"
        s.type = mujoco.mjtSensor.mjSENS_TOUCH
        s.objtype = mujoco.mjtObj.mjOBJ_SITE
        s.objname = f"sole_{foot}"
    return spec.compile()


@dataclass
class EnvState:
    clip: np.ndarray  # (B,) clip index
    frame: np.ndarray  # (B,) global frame index of the current reference
    steps: np.ndarray  # (B,) steps since reset
    max_steps: np.ndarray  # (B,)
    root_offset: np.ndarray  # (B, 3)
    last_action: np.ndarray  # (B, 29)
    last_ctrl: np.ndarray  # (B, 29)
    latency: np.ndarray  # (B,) substeps
    push_start: np.ndarray  # (B,) step index, -1 for none
    push_force: np.ndarray  # (B, 3)
    episode_return: np.ndarray = field(default_factory=lambda: np.zeros(0))


class TrackingEnvs:
    """B robots tracking reference clips; step(actions) -> obs, reward, done, timeout, info."""

    def __init__(self, clips: list[Clip], num_envs: int = 256, seed: int = 0, nthread: int = 2,
                 randomization: Randomization | None = None, reward: RewardConfig | None = None,
                 episode_s: float = 10.0, gain_set: GainSet = GainSet.ANY2TRACK,
                 model_pool: int = 32, alpha: np.ndarray | None = None,
                 state: str = "privileged"):  # fmt: skip
        if state not in STATES:
            raise ValueError(f"state must be one of {STATES}, not {state!r}")
        self.rng = np.random.default_rng(seed)
        self.B = num_envs
        self.rand = randomization if randomization is not None else Randomization()
        self.reward_cfg = reward or RewardConfig()
        self.nominal = training_model(RobotConfig(gain_set=gain_set))
        self.index = RobotIndex.of(self.nominal)
        self.control_dt = self.nominal.opt.timestep * CONTROL_DECIMATION
        self.bank = ClipBank.build(clips, self.nominal, self.control_dt)
        # Randomised physics lives in a pool of model copies shared by the envs (each copy
        # holds the collision meshes, so one per env would cost gigabytes).
        self.model_pool = [copy.copy(self.nominal) for _ in range(min(num_envs, model_pool))]
        self.models = [self.model_pool[i % len(self.model_pool)] for i in range(num_envs)]
        self.datas = [mujoco.MjData(self.nominal) for _ in range(nthread)]
        self._runner = mj_rollout.Rollout(nthread=nthread)
        self.id = WholeBodyID(self.nominal, BaselineConfig())
        g = gains(gain_set)
        self.kp, self.kd = g.kp, g.kd
        self.alpha = action_scale(gain_set) if alpha is None else np.asarray(alpha, float)
        self.limits = self.index.joint_limits
        self.episode_steps = int(round(episode_s / self.control_dt))
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(self.nominal, self.state_spec)
        self.ctrl_spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
        self.nctrl = mujoco.mj_stateSize(self.nominal, self.ctrl_spec)
        self.state = np.zeros((num_envs, self.nstate))
        self.sensors = np.zeros((num_envs, self.nominal.nsensordata))
        self._state_out = np.zeros((num_envs, CONTROL_DECIMATION, self.nstate))
        self._sens_out = np.zeros((num_envs, CONTROL_DECIMATION, self.nominal.nsensordata))
        self.clip_weights = np.ones(len(self.bank.names))
        self.clip_fail = np.full(len(self.bank.names), 0.5)
        self._nominal_arrays()
        self._pelvis_body = self.index.pelvis
        self.s = EnvState(
            clip=np.zeros(num_envs, int), frame=np.zeros(num_envs, int),
            steps=np.zeros(num_envs, int), max_steps=np.zeros(num_envs, int),
            root_offset=np.zeros((num_envs, 3)), last_action=np.zeros((num_envs, NUM_JOINTS)),
            last_ctrl=np.zeros((num_envs, NUM_JOINTS)), latency=np.zeros(num_envs, int),
            push_start=np.full(num_envs, -1), push_force=np.zeros((num_envs, 3)),
            episode_return=np.zeros(num_envs),
        )  # fmt: skip
        self._obs_noise = self._noise_vector()
        for m in self.model_pool:
            randomize_model(m, self.nominal, self.rng, self.rand)
        # Sensor addresses (the menagerie's IMU sensors come first).
        self._adr_pos = self._sensor_adr(f"pos_{KEY_BODIES[0]}")
        self._adr_quat = self._sensor_adr("quat_torso")
        self._adr_touch = [self._sensor_adr(f"touch_{f}") for f in FOOT_BODIES]
        self._base_acc = np.zeros((num_envs, 3))  # world, over the last substep
        self.estimator = None
        if state == "estimated":
            self.estimator = BaseEstimator(self.nominal, count=num_envs)
        self.reset(np.arange(num_envs))

    # ------------------------------------------------------------------ randomization
    def _nominal_arrays(self) -> None:
        self._sole_geoms = sole_geoms(self.nominal)

    def _randomize(self, i: int) -> None:
        """New physics for env i's pool model (the envs sharing it change too, mid-episode,
        which is one more disturbance to be robust to)."""
        randomize_model(self.models[i], self.nominal, self.rng, self.rand)

    def _noise_vector(self) -> np.ndarray:
        """Per-dimension std of observation noise, in the layout of control.tracker.policy.observe."""
        n = NUM_JOINTS
        parts = [np.full(3, 0.01), np.full(3, 0.02), np.full(3, 0.03), np.full(3, 0.1),
                 np.zeros(n * (2 + len(FUTURE_OFFSETS))), np.full(n, 0.01), np.full(n, 0.05),
                 np.zeros(n)]  # fmt: skip
        return np.concatenate(parts).astype(np.float32) * self.rand.obs_noise

    # ------------------------------------------------------------------ episodes
    def sample_clips(self, n: int) -> np.ndarray:
        """Clips by learning-progress sampling: clips the policy sometimes fails come back more
        often. Weighting by the failure rate alone feeds most episodes to clips that
        fail every time (dance windows at 20+ rad/s) and training stalled at half the
        episodes falling; fail * (1 - fail) favours the clips that are being learned."""
        f = self.clip_fail
        progress = f * (1.0 - f) + 0.02 * f
        w = 0.4 / len(f) + 0.6 * progress / max(progress.sum(), 1e-9)
        return self.rng.choice(len(w), size=n, p=w / w.sum())

    def reset(self, envs: np.ndarray) -> None:
        if len(envs) == 0:
            return
        bank, s, rng = self.bank, self.s, self.rng
        clips = self.sample_clips(len(envs))
        for i, c in zip(envs, clips):
            # Each pool model is shared by B/pool envs: resample it about once per episode.
            if rng.random() < len(self.model_pool) / self.B:
                self._randomize(i)
            length = bank.length[c]
            start = int(rng.integers(0, max(1, length - 50)))
            s.clip[i] = c
            s.frame[i] = bank.start[c] + start
            s.steps[i] = 0
            s.max_steps[i] = min(self.episode_steps, length - 1 - start)
            s.last_action[i] = 0.0
            s.latency[i] = rng.integers(self.rand.latency_substeps[0],
                                        self.rand.latency_substeps[1] + 1)  # fmt: skip
            if rng.random() < self.rand.push_prob:
                s.push_start[i] = rng.integers(0, max(1, s.max_steps[i]))
                ang = rng.uniform(0, 2 * np.pi)
                s.push_force[i] = rng.uniform(*self.rand.push_force_n) * np.array(
                    [np.cos(ang), np.sin(ang), 0.0])
            else:
                s.push_start[i] = -1
            s.episode_return[i] = 0.0
            self._place(i)
        if self.estimator is not None:
            self.estimator.reset(self.measurement(), self.qpos()[envs, :2], rows=envs)

    def _place(self, i: int) -> None:
        """Robot at the reference pose of its frame, soles on the floor, at rest."""
        d, m, f = self.datas[0], self.models[i], self.s.frame[i]
        mujoco.mj_resetData(m, d)
        d.qpos[:3] = self.bank.root_pos[f]
        d.qpos[3:7] = self.bank.root_quat[f]
        d.qpos[self.index.qpos_adr] = self.bank.joint_pos[f]
        mujoco.mj_kinematics(m, d)
        lowest = d.geom_xpos[self._sole_geoms, 2].min() - 0.005
        d.qpos[2] -= lowest
        self.s.root_offset[i] = [0.0, 0.0, -lowest]
        d.qvel[self.index.dof_adr] = self.bank.joint_vel[f]
        ctrl = self.bank.joint_pos[f]
        d.ctrl[self.index.actuator_ids] = ctrl
        self.s.last_ctrl[i] = ctrl
        mujoco.mj_forward(m, d)
        self.sensors[i] = d.sensordata
        mujoco.mj_getState(m, d, self.state[i], self.state_spec)

    # ------------------------------------------------------------------ views of the state
    def qpos(self) -> np.ndarray:
        return self.state[:, 1 : 1 + self.nominal.nq]

    def qvel(self) -> np.ndarray:
        nq = self.nominal.nq
        return self.state[:, 1 + nq : 1 + nq + self.nominal.nv]

    def measurement(self) -> RobotMeasurement:
        """Every env's IMU and encoders at its last substep, as control.sim.G1Sim reports them."""
        qpos, qvel = self.qpos(), self.qvel()
        quat = qpos[:, 3:7]
        specific_force = self._base_acc - GRAVITY
        accel = quat_rotate(quat_conj(quat), specific_force)
        return RobotMeasurement(quat, qvel[:, 3:6], accel, qpos[:, self.index.qpos_adr],
                                qvel[:, self.index.dof_adr])  # fmt: skip

    def known_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """qpos, qvel and the loaded feet (B, 2) as the controller knows them: the truth, or
        with state="estimated" the estimated pelvis position, velocity and stance feet."""
        qpos, qvel = self.qpos(), self.qvel()
        if self.estimator is None:
            return qpos, qvel, self._touch() > 1.0
        qpos, qvel = qpos.copy(), qvel.copy()
        qpos[:, :3] = self.estimator.x[:, :3]
        qvel[:, :3] = self.estimator.x[:, 3:]
        return qpos, qvel, self.estimator.in_stance.copy()

    def _sensor_adr(self, name: str) -> int:
        return int(self.nominal.sensor_adr[self.nominal.sensor(name).id])

    def _body_pos(self) -> np.ndarray:
        k = self._adr_pos
        return self.sensors[:, k : k + 3 * len(KEY_BODIES)].reshape(self.B, len(KEY_BODIES), 3)

    def _torso_quat(self) -> np.ndarray:
        return self.sensors[:, self._adr_quat : self._adr_quat + 4]

    def _touch(self) -> np.ndarray:
        return self.sensors[:, self._adr_touch]

    def _ref(self, offset: int = 0) -> np.ndarray:
        """Global reference frame indices `offset` frames ahead, clamped to each clip."""
        s, bank = self.s, self.bank
        end = bank.start[s.clip] + bank.length[s.clip] - 1
        return np.minimum(s.frame + offset, end)

    def observe(self, noisy: bool = True, privileged: bool = False) -> np.ndarray:
        """The policy's observation of every env: of the state the controller knows (the
        truth when `privileged`, for the critic), with observation noise when `noisy`."""
        bank, s = self.bank, self.s
        f = self._ref(0)
        qpos, qvel = self.qpos(), self.qvel()
        body = self._body_pos()
        torso_pos = body[:, _TORSO_K]
        if not privileged and self.estimator is not None:
            qpos, qvel, _ = self.known_state()
            # The torso sits where the estimated pelvis puts it (joints and IMU are measured);
            # both sensors are of the same instant.
            torso_pos = torso_pos - body[:, _PELVIS_K] + qpos[:, :3]
        inputs = ObsInputs(
            qpos=qpos, qvel=qvel,
            joint_pos=qpos[:, self.index.qpos_adr], joint_vel=qvel[:, self.index.dof_adr],
            torso_pos=torso_pos, torso_quat=self._torso_quat(),
            ref_joint_pos=bank.joint_pos[f], ref_joint_vel=bank.joint_vel[f],
            ref_future=np.stack([bank.joint_pos[self._ref(o)] for o in FUTURE_OFFSETS], 1),
            ref_torso_pos=bank.body_pos[f, _TORSO_K] + s.root_offset,
            ref_torso_quat=bank.torso_quat[f], last_action=s.last_action,
        )  # fmt: skip
        obs = observe(inputs)
        if noisy and self.rand.obs_noise > 0:
            obs = obs + self.rng.standard_normal(obs.shape).astype(np.float32) * self._obs_noise
        return obs

    # ------------------------------------------------------------------ stepping
    def baseline_ctrl(self, frames: np.ndarray) -> np.ndarray:
        """The baseline's servo targets for every env at reference frames `frames`."""
        bank, s = self.bank, self.s
        qpos, qvel, loaded = self.known_state()
        tau = self.id.torques_batch(qpos, qvel, bank.joint_acc[frames],
                                    bank.root_pos[frames] + s.root_offset, bank.root_quat[frames],
                                    loaded)  # fmt: skip
        return bank.joint_pos[frames] + (self.kd / self.kp) * bank.joint_vel[frames] + tau / self.kp

    def step(self, actions: np.ndarray):
        s = self.s
        target_frames = self._ref(1)
        ctrl = self.baseline_ctrl(target_frames) + self.alpha * np.tanh(actions)
        control = np.zeros((self.B, CONTROL_DECIMATION, self.nctrl))
        for k in range(CONTROL_DECIMATION):
            delayed = (k < s.latency)[:, None]
            control[:, k, : NUM_JOINTS] = np.where(delayed, s.last_ctrl, ctrl)
        pushing = (s.push_start >= 0) & (s.steps >= s.push_start) & (
            s.steps < s.push_start + int(round(self.rand.push_duration_s / self.control_dt)))
        xfrc0 = NUM_JOINTS + 6 * self._pelvis_body
        control[pushing, :, xfrc0 : xfrc0 + 3] = s.push_force[pushing][:, None, :]
        self._runner.rollout(self.models, self.datas, self.state, control,
                             control_spec=self.ctrl_spec, nstep=CONTROL_DECIMATION,
                             state=self._state_out, sensordata=self._sens_out,
                             skip_checks=True)  # fmt: skip
        self.state = self._state_out[:, -1].copy()
        self.sensors = self._sens_out[:, -1].copy()
        # The last substep's base acceleration, as control.sim.G1Sim.measurement reports it.
        v0 = 1 + self.nominal.nq
        self._base_acc = (self._state_out[:, -1, v0 : v0 + 3] - self._state_out[:, -2, v0 : v0 + 3]
                          ) / self.nominal.opt.timestep  # fmt: skip
        if self.estimator is not None:
            self.estimator.update(self.measurement(), self.control_dt)
        s.frame = target_frames
        s.steps += 1
        reward, fell = self._reward(actions)
        s.last_action = actions.copy()
        s.last_ctrl = ctrl
        unstable = ~np.all(np.isfinite(self.state), axis=1) | (np.abs(self.qvel()).max(1) > 1e3)
        done = fell | unstable
        timeout = (s.steps >= s.max_steps) & ~done
        reward = np.where(unstable, 0.0, reward)
        s.episode_return += reward
        info = {"fell": fell.copy(), "timeout": timeout.copy(),
                "episode_return": s.episode_return.copy(), "clip": s.clip.copy()}  # fmt: skip
        ended = np.flatnonzero(done | timeout)
        if len(ended):
            c = s.clip[ended]
            np.add.at(self.clip_fail, c, 0.0)  # keep dtype
            self.clip_fail[c] = 0.9 * self.clip_fail[c] + 0.1 * done[ended]
        return reward, done, timeout, info, ended

    def _reward(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cfg, bank, s = self.reward_cfg, self.bank, self.s
        f = s.frame
        q = self.qpos()[:, self.index.qpos_adr]
        err2 = (q - bank.joint_pos[f]) ** 2
        arm = np.exp(-err2[:, list(ARM_JOINTS)].mean(1) / cfg.arm_sigma)
        waist = np.exp(-err2[:, list(WAIST_JOINTS)].mean(1) / cfg.waist_sigma)
        legs = np.exp(-err2[:, list(LEG_JOINTS)].mean(1) / cfg.leg_sigma)
        body = self._body_pos()
        ref_body = bank.body_pos[f] + s.root_offset[:, None, :]
        anchor_err = ref_body[:, _TORSO_K] - body[:, _TORSO_K]
        anchor_pos = np.exp(-np.sum(anchor_err**2, 1) / cfg.anchor_pos_sigma)
        rot_err = quat_to_rotvec(quat_mul(quat_conj(self._torso_quat()), bank.torso_quat[f]))
        rot_angle2 = np.sum(rot_err**2, 1)
        anchor_rot = np.exp(-rot_angle2 / cfg.anchor_rot_sigma)
        # Elbows and hands relative to the anchor, so a drifted pelvis is not punished twice.
        rel = (body[:, _HANDS_ARMS_K] - body[:, _TORSO_K, None]) - (
            ref_body[:, _HANDS_ARMS_K] - ref_body[:, _TORSO_K, None])
        body_pos = np.exp(-np.mean(np.sum(rel**2, 2), 1) / cfg.body_pos_sigma)
        rate = np.sum((actions - s.last_action) ** 2, 1)
        size = np.sum(np.tanh(actions) ** 2, 1)
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        over = np.sum(np.maximum(0, q - hi) + np.maximum(0, lo - q), 1)
        reward = (cfg.w_arm * arm + cfg.w_waist * waist + cfg.w_leg * legs
                  + cfg.w_anchor_pos * anchor_pos + cfg.w_anchor_rot * anchor_rot
                  + cfg.w_body_pos * body_pos - cfg.w_action_rate * rate
                  - cfg.w_action_size * size
                  - cfg.w_joint_limit * over)  # fmt: skip
        fell = (np.abs(anchor_err[:, 2]) > cfg.fall_height_err) | (rot_angle2 > cfg.fall_rot_err**2)
        fell |= self.qpos()[:, 2] < 0.55
        return reward * self.control_dt * 50.0, fell
