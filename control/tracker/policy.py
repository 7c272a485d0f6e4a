"""MotionTracker: a learned residual on top of the inverse-dynamics baseline (the paper's step 3).

Action. The policy outputs a (29,) in G1_JOINTS order; the servo target is

    ctrl = baseline_ctrl(q_ref) + alpha * tanh(a)

where baseline_ctrl is control.baseline's PD + whole-body inverse dynamics target, so a zero
output is exactly the baseline (it already stands) and learning only has to add balance and
tracking corrections. alpha per joint is a quarter of the joint's effort limit over its kp
(BeyondMimic's action scale), clipped to [0.05, 0.3] rad: legs get the authority balance needs,
wrists small corrections.

Observation (OBS_DIM values, all in G1_JOINTS order where per joint):
    anchor (torso) position error in the torso frame            3
    anchor orientation error (rotation vector, torso frame)      3
    projected gravity in the pelvis frame                        3
    pelvis angular velocity (pelvis frame)                       3
    q_ref - home                                                29
    0.1 * qd_ref                                                29
    q_ref(t + 3 frames) - q_ref(t), q_ref(t + 8) - q_ref(t)     58
    q - q_ref                                                   29
    0.1 * qd                                                    29
    last action                                                 29
The same `observe` function serves training (batched) and deployment (batch of one).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from control.baseline import BaselineController
from control.checkpoint_io import load_tensors, save_tensors
from control.command import MotorTargets
from control.errors import UserError
from control.joints import (
    ARM_JOINTS,
    MIRROR_INDEX,
    MIRROR_SIGN,
    NUM_JOINTS,
    GainSet,
    gains,
    home_pose,
    mirror_joints,
    signed_permutation,
)
from control.motion.rotations import quat_conj, quat_mul, quat_rotate, quat_to_rotvec
from control.reference import FUTURE_OFFSETS, ReferenceFrame
from control.sim import G1Sim

OBS_DIM = 12 + NUM_JOINTS * (2 + len(FUTURE_OFFSETS) + 3)
CHECKPOINT_DIR = Path(__file__).parent / "checkpoints"
DEFAULT_CHECKPOINT = CHECKPOINT_DIR / "tracker.safetensors"


class TrackerError(UserError):
    """A tracker checkpoint that is missing or does not fit."""


ARM_ALPHA_MAX = 0.1  # rad: the arms' residual range (see action_scale)
# Checkpoints written without an arm cap in their config used this one.
LEGACY_ARM_ALPHA_MAX = 0.3


def action_scale(gain_set: GainSet = GainSet.ANY2TRACK,
                 arm_max: float = ARM_ALPHA_MAX) -> np.ndarray:  # fmt: skip
    """alpha (29,): rad of servo-target offset at tanh(a) = 1: a quarter of each joint's
    effort limit over its kp, within 0.05-0.3 rad, and at most `arm_max` on the arms.

    The arm cap: the arms need little residual (the baseline tracks them to 0.017 rad), and
    with 0.3 rad on the shoulder yaws and wrist rolls the session-3 policy held them 0.05-0.08
    rad off the reference for no gain in balance.
    """
    g = gains(gain_set)
    alpha = np.clip(0.25 * g.effort_limit / g.kp, 0.05, 0.3)
    arms = list(ARM_JOINTS)
    alpha[arms] = np.minimum(alpha[arms], arm_max)
    return alpha


@dataclass
class ObsInputs:
    """Everything `observe` needs, batched over B robots."""

    qpos: np.ndarray  # (B, 36)
    qvel: np.ndarray  # (B, 35)
    joint_pos: np.ndarray  # (B, 29)
    joint_vel: np.ndarray  # (B, 29)
    torso_pos: np.ndarray  # (B, 3)
    torso_quat: np.ndarray  # (B, 4) wxyz
    ref_joint_pos: np.ndarray  # (B, 29)
    ref_joint_vel: np.ndarray  # (B, 29)
    ref_future: np.ndarray  # (B, len(FUTURE_OFFSETS), 29)
    ref_torso_pos: np.ndarray  # (B, 3)
    ref_torso_quat: np.ndarray  # (B, 4)
    last_action: np.ndarray  # (B, 29)


_HOME = home_pose()


def observe(x: ObsInputs) -> np.ndarray:
    """The policy observation (B, OBS_DIM) as documented above."""
    inv_torso = quat_conj(x.torso_quat)
    anchor_pos = quat_rotate(inv_torso, x.ref_torso_pos - x.torso_pos)
    anchor_rot = quat_to_rotvec(quat_mul(inv_torso, x.ref_torso_quat))
    inv_pelvis = quat_conj(x.qpos[:, 3:7])
    gravity = quat_rotate(inv_pelvis, np.broadcast_to([0.0, 0.0, -1.0], (len(x.qpos), 3)))
    future = (x.ref_future - x.ref_joint_pos[:, None, :]).reshape(len(x.qpos), -1)
    return np.concatenate(
        [
            anchor_pos,
            anchor_rot,
            gravity,
            x.qvel[:, 3:6],
            x.ref_joint_pos - _HOME,
            0.1 * x.ref_joint_vel,
            future,
            x.joint_pos - x.ref_joint_pos,
            0.1 * x.joint_vel,
            x.last_action,
        ],
        axis=1,
    ).astype(np.float32)


def _observation_mirror() -> tuple[np.ndarray, np.ndarray]:
    """Index and sign that turn an observation into the one of the left-right mirrored robot
    (reflection in the pelvis x-z plane): vectors flip y, rotation vectors and angular
    velocities (pseudo-vectors) flip x and z, per-joint blocks swap sides with the joint signs
    of G1Motion.mirrored."""
    index, sign = list(range(12)), [1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1]
    for block in range((OBS_DIM - 12) // NUM_JOINTS):
        start = 12 + block * NUM_JOINTS
        index += [start + j for j in MIRROR_INDEX]
        sign += list(MIRROR_SIGN)
    return np.asarray(index), np.asarray(sign, np.float32)


OBS_MIRROR_INDEX, OBS_MIRROR_SIGN = _observation_mirror()


def mirror_observation(obs):
    """(..., OBS_DIM) numpy array or tensor -> the mirrored robot's observation."""
    return signed_permutation(obs, OBS_MIRROR_INDEX, OBS_MIRROR_SIGN)


