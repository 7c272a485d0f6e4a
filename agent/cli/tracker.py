"""Commands of the MotionTracker concern: train, track, benchmark, and CSV motion import."""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from control.errors import UserError
from control.joints import G1_JOINTS

console = Console(stderr=True)
motion_app = typer.Typer(help="Motion file utilities.", no_args_is_help=True)

# The paper's Table 2 (simulation tracking RMSE, rad), in G1_JOINTS order.
PAPER_TABLE2 = (
    0.0504, 0.0127, 0.0394, 0.0644, 0.0594, 0.0760,
    0.0532, 0.0064, 0.0975, 0.0879, 0.0297, 0.0508,
    0.0465, 0.0101, 0.0486,
    0.0508, 0.0226, 0.0445, 0.0612, 0.0864, 0.0443, 0.0841,
    0.0352, 0.0382, 0.0569, 0.0367, 0.0910, 0.0532, 0.0765,
)  # fmt: skip


def train_tracker(
    out: Path = typer.Option(Path("runs/tracker/tracker.safetensors"), "-o", "--out",
                             help="Checkpoint to write (resumes if it exists)."),  # fmt: skip
    samples: float = typer.Option(20e6, help="Total environment samples to train for."),
    envs: int = typer.Option(256, help="Parallel environments."),
    random_clips: int = typer.Option(200, help="Procedural random gestures to train on."),
    g1_moves: Path | None = typer.Option(None, help="G1 Moves directory (default: ../shared)."),
    clips: list[Path] = typer.Option([], "--clips", help="Extra dirs of G1Motion .npz clips."),
    threads: int = typer.Option(2, help="Threads for physics and PPO."),
    symmetric: bool | None = typer.Option(None, "--symmetric/--no-symmetric",
                                          help="Average the actor with its mirror image "
                                          "(default: as the checkpoint resumed, else no)."),
    arm_alpha: float | None = typer.Option(None, "--arm-alpha", min=0.0,
                                           help="Largest arm residual, rad (default: as the "
                                           "checkpoint resumed, else 0.1). Changes the run "
                                           "resumed at -o: copy a checkpoint there first and "
                                           "give --samples beyond its count."),
) -> None:
    """Train the MotionTracker with PPO (background-friendly: checkpoints every 5 minutes)."""
    from control.tracker.clips import training_clips
    from control.tracker.trainer import TrainConfig, Trainer, policy_to_train

    policy = policy_to_train(out, symmetric=symmetric, arm_alpha_max=arm_alpha)
    cfg = TrainConfig(num_envs=envs, total_samples=int(samples), n_random_clips=random_clips,
                      threads=threads, policy=policy)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clip_set = training_clips(random_clips, g1_moves, tuple(clips))
    console.print(f"training on {len(clip_set)} clips the motors can execute -> {out}")
    trainer = Trainer(cfg, out, clips=clip_set, log=console.print)
    with Progress(TextColumn("[bold]PPO"), BarColumn(), TextColumn("{task.completed:.2f}/"
                  "{task.total:.1f} M samples"), TextColumn("{task.fields[info]}"),
                  TimeRemainingColumn(), console=console) as bar:  # fmt: skip
        task = bar.add_task("ppo", total=cfg.total_samples / 1e6,
                            completed=trainer.samples / 1e6, info="")  # fmt: skip

        def progress(rec: dict) -> None:
            bar.update(task, completed=rec["samples"] / 1e6,
                       info=f"reward {rec['reward_mean']:.3f} falls {rec['fall_frac']:.2f} "
                       f"{rec['samples_per_s']:.0f}/s")  # fmt: skip

        trainer.train(progress=progress)
    console.print(f"done: {out} (log {trainer.log_path}, curve {out.with_suffix('.png')})")


