"""The MotionTracker benchmark: policy against the baseline on clips it never trained on.

Each clip runs under three conditions, nominal physics, randomized physics (the training
randomization, with actuation latency) and a 40 N sideways push on the pelvis for 0.2 s, for the
policy and the inverse-dynamics baseline. Scores pool every frame of every clip until a fall
(per-joint RMSE, signed offset, root RMSE) and count falls. Clips whose references ask more of
the motors than they can give (`clips.motor_demand`) are run too but reported apart unless
`all_clips`. The controllers keep the hands clear of the body as deployed (control.clearance;
`clearance=False` tracks the clips as given); errors are against the clips as given. Clips run in
worker processes, one torch thread each.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from control.clearance import HandClearance, self_contact
from control.controllers import make_controller
from control.errors import UserError
from control.joints import G1_JOINTS
from control.motion.g1_moves import G1MovesSet
from control.reference import ReferenceStream
from control.robot import RobotConfig, _compiled
from control.rollout import Push, rollout
from control.sim import G1Sim
from control.tracker.clips import Clip, held_out_clips, motor_demands, user_clips, validation_clips
from control.tracker.envs import Randomization, randomize_model

# The paper's Table 2 (simulation tracking RMSE, rad), in G1_JOINTS order.
PAPER_TABLE2 = (
    0.0504, 0.0127, 0.0394, 0.0644, 0.0594, 0.0760,
    0.0532, 0.0064, 0.0975, 0.0879, 0.0297, 0.0508,
    0.0465, 0.0101, 0.0486,
    0.0508, 0.0226, 0.0445, 0.0612, 0.0864, 0.0443, 0.0841,
    0.0352, 0.0382, 0.0569, 0.0367, 0.0910, 0.0532, 0.0765,
)  # fmt: skip
SPLITS = ("held-out", "validation")


@dataclass(frozen=True)
class TrackerBenchConfig:
    checkpoint: Path | None = None  # None: the shipped policy
    workers: int = 2
    seed: int = 0
    policy_only: bool = False  # the policy on the executable clips only
    all_clips: bool = False  # score every clip, also those the motors cannot execute
    state: str = "estimated"  # what the controllers read: "estimated" or "privileged" (truth)
    clearance: bool = True  # controllers keep the hands clear of the body (control.clearance)


def benchmark_clips(split: str = "held-out", random_clips: int | None = None,
                    motions: Path | None = None, g1_moves: G1MovesSet | Path | None = None
                    ) -> list[Clip]:  # fmt: skip
    """The clips a benchmark run scores: a split of the project's clips, or a user directory.

    `g1_moves`: the G1 Moves set or directory (None: `G1MovesSet.locate`'s default)."""
    if split not in SPLITS:
        raise UserError(f"--split {split!r}: use 'held-out' or 'validation'")
    if motions is not None:
        if split != "held-out" or random_clips is not None:
            raise UserError("--motions scores the clips given: leave out --split and "
                            "--random-clips")  # fmt: skip
        if not motions.is_dir():
            raise UserError(f"--motions {motions} is not a directory of .npz clips")
        clips = user_clips(motions, held_out=False) + user_clips(motions, held_out=True)
        if not clips:
            raise UserError(f"no .npz clips in {motions}")
        return clips
    if split == "validation":
        return validation_clips(30 if random_clips is None else random_clips, g1_moves)
    return held_out_clips(45 if random_clips is None else random_clips, g1_moves)


@dataclass
class TrackerBenchResult:
    metrics: dict
    per_clip: list[dict]  # one row per clip run (see _clip_row)


def run_tracker_bench(clips: list[Clip], config: TrackerBenchConfig = TrackerBenchConfig(),
                      report: Callable[[str], None] = lambda line: None,
                      advance: Callable[[int], None] = lambda total: None
                      ) -> TrackerBenchResult:  # fmt: skip
    """Run the benchmark; `report` gets one line of what runs, `advance(total)` one call a clip."""
    names = [c.name for c in clips]
    demands = motor_demands(clips)
    rejected = [(c, d) for c, d in zip(clips, demands) if not d.executable]
    scored = {i for i, d in enumerate(demands) if config.all_clips or d.executable}
    others = ("" if config.all_clips else " (skipped)" if config.policy_only
              else " (reported apart)")  # fmt: skip
    report(f"evaluating {len(clips)} clips with {config.workers} worker(s); {len(rejected)} ask "
           f"more than the motors can give{others}")  # fmt: skip
    controllers = ("policy",) if config.policy_only else ("policy", "baseline")
    checkpoint = str(config.checkpoint) if config.checkpoint else None
    jobs = [(i, c.motion, checkpoint, config.seed + i, controllers, config.state,
             config.clearance)
            for i, c in enumerate(clips) if i in scored or not config.policy_only]  # fmt: skip
    if not jobs:
        raise UserError("none of the clips is within the motors' limits; --all-clips scores them")
    results = []
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=config.workers) as pool:
        for r in pool.map(_evaluate_clip, jobs):
            results.append(r)
            advance(len(jobs))
    metrics = _summarize([r for r in results if r["index"] in scored], names,
                         with_baseline=not config.policy_only)  # fmt: skip
    metrics["not_executable_clips"] = len(rejected)
    if not config.policy_only:
        everything = _summarize(results, names)
        for key in ("clips", "fall_rate", "baseline_fall_rate", "rmse_mean", "baseline_rmse_mean",
                    "push_survival", "baseline_push_survival"):  # fmt: skip
            metrics[f"all_clips_{key}"] = everything[key]
    metrics["not_executable"] = {c.name: {"torque": d.torque, "speed": d.speed}
                                 for c, d in rejected}  # fmt: skip
    metrics["state"] = config.state
    metrics["clearance"] = config.clearance
    metrics["wall_s"] = round(time.time() - t0, 1)
    rows = [_clip_row(r, names[r["index"]], r["index"] in scored) for r in results]
    return TrackerBenchResult(metrics, rows)