# The policy's output mirrors like any per-joint vector: alpha is left-right symmetric and tanh
# odd, so mirroring the output mirrors the residual.
mirror_action = mirror_joints


# ----------------------------------------------------------------------------- networks


@dataclass
class PolicyConfig:
    actor_hidden: tuple[int, ...] = (256, 128, 128)
    critic_hidden: tuple[int, ...] = (256, 128, 128)
    init_log_std: float = -1.2  # std 0.3 on tanh's input at the start
    obs_dim: int = OBS_DIM
    action_dim: int = NUM_JOINTS
    gain_set: str = GainSet.ANY2TRACK.value
    arm_alpha_max: float = ARM_ALPHA_MAX
    # The actor's mean is averaged with its mirror image, mu(o) = (f(o) + M f(M o)) / 2, so the
    # policy treats a left-handed gesture exactly as the right-handed one. Without it the
    # policy held stances of its own (left knee bent 0.047 rad, left wrist yaw -0.034, right
    # hip pitch +0.027) that no reward term removed.
    symmetric: bool = False

    def alpha(self) -> np.ndarray:
        return action_scale(GainSet(self.gain_set), self.arm_alpha_max)


def _mlp(sizes: list[int], zero_last: bool = False) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        if i == len(sizes) - 2:
            nn.init.orthogonal_(lin.weight, gain=0.01)
            if zero_last:
                nn.init.zeros_(lin.weight)
            nn.init.zeros_(lin.bias)
        else:
            nn.init.orthogonal_(lin.weight, gain=np.sqrt(2))
            nn.init.zeros_(lin.bias)
        layers.append(lin)
        if i < len(sizes) - 2:
            layers.append(nn.ELU())
    return nn.Sequential(*layers)