def track(
    motion: Path = typer.Argument(..., help="G1Motion .npz to execute."),
    out: Path = typer.Option(Path("track.rrd"), "-o", "--out", help="Recording to write."),
    controller: str = typer.Option("policy", help="policy, baseline or pd."),
    push: float = typer.Option(0.0, help="Lateral push (N) on the pelvis for 0.2 s mid-clip."),
    checkpoint: Path | None = typer.Option(None, help="Tracker checkpoint (default: shipped)."),
) -> None:
    """Execute a motion with the MotionTracker (or a baseline) and record it."""
    from agent.media.motion_replay import ReplayOptions, replay_to_recording
    from control.clearance import self_contact
    from control.rollout import Push
    from control.motion import G1Motion
    m = G1Motion.load(motion)
    p = Push(np.array([0.0, push, 0.0]), start=m.duration / 2) if push else None
    opts = ReplayOptions(controller=controller, push=p, checkpoint=checkpoint)
    with console.status(f"tracking {m.duration:.1f} s with the {controller} controller"):
        result = replay_to_recording(m, out, opts)
    state = f"[red]fell[/] at {result.fall_time:.2f} s" if result.fell else "[green]stayed up[/]"
    rmse = result.joint_rmse
    console.print(f"{motion.name}: robot {state}; joint RMSE mean {rmse.mean():.4f} rad, arms "
                  f"{rmse[15:].mean():.4f} -> {out}")  # fmt: skip
    hit = self_contact(m)
    if hit is not None:
        console.print(f"note: the reference puts {hit.bodies[0]} and {hit.bodies[1]} "
                      f"{1e3 * hit.depth:.0f} mm into each other at {hit.time:.2f} s; there "
                      "the simulated robot collides with itself")  # fmt: skip


def import_csv(
    csv: Path = typer.Argument(..., help="CSV: root xyz, root quat xyzw, 29 joints per row."),
    out: Path = typer.Option(..., "-o", "--out", help="G1Motion .npz to write."),
    fps: float = typer.Option(60.0, help="Frame rate of the CSV (G1 Moves: 60)."),
    resample: float = typer.Option(50.0, help="Frame rate to store (0 keeps the source rate)."),
) -> None:
    """Read a G1 Moves / GMR / BeyondMimic CSV motion into G1Motion .npz."""
    from control.motion.csv_io import load_csv

    m = load_csv(csv, fps=fps)
    if resample:
        m = m.resample(resample)
    problems = m.validate()
    m.save(out)
    note = f" ({len(problems)} joint-limit warnings, first: {problems[0]})" if problems else ""
    console.print(f"{csv.name}: {m.num_frames} frames, {m.duration:.1f} s -> {out}{note}")