def _evaluate_clip(job) -> dict:
    """Run one clip under every condition of the benchmark (in a worker process)."""
    torch.set_num_threads(1)
    i, motion, checkpoint, seed, controllers, state, clear_hands = job
    follow = _clearance().clear_motion(motion) if clear_hands else None  # once for every run
    out = {}
    rng = np.random.default_rng(seed)
    rand = Randomization()
    for cond in ("nominal", "randomized", "push"):
        for ctl_name in controllers:
            sim = G1Sim()
            kwargs = {"checkpoint": checkpoint} if ctl_name == "policy" else {}
            # The controller is built on the nominal model (its inverse dynamics keep that
            # copy); only the simulated robot's physics are randomised afterwards.
            ctl = make_controller(ctl_name, sim, state=state, **kwargs)
            push = None
            if cond == "randomized":
                crng = np.random.default_rng(seed)
                randomize_model(sim.model, _nominal_model(), crng, rand)
                sim.latency_substeps = int(crng.integers(0, 3))
            if cond == "push":
                # Drawn per controller, policy first: --policy-only pushes the policy as before.
                t_push = rng.uniform(0.3, 0.7) * motion.duration
                side = 1.0 if rng.random() < 0.5 else -1.0
                push = Push(np.array([0.0, 40.0 * side, 0.0]), start=t_push, duration=0.2)
            t0 = time.perf_counter()
            r = rollout(motion, sim, ctl, push=push, follow=follow)
            wall = time.perf_counter() - t0
            err = r.sim_joint_pos - r.ref_joint_pos
            out[(cond, ctl_name)] = {
                "fell": r.fell,
                "sq": (err**2).sum(0).tolist(),
                "err": err.sum(0).tolist(),
                "root_sq": ((r.ref_root_pos - r.sim_root_pos) ** 2).sum(0).tolist(),
                "frames": len(r.times),
                "ms_per_step": 1e3 * wall / max(1, len(r.times)),
            }
            if ctl_name == "policy" and cond == "nominal":
                out["policy_ms"] = _policy_ms(ctl, motion)
    policy_ms = out.pop("policy_ms")
    contact = self_contact(motion)
    return {"index": i, "conditions": {f"{c}/{k}": v for (c, k), v in out.items()},
            "policy_ms": policy_ms, "self_contact": contact and asdict(contact)}  # fmt: skip


def _clip_row(result: dict, name: str, scored: bool) -> dict:
    """One clip's line of --per-clip: per condition and controller, whether it fell, after how
    many frames, and its joint RMSE (rad, per joint in G1_JOINTS order, and the mean)."""
    row = {"name": name, "scored": scored, "self_contact": result["self_contact"]}
    for key, c in result["conditions"].items():
        rmse = _pool([result], key).rmse
        row[key] = {"fell": c["fell"], "frames": c["frames"],
                    "rmse_mean": round(float(rmse.mean()), 5),
                    "rmse": [round(float(v), 5) for v in rmse]}  # fmt: skip
    return row


@functools.cache
def _clearance() -> HandClearance:
    """One hand guard per worker process (building one compiles the robot model)."""
    return HandClearance()


def _nominal_model():
    return _compiled(RobotConfig())


