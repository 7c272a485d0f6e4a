"""PPO for the MotionTracker over the batched tracking environments (control.tracker.envs).

A compact PPO: clipped surrogate, GAE, KL-adaptive learning rate, value bootstrapping on
timeouts, asymmetric observations (the critic sees the noise-free observation). A tracking-
reward curriculum sharpens the arm and waist kernels once balance is learned, then the leg
kernel and the arms further (loose kernels first, sharp ones after). Checkpoints
(safetensors weights + JSON state) and a JSONL log are written at least every
`checkpoint_minutes`; training resumes from them.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from control.checkpoint_io import load_state, restore_rng, rng_state, save_state
from control.graceful import StopOnSignal
from control.tracker.clips import training_clips
from control.tracker.envs import Randomization, RewardConfig, TrackingEnvs
from control.tracker.policy import ActorCritic, PolicyConfig, load_checkpoint, save_checkpoint


def geometric_knots(knots: tuple[tuple[int, float], ...], samples: int) -> float:
    """The value at `samples` of (samples, value) knots: geometric in between, held outside."""
    at = np.array([k[0] for k in knots], float)
    return float(np.exp(np.interp(samples, at, np.log([k[1] for k in knots]))))


@dataclass(frozen=True)
class RewardSchedule:
    """A RewardConfig field (a kernel width or a term's weight) against samples, as
    (samples, value) knots; values must be > 0 (they are interpolated geometrically)."""

    field: str
    knots: tuple[tuple[int, float], ...]

    def value(self, samples: int) -> float:
        return geometric_knots(self.knots, samples)


@dataclass
class TrainConfig:
    num_envs: int = 256
    steps_per_iter: int = 24
    total_samples: int = 20_000_000
    epochs: int = 4
    minibatches: int = 4
    gamma: float = 0.99
    lam: float = 0.95
    clip: float = 0.2
    lr: float = 3e-4
    lr_min: float = 1e-5
    lr_max: float = 1e-3
    # The KL-adaptive step size aims at this KL per update, against samples. In the fourth
    # reward stage the policy leaves its stance slowly with the step size at its floor, so the
    # target is raised there (docs/experiments/2026-12-17-tracker-training.md).
    kl_target: tuple[tuple[int, float], ...] = ((39_500_000, 0.01), (40_500_000, 0.03))
    entropy: float = 0.002
    value_coef: float = 1.0
    max_grad_norm: float = 1.0
    seed: int = 0
    threads: int = 2
    n_random_clips: int = 200
    # Tracking kernels narrow geometrically from loose to sharp: balance first, precision
    # after. A switch in one step halves the reward and the policy does not recover its
    # balance. At 14.5 M samples the policy's joint RMSE was still twice the
    # baseline's (legs 0.063 vs 0.034 rad, a third of it a constant offset; arms 0.034 vs
    # 0.017), so a second stage narrows the leg kernel, which it leans on for balance, and
    # the arm kernel further. At 26.9 M the leg kernel was still flat around the policy's error
    # (a 0.026 rad mean leg error scored exp(-0.0007 / 0.01) = 0.93 of the best), so a third
    # stage narrows all three to about the error the baseline reaches. At 35.9 M the policy
    # still held a stance of its own, the left knee bent 0.073 rad from the first second of
    # a quiet gesture (the baseline: 0.003) and the arm yaws 0.02-0.03 off; at w_leg 0.3 that
    # cost it 0.08 of a reward of 2, too little to leave the habit, so a fourth stage weighs
    # the joint terms up (legs 0.3 -> 1.5, arms 1 -> 2).
    reward_schedule: tuple[RewardSchedule, ...] = (
        RewardSchedule("arm_sigma", ((3_000_000, 0.3), (12_000_000, 0.02), (15_000_000, 0.02),
                                     (24_000_000, 0.005), (27_000_000, 0.005),
                                     (36_000_000, 0.001))),  # fmt: skip
        RewardSchedule("waist_sigma", ((3_000_000, 0.03), (12_000_000, 0.003),
                                       (27_000_000, 0.003), (36_000_000, 0.001))),  # fmt: skip
        RewardSchedule("leg_sigma", ((15_000_000, 0.05), (24_000_000, 0.01), (27_000_000, 0.01),
                                     (36_000_000, 0.002))),  # fmt: skip
        RewardSchedule("w_leg", ((36_000_000, 0.3), (38_000_000, 1.5))),
        RewardSchedule("w_arm", ((36_000_000, 1.0), (38_000_000, 2.0))),
    )
    # A ceiling on the policy's exploration std (on tanh's input), lowered with the second
    # sharpening stage: at std 0.3 the servo targets jittered by up to 0.1 rad, five times the
    # precision the sharp kernels ask for, and the learned std did not come down by itself.
    action_std_cap: tuple[tuple[int, float], ...] = ((15_000_000, 0.35), (24_000_000, 0.1),
                                                     (27_000_000, 0.1), (36_000_000, 0.05))
    checkpoint_minutes: float = 5.0
    # What the policy and the baseline read: "privileged", the simulator's truth, or
    # "estimated", what a real G1 can know (control.estimation; deployed controllers read
    # that). The critic always reads the truth.
    state: str = "privileged"
    policy: PolicyConfig = field(default_factory=PolicyConfig)


def policy_to_train(checkpoint: Path, **changes) -> PolicyConfig:
    """The network settings to train with: those of `checkpoint` when it exists (training
    resumes there), else the defaults, with the `changes` that are not None applied (e.g.
    symmetric=True, arm_alpha_max=0.03 to narrow the arms' residual of a trained policy)."""
    base = load_checkpoint(checkpoint)[0].config if Path(checkpoint).is_file() else PolicyConfig()
    return replace(base, **{k: v for k, v in changes.items() if v is not None})


class Trainer:
    def __init__(self, config: TrainConfig, out: Path, clips=None,
                 randomization: Randomization | None = None, log=print,
                 envs: TrackingEnvs | None = None, data: dict | None = None):  # fmt: skip
        """`data`: what the clips came from (e.g. the G1 Moves summary), kept in checkpoints."""
        self.cfg = config
        self.data = data or {}
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.log = log
        torch.manual_seed(config.seed)
        # One torch thread: the network is small and a second thread fighting the physics
        # threads made updates 5x slower here.
        torch.set_num_threads(1)
        if envs is None:
            clips = clips if clips is not None else training_clips(config.n_random_clips)
            envs = TrackingEnvs(clips, num_envs=config.num_envs, seed=config.seed,
                                nthread=config.threads, randomization=randomization,
                                reward=RewardConfig(), alpha=config.policy.alpha(),
                                state=config.state)  # fmt: skip
        self.envs = envs
        self.model = ActorCritic(config.policy)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=config.lr)
        self.lr = config.lr
        self.iteration = 0
        self.samples = 0
        self.history: list[dict] = []
        self._last_ckpt = time.time()
        if self.checkpoint_path.is_file():
            self._resume()

    @property
    def checkpoint_path(self) -> Path:
        return self.out

    @property
    def state_path(self) -> Path:
        return self.out.with_suffix(".state.pt")

    @property
    def log_path(self) -> Path:
        return self.out.with_suffix(".log.jsonl")

    # ------------------------------------------------------------------ persistence
    def _resume(self) -> None:
        model, meta = load_checkpoint(self.checkpoint_path)
        self.model.load_state_dict(model.state_dict())
        if self.state_path.is_file():
            st = load_state(self.state_path)
            self.opt.load_state_dict(st["optimizer"])
            restore_rng(st.get("rng", {}), self.envs.rng)
            fail = st["clip_fail"].numpy()
            if fail.shape == self.envs.clip_fail.shape:  # the clip set may have grown
                self.envs.clip_fail[:] = fail
        self.iteration = int(meta.get("iteration", 0))
        self.samples = int(meta.get("samples", 0))
        self.lr = float(meta.get("lr", self.cfg.lr))
        if self.log_path.is_file():
            rows = [json.loads(line) for line in self.log_path.read_text().splitlines() if line]
            # Iterations logged after the checkpoint was written are run again: drop them.
            self.history = [r for r in rows if r["iteration"] <= self.iteration]
            if len(self.history) < len(rows):
                self.log_path.write_text("".join(json.dumps(r) + "\n" for r in self.history))
        self.log(f"resumed from {self.checkpoint_path}: iteration {self.iteration}, "
                 f"{self.samples / 1e6:.2f} M samples")  # fmt: skip

    def save(self) -> None:
        extra = {
            "iteration": self.iteration,
            "samples": self.samples,
            "lr": self.lr,
            "train_config": {k: v for k, v in asdict(self.cfg).items() if k != "policy"},
            "clips": len(self.envs.bank.names),
            "data": self.data,
            "clip_sources": "random gestures, built-in library, G1 Moves upper bodies "
                            "(CC BY 4.0, converted), user clips",
        }
        save_checkpoint(self.model, self.checkpoint_path, extra)
        save_state({"optimizer": self.opt.state_dict(),
                    "clip_fail": torch.from_numpy(self.envs.clip_fail.copy()),
                    "rng": rng_state(self.envs.rng)}, self.state_path)  # fmt: skip
        self._last_ckpt = time.time()

    # ------------------------------------------------------------------ training
    def _curriculum(self) -> None:
        for k in self.cfg.reward_schedule:
            setattr(self.envs.reward_cfg, k.field, k.value(self.samples))
        cap = np.log(geometric_knots(self.cfg.action_std_cap, self.samples))
        with torch.no_grad():
            self.model.log_std.clamp_(max=float(cap))

    def collect(self):
        cfg, envs, model = self.cfg, self.envs, self.model
        T, B = cfg.steps_per_iter, cfg.num_envs
        obs_a = np.zeros((T, B, envs.observe(noisy=False, privileged=True).shape[1]), np.float32)
        obs_c = np.zeros_like(obs_a)
        acts = np.zeros((T, B, cfg.policy.action_dim), np.float32)
        logp = np.zeros((T, B), np.float32)
        vals = np.zeros((T + 1, B), np.float32)
        rews = np.zeros((T, B), np.float32)
        dones = np.zeros((T, B), np.float32)
        stats = {"falls": 0, "episodes": 0, "returns": []}
        clean = envs.observe(noisy=False, privileged=True)
        noisy = envs.observe(noisy=True)
        for t in range(T):
            with torch.no_grad():
                oa = torch.from_numpy(noisy)
                oc = torch.from_numpy(clean)
                model.normalizer.update(oc)
                dist = model.distribution(oa)
                a = dist.sample()
                logp[t] = dist.log_prob(a).sum(-1).numpy()
                vals[t] = model.value(oc).numpy()
            obs_a[t], obs_c[t], acts[t] = noisy, clean, a.numpy()
            reward, done, timeout, info, ended = envs.step(a.numpy().astype(np.float64))
            clean_next = envs.observe(noisy=False, privileged=True)
            if timeout.any():
                # Bootstrap the value of a cut-off episode instead of treating it as a failure.
                with torch.no_grad():
                    v_next = model.value(torch.from_numpy(clean_next[timeout])).numpy()
                reward = reward.copy()
                reward[timeout] += cfg.gamma * v_next
            rews[t] = reward
            dones[t] = (done | timeout).astype(np.float32)
            stats["falls"] += int(done.sum())
            stats["episodes"] += len(ended)
            stats["returns"] += info["episode_return"][ended].tolist()
            envs.reset(ended)
            clean = envs.observe(noisy=False, privileged=True)
            noisy = envs.observe(noisy=True)
        with torch.no_grad():
            vals[T] = model.value(torch.from_numpy(clean)).numpy()
        adv = np.zeros((T, B), np.float32)
        last = np.zeros(B, np.float32)
        for t in reversed(range(T)):
            nonterminal = 1.0 - dones[t]
            delta = rews[t] + cfg.gamma * vals[t + 1] * nonterminal - vals[t]
            last = delta + cfg.gamma * cfg.lam * nonterminal * last
            adv[t] = last
        ret = adv + vals[:T]
        flat = lambda x: torch.from_numpy(x.reshape(T * B, *x.shape[2:]))
        batch = {"obs_a": flat(obs_a), "obs_c": flat(obs_c), "acts": flat(acts),
                 "logp": flat(logp), "adv": flat(adv), "ret": flat(ret)}  # fmt: skip
        stats["reward_mean"] = float(rews.mean())
        return batch, stats

    def update(self, batch) -> dict:
        # The physics threads are idle during the update: let torch have the cores
        # (1.04 -> 0.65 s an update here), and give them back for the rollouts.
        torch.set_num_threads(self.cfg.threads)
        try:
            return self._ppo_epochs(batch)
        finally:
            torch.set_num_threads(1)

    def _ppo_epochs(self, batch) -> dict:
        cfg, model = self.cfg, self.model
        n = batch["obs_a"].shape[0]
        adv = batch["adv"]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        mb = n // cfg.minibatches
        kl_target = geometric_knots(cfg.kl_target, self.samples)
        kls, pls, vls = [], [], []
        for _ in range(cfg.epochs):
            perm = torch.randperm(n)
            for k in range(cfg.minibatches):
                idx = perm[k * mb : (k + 1) * mb]
                dist = model.distribution(batch["obs_a"][idx])
                logp = dist.log_prob(batch["acts"][idx]).sum(-1)
                ratio = torch.exp(logp - batch["logp"][idx])
                a = adv[idx]
                pg = -torch.min(ratio * a, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * a)
                v = model.value(batch["obs_c"][idx])
                vl = (v - batch["ret"][idx]).pow(2).mean()
                loss = pg.mean() + cfg.value_coef * vl - cfg.entropy * dist.entropy().sum(-1).mean()
                self.opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    kl = (batch["logp"][idx] - logp).mean().item()
                kls.append(kl)
                pls.append(pg.mean().item())
                vls.append(vl.item())
            # KL-adaptive step size, as in rsl_rl.
            kl_mean = float(np.mean(kls[-cfg.minibatches:]))
            if kl_mean > 2 * kl_target:
                self.lr = max(cfg.lr_min, self.lr / 1.5)
            elif kl_mean < 0.5 * kl_target:
                self.lr = min(cfg.lr_max, self.lr * 1.5)
            for g in self.opt.param_groups:
                g["lr"] = self.lr
        return {"kl": float(np.mean(kls)), "policy_loss": float(np.mean(pls)),
                "value_loss": float(np.mean(vls))}  # fmt: skip

    def train(self, progress=None) -> None:
        cfg = self.cfg
        per_iter = cfg.num_envs * cfg.steps_per_iter
        with self.log_path.open("a") as logf, StopOnSignal() as stop:
            while self.samples < cfg.total_samples and not stop.requested:
                t0 = time.time()
                self._curriculum()
                batch, stats = self.collect()
                t_collect = time.time() - t0
                upd = self.update(batch)
                self.iteration += 1
                self.samples += per_iter
                dt = time.time() - t0
                rec = {
                    "iteration": self.iteration,
                    "samples": self.samples,
                    "time": time.time(),
                    "samples_per_s": per_iter / dt,
                    "collect_s": t_collect,
                    "update_s": dt - t_collect,
                    "reward_mean": stats["reward_mean"],
                    "episodes": stats["episodes"],
                    "fall_frac": stats["falls"] / max(1, stats["episodes"]),
                    "return_mean": float(np.mean(stats["returns"])) if stats["returns"] else None,
                    "lr": self.lr,
                    "action_std": float(torch.exp(self.model.log_std.detach()).mean()),
                    "arm_sigma": self.envs.reward_cfg.arm_sigma,
                    "leg_sigma": self.envs.reward_cfg.leg_sigma,
                    "w_leg": self.envs.reward_cfg.w_leg,
                    "w_arm": self.envs.reward_cfg.w_arm,
                    **upd,
                }
                self.history.append(rec)
                logf.write(json.dumps(rec) + "\n")
                logf.flush()
                if progress is not None:
                    progress(rec)
                if time.time() - self._last_ckpt > 60 * cfg.checkpoint_minutes:
                    self.save()
                    self.plot()
        self.save()
        self.plot()
        if stop.requested:
            self.log(f"stopped: checkpoint {self.checkpoint_path} at {self.samples / 1e6:.2f} M "
                     "samples (run the same command to resume)")  # fmt: skip
        stop.raise_if_requested()

    def plot(self) -> Path | None:
        return plot_training_log(self.log_path, self.out.with_suffix(".png"))


def _smoothed(values: list[float], width: int = 25) -> np.ndarray:
    """A trailing moving average over `width` iterations (the curve read through PPO's noise)."""
    v = np.asarray(values, dtype=float)
    c = np.cumsum(np.insert(np.nan_to_num(v), 0, 0.0))
    lo = np.maximum(np.arange(len(v)) - width + 1, 0)
    return (c[1:] - c[lo]) / (np.arange(len(v)) + 1 - lo)


def plot_training_log(log_path: Path, out: Path) -> Path | None:
    """Reward (raw and smoothed), falls, KL, value loss, learning rate, speed and the
    curriculum against samples, from a training log."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [json.loads(line) for line in Path(log_path).read_text().splitlines() if line]
    if not rows:
        return None
    s = np.array([r["samples"] for r in rows]) / 1e6
    fig, axes = plt.subplots(2, 4, figsize=(18, 7))
    ax = axes.ravel()

    def curve(a, key: str, title: str, log: bool = False, smooth: bool = True) -> None:
        values = [r.get(key, np.nan) for r in rows]
        a.plot(s, values, lw=0.6, alpha=0.4 if smooth else 1.0)
        if smooth:
            a.plot(s, _smoothed(values), lw=1.4)
        a.set_title(title)
        if log and np.nanmax(np.asarray(values, dtype=float), initial=0.0) > 0:
            a.set_yscale("log")

    curve(ax[0], "reward_mean", "mean step reward (smoothed)")
    curve(ax[1], "fall_frac", "episodes ending in a fall")
    ax[1].set_ylim(0, 1)
    curve(ax[2], "kl", "KL per update", log=True)
    curve(ax[3], "value_loss", "value loss", log=True)
    curve(ax[4], "lr", "learning rate (KL-adaptive)", log=True, smooth=False)
    curve(ax[5], "samples_per_s", "samples / s")
    curve(ax[6], "action_std", "exploration std", smooth=False)
    # The curriculum: kernel widths (rad^2) and joint-term weights, log scale.
    for key in ("arm_sigma", "leg_sigma", "w_leg", "w_arm"):
        if any(key in r for r in rows):
            ax[7].plot(s, [r.get(key, np.nan) for r in rows], label=key)
    ax[7].set_yscale("log")
    ax[7].set_title("curriculum")
    ax[7].legend(fontsize=8)
    for a in ax:
        a.set_xlabel("samples (M)")
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