def bench_tracker(
    json_out: bool = typer.Option(False, "--json"),
    motions: Path | None = typer.Option(None, help="Directory of G1Motion clips to evaluate."),
    checkpoint: Path | None = typer.Option(None, help="Tracker checkpoint (default: shipped)."),
    random_clips: int | None = typer.Option(None, help="Random gestures in the split (default: "
                                            "45 held-out, 30 validation)."),
    all_clips: bool = typer.Option(False, "--all-clips",
                                   help="Score every clip, also those the motors cannot execute."),
    workers: int = typer.Option(2, help="Processes (clips are split between them)."),
    split: str = typer.Option("held-out", help="Clips without --motions: 'held-out' (the "
                              "score) or 'validation' (for choosing between snapshots)."),
    policy_only: bool = typer.Option(False, "--policy-only",
                                     help="The policy on the executable clips only (for "
                                     "choosing snapshots: a third of the time or less; "
                                     "--all-clips adds the others)."),
    per_clip: Path | None = typer.Option(None, "--per-clip",
                                         help="Also write each clip's results (JSON) here."),
    seed: int = typer.Option(0),
) -> None:
    """Policy vs baseline on held-out clips: nominal, randomized physics, and a 40 N push.

    Scored on the clips the G1's motors can execute (control.tracker.clips.motor_demand); the others
    are run too and reported apart (`all_clips_*`), or scored with --all-clips. To choose
    between snapshots without looking at the held-out clips: --split validation --policy-only.
    """
    from concurrent.futures import ProcessPoolExecutor

    from control.tracker.clips import held_out_clips, motor_demands, user_clips, validation_clips

    if split not in ("held-out", "validation"):
        raise UserError(f"--split {split!r}: use 'held-out' or 'validation'")
    if motions is not None and (split != "held-out" or random_clips is not None):
        raise UserError("--motions scores the clips given: leave out --split and --random-clips")

    if motions is not None:
        if not motions.is_dir():
            raise UserError(f"--motions {motions} is not a directory of .npz clips")
        clips = user_clips(motions, held_out=False) + user_clips(motions, held_out=True)
        if not clips:
            raise UserError(f"no .npz clips in {motions}")
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if split == "validation":
                clips = validation_clips(30 if random_clips is None else random_clips)
            else:
                clips = held_out_clips(45 if random_clips is None else random_clips)
    names = [c.name for c in clips]
    demands = motor_demands(clips)
    rejected = [(c, d) for c, d in zip(clips, demands) if not d.executable]
    scored = {i for i, d in enumerate(demands) if all_clips or d.executable}
    others = "" if all_clips else " (skipped)" if policy_only else " (reported apart)"
    console.print(f"evaluating {len(clips)} {'' if motions else split + ' '}clips with "
                  f"{workers} worker(s); {len(rejected)} ask more than the motors can give"
                  f"{others}")  # fmt: skip
    controllers = ("policy",) if policy_only else ("policy", "baseline")
    jobs = [(i, c.motion, str(checkpoint) if checkpoint else None, seed + i, controllers)
            for i, c in enumerate(clips) if i in scored or not policy_only]  # fmt: skip
    if not jobs:
        raise UserError("none of the clips is within the motors' limits; --all-clips scores them")
    results = []
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=workers) as pool, Progress(console=console) as bar:
        task = bar.add_task("clips", total=len(jobs))
        for r in pool.map(_evaluate_clip, jobs):
            results.append(r)
            bar.advance(task)
    metrics = _summarize([r for r in results if r["index"] in scored], names,
                         with_baseline=not policy_only)  # fmt: skip
    metrics["not_executable_clips"] = len(rejected)
    if not policy_only:
        everything = _summarize(results, names)
        for key in ("clips", "fall_rate", "baseline_fall_rate", "rmse_mean", "baseline_rmse_mean",
                    "push_survival", "baseline_push_survival"):  # fmt: skip
            metrics[f"all_clips_{key}"] = everything[key]
    metrics["not_executable"] = {c.name: {"torque": d.torque, "speed": d.speed}
                                 for c, d in rejected}  # fmt: skip
    metrics["wall_s"] = round(time.time() - t0, 1)
    if per_clip is not None:
        rows = [_clip_row(r, names[r["index"]], r["index"] in scored) for r in results]
        per_clip.write_text(json.dumps(rows, indent=1) + "\n")
    if not json_out:
        where = "user" if motions else split
        table = Table(title=f"Tracking RMSE (rad), {where} clips, nominal physics")
        for col in ("joint", "policy", "policy offset", "baseline", "baseline offset",
                    "paper Table 2"):  # fmt: skip
            table.add_column(col)
        cell = lambda key, name, fmt: (f"{metrics[key][name]:{fmt}}"  # noqa: E731
                                       if key in metrics else "-")  # fmt: skip
        for j, name in enumerate(G1_JOINTS):
            table.add_row(name, cell("rmse_per_joint", name, ".4f"),
                          cell("offset_per_joint", name, "+.4f"),
                          cell("baseline_rmse_per_joint", name, ".4f"),
                          cell("baseline_offset_per_joint", name, "+.4f"),
                          f"{PAPER_TABLE2[j]:.4f}")  # fmt: skip
        Console().print(table)
    print(json.dumps(metrics))


def _evaluate_clip(job) -> dict:
    """Run one clip under every condition of the benchmark (in a worker process)."""
    import torch

    from control.clearance import self_contact
    from control.tracker.envs import Randomization, randomize_model
    from control.rollout import Push, make_controller, rollout
    from control.sim import G1Sim

    torch.set_num_threads(1)
    i, motion, checkpoint, seed, controllers = job
    out = {}
    rng = np.random.default_rng(seed)
    rand = Randomization()
    for cond in ("nominal", "randomized", "push"):
        for ctl_name in controllers:
            sim = G1Sim()
            kwargs = {"checkpoint": checkpoint} if ctl_name == "policy" else {}
            # The controller is built on the nominal model (its inverse dynamics keep that
            # copy); only the simulated robot's physics are randomised afterwards.
            ctl = make_controller(ctl_name, sim, **kwargs)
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
            r = rollout(motion, sim, ctl, push=push)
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


def _nominal_model():
    from control.robot import _compiled, RobotConfig

    return _compiled(RobotConfig())


def _policy_ms(ctl, motion) -> float:
    """Mean wall time of one policy inference (observation + network), batch of one."""
    from control.rollout import MotionReference

    ref = MotionReference.of(motion, ctl.sim.control_dt)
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
    total = lambda field: np.sum([c[field] for c in conds], axis=0)  # noqa: E731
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


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    train.command("tracker")(train_tracker)
    app.command()(track)
    motion_app.command("import-csv")(import_csv)
    app.add_typer(motion_app, name="motion")
    bench.command("tracker")(bench_tracker)