def _policy_ms(ctl, motion) -> float:
    """Mean wall time of one policy inference (observation + network), batch of one."""
    ref = ReferenceStream.of(motion, 1.0 / ctl.sim.control_dt)
    frames = [ref.frame(k) for k in range(0, len(ref), max(1, len(ref) // 50))]
    t0 = time.perf_counter()
    for f in frames:
        ctl.action(f)
    return 1e3 * (time.perf_counter() - t0) / len(frames)


@dataclass
class _Pooled:
    """One condition of one controller, pooled over every frame of every clip."""

    rmse: np.ndarray  # (29,) rad
    offset: np.ndarray  # (29,) signed mean error, simulated - reference
    root_rmse: np.ndarray  # (3,) m
    fall_rate: float


def _pool(results: list[dict], key: str) -> _Pooled:
    conds = [r["conditions"][key] for r in results]
    frames = max(1, sum(c["frames"] for c in conds))
    total = lambda field: np.sum([c[field] for c in conds], axis=0)
    return _Pooled(rmse=np.sqrt(total("sq") / frames), offset=total("err") / frames,
                   root_rmse=np.sqrt(total("root_sq") / frames),
                   fall_rate=sum(c["fell"] for c in conds) / max(1, len(conds)))  # fmt: skip


def _per_joint(values: np.ndarray) -> dict[str, float]:
    return {n: round(float(v), 5) for n, v in zip(G1_JOINTS, values)}


def _controller_metrics(results: list[dict], ctl: str) -> dict:
    """One controller's scores, keyed as for the policy (the caller prefixes the baseline's)."""
    nominal, randomized = _pool(results, f"nominal/{ctl}"), _pool(results, f"randomized/{ctl}")
    return {
        "rmse_mean": round(float(nominal.rmse.mean()), 5),
        "rmse_per_joint": _per_joint(nominal.rmse),
        # The signed mean error: the part of the RMSE that is a stance the controller holds
        # rather than lag or noise.
        "offset_per_joint": _per_joint(nominal.offset),
        "root_pos_rmse": [round(float(v), 5) for v in nominal.root_rmse],
        "fall_rate": round(nominal.fall_rate, 4),
        "randomized_rmse_mean": round(float(randomized.rmse.mean()), 5),
        "randomized_fall_rate": round(randomized.fall_rate, 4),
        "push_survival": round(1.0 - _pool(results, f"push/{ctl}").fall_rate, 4),
    }


def _summarize(results: list[dict], names: list[str], with_baseline: bool = True) -> dict:
    """The benchmark's JSON; without baseline runs (--policy-only) the policy's part only."""
    policy = _controller_metrics(results, "policy")
    baseline = _controller_metrics(results, "baseline") if with_baseline else {}
    baseline.pop("root_pos_rmse", None)  # the benchmark has reported the policy's only
    fell_names = [names[r["index"]] for r in results if r["conditions"]["nominal/policy"]["fell"]]
    return {
        "clips": len(results),
        **policy,
        **{f"baseline_{k}": v for k, v in baseline.items()},
        "policy_ms": round(float(np.mean([r["policy_ms"] for r in results])), 4),
        "policy_fell_on": fell_names[:20],
        # References that drive a hand into the robot's own body (control.clearance.self_contact):
        # the arm's servo then pushes the robot, whatever the controller.
        "self_contact_clips": sum(r["self_contact"] is not None for r in results),
        "self_contact": {names[r["index"]]: r["self_contact"] for r in results
                         if r["self_contact"] is not None},  # fmt: skip
        **(_both_upright(results, "nominal", "") | _both_upright(results, "randomized",
                                                                 "randomized_")
           if with_baseline else {}),
    }


def _both_upright(results: list[dict], cond: str, prefix: str) -> dict:
    """Policy and baseline RMSE on the clips neither controller fell on under `cond`.

    A controller's RMSE counts its frames until it falls, so a baseline that falls early on a
    hard clip is scored on the easy part only, and a policy that rides the clip out pays for
    all of it; on the same clips the two are compared like for like."""
    upright = [not r["conditions"][f"{cond}/policy"]["fell"]
               and not r["conditions"][f"{cond}/baseline"]["fell"] for r in results]  # fmt: skip
    both = [r for r, up in zip(results, upright) if up]
    out = {f"{prefix}both_upright_clips": len(both)}
    for ctl, key in (("policy", f"{prefix}both_upright_rmse_mean"),
                     ("baseline", f"baseline_{prefix}both_upright_rmse_mean")):  # fmt: skip
        out[key] = round(float(_pool(both, f"{cond}/{ctl}").rmse.mean()), 5) if both else None
    # What the policy would score if it tracked exactly like the baseline wherever the baseline
    # stays up, and as it does on the rest: the bar that "0.8 x the baseline" sets for it.
    mixed = [{"conditions": {"x": r["conditions"][f"{cond}/{'baseline' if up else 'policy'}"]}}
             for r, up in zip(results, upright)]  # fmt: skip
    out[f"{prefix}rmse_mean_with_baseline_where_both_upright"] = (
        round(float(_pool(mixed, "x").rmse.mean()), 5) if results else None)
    return out


