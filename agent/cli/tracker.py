"""Commands of the MotionTracker concern: train, track, benchmark, and CSV motion import."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from control.joints import G1_JOINTS

console = Console(stderr=True)
motion_app = typer.Typer(help="Motion file utilities.", no_args_is_help=True)


def train_tracker(
    out: Path = typer.Option(Path("runs/tracker/tracker.safetensors"), "-o", "--out",
                             help="Checkpoint to write (resumes if it exists)."),  # fmt: skip
    samples: float = typer.Option(20e6, help="Total environment samples to train for."),
    envs: int = typer.Option(256, help="Parallel environments."),
    random_clips: int = typer.Option(200, help="Procedural random gestures to train on."),
    g1_moves: Path | None = typer.Option(None, "--g1-moves", envvar="G1TALK_G1_MOVES",
                                         help="G1 Moves directory (default: the bundled copy)."),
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
    state: str = typer.Option("privileged", help="What the policy reads: privileged (the "
                              "simulator's truth) or estimated (IMU and leg kinematics, as on "
                              "the robot). To fine-tune, copy a checkpoint to -o and give "
                              "--samples beyond its count."),
) -> None:
    """Train the MotionTracker with PPO (background-friendly: checkpoints every 5 minutes)."""
    from control.motion.g1_moves import G1MovesSet
    from control.tracker.clips import training_clips
    from control.tracker.trainer import TrainConfig, Trainer, policy_to_train
    from gesture.library import load_library

    from control.estimation import STATES

    if state not in STATES:
        raise typer.BadParameter(f"--state must be one of {', '.join(STATES)}, not {state!r}")
    policy = policy_to_train(out, symmetric=symmetric, arm_alpha_max=arm_alpha)
    cfg = TrainConfig(num_envs=envs, total_samples=int(samples), n_random_clips=random_clips,
                      threads=threads, policy=policy, state=state)  # fmt: skip
    library = {entry.name: entry.motion for entry in load_library()}
    moves = G1MovesSet.locate(g1_moves)
    clip_set = training_clips(random_clips, moves, tuple(clips), library)
    data = {"g1_moves": moves.summary(), "library_clips": len(library),
            "user_dirs": [str(d) for d in clips]}  # fmt: skip
    console.print(f"training on {len(clip_set)} clips the motors can execute -> {out}")
    trainer = Trainer(cfg, out, clips=clip_set, log=console.print, data=data)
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
    clearance: bool = typer.Option(True, "--clearance/--no-clearance",
                                   help="Keep the hands clear of the body (shoulders roll out "
                                   "where the motion drives a hand into it)."),
) -> None:
    """Execute a motion with the MotionTracker (or a baseline) and record it."""
    from agent.media import ReplayOptions, replay_to_recording
    from control.clearance import self_contact
    from control.motion import G1Motion
    from control.rollout import Push

    m = G1Motion.load(motion)
    p = Push(np.array([0.0, push, 0.0]), start=m.duration / 2) if push else None
    opts = ReplayOptions(controller=controller, push=p, checkpoint=checkpoint,
                         clearance=clearance)  # fmt: skip
    with console.status(f"tracking {m.duration:.1f} s with the {controller} controller"):
        result = replay_to_recording(m, out, opts)
    state = f"[red]fell[/] at {result.fall_time:.2f} s" if result.fell else "[green]stayed up[/]"
    rmse = result.joint_rmse
    console.print(f"{motion.name}: robot {state}; joint RMSE mean {rmse.mean():.4f} rad, arms "
                  f"{rmse[15:].mean():.4f} -> {out}")  # fmt: skip
    hit = self_contact(m)
    if hit is not None:
        console.print(f"note: the reference puts {hit.bodies[0]} and {hit.bodies[1]} "
                      f"{1e3 * hit.depth:.0f} mm into each other at {hit.time:.2f} s; "
                      + ("the controller kept the hands clear" if clearance else
                         "there the simulated robot collides with itself"))  # fmt: skip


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
    json_out: bool = typer.Option(False, "--json", help="Print only the JSON line."),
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
    seed: int = typer.Option(0, help="Seed of the randomized physics and the pushes."),
    g1_moves: Path | None = typer.Option(None, "--g1-moves", envvar="G1TALK_G1_MOVES",
                                         help="G1 Moves directory (default: the bundled copy)."),
    plot: Path | None = typer.Option(None, "--plot", help="Also draw per-joint RMSE beside the "
                                     "paper's Table 2 and the falls per clip (PNG)."),
    state: str = typer.Option("estimated", help="What the controllers read: 'estimated' (IMU, "
                              "encoders and the state estimator, as on the robot) or "
                              "'privileged' (the simulator's true base state)."),
    clearance: bool = typer.Option(True, "--clearance/--no-clearance",
                                   help="Controllers keep the hands clear of the body, as "
                                   "deployed (errors against the clip as given)."),
) -> None:
    """Policy vs baseline on held-out clips: nominal, randomized physics, and a 40 N push.

    Scored on the clips the G1's motors can execute (control.tracker.clips.motor_demand); the
    others are run too and reported apart (`all_clips_*`), or scored with --all-clips. To choose
    between snapshots without looking at the held-out clips: --split validation --policy-only.
    """
    # Heavy imports (torch, mujoco) wait for the command that needs them: --help stays fast.
    from control.motion.g1_moves import G1MovesSet
    from control.tracker.bench import TrackerBenchConfig, benchmark_clips, run_tracker_bench

    moves = G1MovesSet.locate(g1_moves) if motions is None else None
    clips = benchmark_clips(split, random_clips, motions, moves)
    config = TrackerBenchConfig(checkpoint=checkpoint, workers=workers, seed=seed,
                                policy_only=policy_only, all_clips=all_clips,
                                state=state, clearance=clearance)  # fmt: skip
    with Progress(console=console) as bar:
        task = bar.add_task("clips", total=None)
        result = run_tracker_bench(clips, config, report=console.print,
                                   advance=lambda total: bar.update(task, total=total, advance=1))
    metrics = result.metrics
    if moves is not None:
        metrics["g1_moves"] = moves.summary()
    if per_clip is not None:
        per_clip.write_text(json.dumps(result.per_clip, indent=1) + "\n")
    if plot is not None:
        from control.tracker.bench_plot import plot_tracker_bench

        console.print(f"plot -> {plot_tracker_bench(result, plot)}")
    if not json_out:
        console.print(_rmse_table(metrics, "user" if motions else split))
    print(json.dumps(metrics))


def _rmse_table(metrics: dict, where: str) -> Table:
    """Per-joint RMSE and signed offset of both controllers beside the paper's Table 2."""
    from control.tracker.bench import PAPER_TABLE2

    table = Table(title=f"Tracking RMSE (rad), {where} clips, nominal physics")
    for col in ("joint", "policy", "policy offset", "baseline", "baseline offset",
                "paper Table 2"):  # fmt: skip
        table.add_column(col)

    def cell(key: str, name: str, fmt: str) -> str:
        return f"{metrics[key][name]:{fmt}}" if key in metrics else "-"

    for j, name in enumerate(G1_JOINTS):
        table.add_row(name, cell("rmse_per_joint", name, ".4f"),
                      cell("offset_per_joint", name, "+.4f"),
                      cell("baseline_rmse_per_joint", name, ".4f"),
                      cell("baseline_offset_per_joint", name, "+.4f"),
                      f"{PAPER_TABLE2[j]:.4f}")  # fmt: skip
    return table


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    train.command("tracker")(train_tracker)
    app.command()(track)
    motion_app.command("import-csv")(import_csv)
    app.add_typer(motion_app, name="motion")
    bench.command("tracker")(bench_tracker)