class ObsNormalizer(nn.Module):
    """Running mean/std of observations (frozen at deployment, stored in the checkpoint)."""

    def __init__(self, dim: int, clip: float = 10.0):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.tensor(1e-4))
        self.clip = clip

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        b_mean, b_var, n = x.mean(0), x.var(0, unbiased=False), x.shape[0]
        total = self.count + n
        delta = b_mean - self.mean
        self.mean += delta * n / total
        self.var = (self.var * self.count + b_var * n + delta**2 * self.count * n / total) / total
        self.count = total

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self.mean) / torch.sqrt(self.var + 1e-8), -self.clip, self.clip)


class ActorCritic(nn.Module):
    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.config = config
        self.normalizer = ObsNormalizer(config.obs_dim)
        # Zero-initialised output layer: the untrained policy is exactly the baseline.
        self.actor = _mlp([config.obs_dim, *config.actor_hidden, config.action_dim], zero_last=True)
        self.critic = _mlp([config.obs_dim, *config.critic_hidden, 1])
        self.log_std = nn.Parameter(torch.full((config.action_dim,), config.init_log_std))

    def act_mean(self, obs: torch.Tensor) -> torch.Tensor:
        mean = self.actor(self.normalizer(obs))
        if self.config.symmetric:
            mirrored = mirror_action(self.actor(self.normalizer(mirror_observation(obs))))
            mean = 0.5 * (mean + mirrored)
        return mean

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.normalizer(obs)).squeeze(-1)

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.act_mean(obs), torch.exp(self.log_std))


# ----------------------------------------------------------------------------- checkpoints


def save_checkpoint(model: ActorCritic, path: str | Path, extra: dict | None = None) -> Path:
    """Weights as safetensors, config and training facts as JSON next to it."""
    meta = {"policy_config": asdict(model.config), **(extra or {})}
    return save_tensors(model.state_dict(), path, meta)


def load_checkpoint(path: str | Path) -> tuple[ActorCritic, dict]:
    """Rebuild the ActorCritic from a safetensors checkpoint (no pickle involved)."""
    tensors, meta = load_tensors(path, TrackerError, "tracker",
                                 "train one with `g1talk train tracker` or pass --checkpoint")  # fmt: skip
    cfg = {"arm_alpha_max": LEGACY_ARM_ALPHA_MAX, **meta.get("policy_config", {})}
    cfg = PolicyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()})
    model = ActorCritic(cfg)
    try:
        model.load_state_dict(tensors)
    except RuntimeError as exc:
        raise TrackerError(f"{path} does not match the tracker network ({exc})") from None
    model.eval()
    return model, meta


# ----------------------------------------------------------------------------- deployment


class NumpyActor:
    """The actor's mean for one observation in plain numpy: torch's per-call overhead is ten
    times the arithmetic of this small network at batch size one."""

    def __init__(self, model: ActorCritic):
        norm = model.normalizer
        self.mean = norm.mean.numpy().astype(np.float64)
        self.inv_std = 1.0 / np.sqrt(norm.var.numpy().astype(np.float64) + 1e-8)
        self.clip = norm.clip
        linears = [m for m in model.actor if isinstance(m, nn.Linear)]
        self.layers = [(lin.weight.detach().numpy().astype(np.float64).T,
                        lin.bias.detach().numpy().astype(np.float64)) for lin in linears]  # fmt: skip
        self.symmetric = model.config.symmetric

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.symmetric:
            return 0.5 * (self._mlp(obs) + mirror_action(self._mlp(mirror_observation(obs))))
        return self._mlp(obs)

    def _mlp(self, obs: np.ndarray) -> np.ndarray:
        x = np.clip((obs - self.mean) * self.inv_std, -self.clip, self.clip)
        for k, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if k < len(self.layers) - 1:
                x = np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))  # ELU
        return x


class OnnxActor:
    """The actor's mean from an exported file, one observation at a time."""

    def __init__(self, path: str | Path):
        import json

        import onnx
        import onnxruntime

        path = Path(path)
        if not path.is_file():
            raise TrackerError(f"ONNX policy not found: {path}")
        meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
        if "g1talk_policy_config" not in meta:
            raise TrackerError(f"{path} is not a g1talk policy export (`g1talk export policy`)")
        cfg = json.loads(meta["g1talk_policy_config"])
        self.config = PolicyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.items()})
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1
        self._session = onnxruntime.InferenceSession(str(path), sess_options=options,
                                                     providers=["CPUExecutionProvider"])  # fmt: skip

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, np.float32)[None]
        return self._session.run(None, {"obs": x})[0][0].astype(np.float64)


@dataclass
class TrackerState:
    last_action: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS))


class TrackerController:
    """The MotionTracker as a controller for G1Sim: baseline targets + alpha * tanh(policy)."""

    name = "policy"

    def __init__(self, sim: G1Sim, checkpoint: str | Path | None = None,
                 model: ActorCritic | None = None):  # fmt: skip
        self.sim = sim
        self.baseline = BaselineController(sim)
        if model is None and checkpoint is not None and Path(checkpoint).suffix == ".onnx":
            self.model = None  # the deployment artefact (control.tracker.export)
            self._actor = OnnxActor(checkpoint)
            self.alpha = self._actor.config.alpha()
        else:
            if model is None:
                model, _ = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT)
            self.model = model
            self._actor = NumpyActor(model)
            self.alpha = model.config.alpha()
        self.state = TrackerState()
        self._ref_data = None
        torch.set_num_threads(1)  # one robot: threading costs more than it saves

    def reset(self) -> None:
        self.state = TrackerState()

    def observation(self, ref: ReferenceFrame) -> np.ndarray:
        """The policy's observation (OBS_DIM,) for the current state and reference."""
        return observe(self._inputs(ref))[0]

    def action(self, ref: ReferenceFrame) -> np.ndarray:
        """The policy's mean action (29,) for the current sim state and reference."""
        return self._actor(self.observation(ref))

    def targets(self, ref: ReferenceFrame) -> np.ndarray:
        return self.motor_targets(ref).servo_targets(self.baseline.kp, self.baseline.kd)

    def motor_targets(self, ref: ReferenceFrame) -> MotorTargets:
        """The baseline's targets with the policy's residual on q*."""
        a = self.action(ref)
        self.state.last_action = a
        base = self.baseline.motor_targets(ref)
        return base.with_q(base.q + self.alpha * np.tanh(a))

    def _inputs(self, ref: ReferenceFrame) -> ObsInputs:
        sim = self.sim
        torso = sim.index.torso
        ref_torso_pos, ref_torso_quat = self._reference_torso(ref)
        future = ref.future_joint_pos
        if future is None:
            future = np.tile(ref.joint_pos, (len(FUTURE_OFFSETS), 1))
        return ObsInputs(
            qpos=sim.data.qpos[None].copy(),
            qvel=sim.data.qvel[None].copy(),
            joint_pos=sim.joint_pos[None],
            joint_vel=sim.joint_vel[None],
            torso_pos=sim.data.xpos[torso][None].copy(),
            torso_quat=sim.data.xquat[torso][None].copy(),
            ref_joint_pos=ref.joint_pos[None],
            ref_joint_vel=ref.joint_vel[None],
            ref_future=future[None],
            ref_torso_pos=ref_torso_pos[None],
            ref_torso_quat=ref_torso_quat[None],
            last_action=self.state.last_action[None],
        )

    def _reference_torso(self, ref: ReferenceFrame) -> tuple[np.ndarray, np.ndarray]:
        import mujoco

        if self._ref_data is None:
            self._ref_data = mujoco.MjData(self.sim.model)
        d = self._ref_data
        d.qpos[:3] = ref.root_pos
        d.qpos[3:7] = ref.root_quat
        d.qpos[self.sim.index.qpos_adr] = ref.joint_pos
        mujoco.mj_kinematics(self.sim.model, d)
        t = self.sim.index.torso
        return d.xpos[t].copy(), d.xquat[t].copy()
