"""Commands of the motion tokenizer concern: train, reconstruct, benchmark."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from agent.cli.output import print_metrics
from control.errors import UserError
from control.joints import G1_JOINTS

console = Console(stderr=True)
rvq_app = typer.Typer(help="The RVQ-VAE motion tokenizer.", no_args_is_help=True)


def load_motions(paths: list[Path]) -> list:
    """G1Motion clips from .npz / .csv files and directories of them (recursively)."""
    from control.motion import REFERENCE_FPS, G1Motion
    from control.motion.csv_io import load_csv

    out = []
    for p in paths:
        if not p.exists():
            raise UserError(f"motion path not found: {p}")
        files = sorted(p.glob("**/*")) if p.is_dir() else [p]
        for f in files:
            if f.suffix == ".npz":
                out.append(G1Motion.load(f).resample(REFERENCE_FPS))
            elif f.suffix == ".csv":
                out.append(load_csv(f).resample(REFERENCE_FPS))
    return out


def corpus_motions(data: Path, split: str) -> list:
    """The takes of a g1talk corpus directory (see gesture.corpus.dataset) as G1Motion clips."""
    from gesture.corpus import Corpus

    if not (data / "manifest.json").is_file():
        raise UserError(f"{data} is not a g1talk corpus (no manifest.json); "
                        "build one with `g1talk data bootstrap` or `g1talk data prepare`")  # fmt: skip
    return Corpus(data).motions(split)


def _library_motions() -> list:
    from control.motion import REFERENCE_FPS
    from gesture.library import load_library

    return [e.motion.resample(REFERENCE_FPS) for e in load_library()]


def train_rvq_cmd(
    out: Path = typer.Option(Path("runs/rvq/rvq.safetensors"), "-o", "--out",
                             help="Checkpoint to write (resumes if it exists)."),
    data: Path | None = typer.Option(None, help="g1talk corpus directory (training split)."),
    motions: list[Path] = typer.Option([], "--motions", help="More .npz/.csv clips or dirs."),
    g1_moves: Path | None = typer.Option(None, "--g1-moves", envvar="G1TALK_G1_MOVES",
                                         help="G1 Moves directory (default: the bundled copy)."),
    no_g1_moves: bool = typer.Option(False, "--no-g1-moves", help="Train without G1 Moves."),
    library: bool = typer.Option(True, help="Include the built-in gesture library clips."),
    steps: int = typer.Option(6000, help="Optimizer steps (12000 gave no better held-out error)."),
    batch: int = typer.Option(32, help="Windows per step."),
    threads: int = typer.Option(2, help="torch threads."),
    width: int | None = typer.Option(None, help="Channels of the convolutions (speed goes as "
                                     "1/width^2; default: RVQConfig's)."),
    code_dim: int | None = typer.Option(None, help="Dimension of each code."),
    levels: int | None = typer.Option(None, help="Residual quantizer levels (default: "
                                      "RVQConfig's, 12)."),
    real_share: float = typer.Option(0.5, help="Share of training windows drawn from real "
                                     "mocap (G1 Moves and --motions); the rest from the corpus "
                                     "and the library, by length."),
    mirror: bool = typer.Option(True, help="Mirror half the windows left-right."),
    speeds: str = typer.Option("0.75,1.33", help="Comma-separated playback speeds each motion "
                               "is also trained at (time-warped); '' for none."),
    pose_jitter: float = typer.Option(0.05, help="Std (rad) of a random constant offset added "
                                      "to the joints of each training window."),
    seed: int = typer.Option(0, help="Seeds the weights and the window draws."),
    w_vel: float = typer.Option(2.0, "--w-vel", help="Weight of the velocity loss."),
    vel_beta: float = typer.Option(0.05, "--vel-beta", help="Smooth-L1 beta of the velocity "
                                   "loss (small: an L1 term that keeps stillness still)."),
) -> None:
    """Train the RVQ-VAE (resumable; checkpoint, log and loss plot next to OUT)."""
    import torch

    from control.motion.g1_moves import G1MovesSet
    from gesture.models.rvq import RVQConfig
    from gesture.models.rvq_training import RVQTrainConfig, motion_sources, share_weights, train_rvq

    # Options first: a bad one must not wait for all the motion to load.
    if not 0.0 <= real_share <= 1.0:
        raise UserError(f"--real-share must be in [0, 1], got {real_share}")
    try:
        speed_list = tuple(float(x) for x in speeds.split(",") if x.strip())
    except ValueError:
        raise UserError(f"--speeds must be comma-separated numbers, got {speeds!r}") from None
    if not all(math.isfinite(v) and v > 0 for v in speed_list):
        raise UserError(f"--speeds must be > 0, got {speeds!r}")
    if pose_jitter < 0:
        raise UserError(f"--pose-jitter must be >= 0, got {pose_jitter}")
    if vel_beta <= 0 or w_vel < 0:
        raise UserError(f"--vel-beta must be > 0 and --w-vel >= 0, got {vel_beta}, {w_vel}")
    torch.set_num_threads(threads)
    real, scripted, sources = [], [], []
    if data is not None:
        scripted += corpus_motions(data, "train")
        sources.append(f"corpus {data}")
    if not no_g1_moves:
        moves = G1MovesSet.locate(g1_moves)
        real += motion_sources(moves, held_out=False)
        summary = moves.summary()
        sources.append(f"G1 Moves (CC BY 4.0, converted; every fifth file held out; "
                       f"{summary['clips']} files, sha256 {summary['sha256']})")
    if library:
        scripted += _library_motions()
        sources.append("built-in gesture library")
    if motions:
        real += load_motions(motions)
        sources.append("user clips")
    if not real and not scripted:
        raise UserError("no training motion: pass --data, --motions or --g1-moves")
    cfg = RVQTrainConfig(steps=steps, batch=batch, mirror=mirror, speeds=speed_list,
                         pose_jitter=pose_jitter, seed=seed, w_vel=w_vel, vel_beta=vel_beta)
    # Windows never come from clips shorter than one, so they must not count in the shares.
    real = [m for m in real if m.num_frames >= cfg.window]
    scripted = [m for m in scripted if m.num_frames >= cfg.window]
    try:
        clips, weights = share_weights([(real, real_share), (scripted, 1.0 - real_share)])
    except ValueError:
        raise UserError(f"--real-share {real_share:g} leaves no training motion") from None
    real_ids = {id(m) for m in real}
    share = sum(w * m.num_frames for m, w in zip(clips, weights) if id(m) in real_ids)
    sources.append(f"real mocap share {share:.2g}" + (", mirrored half" if mirror else ""))
    minutes = sum(m.duration for m in clips) / 60
    console.print(f"training on {len(clips)} clips, {minutes:.1f} min: {'; '.join(sources)}")
    given = {"width": width, "code_dim": code_dim, "levels": levels}
    model_cfg = RVQConfig(**{k: v for k, v in given.items() if v is not None})
    with Progress(TextColumn("[bold]RVQ-VAE"), BarColumn(), TextColumn("step {task.completed}"
                  "/{task.total}"), TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                  console=console) as bar:  # fmt: skip
        task = bar.add_task("rvq", total=steps, info="")

        def progress(rec):
            bar.update(task, completed=rec["step"],
                       info=f"loss {rec['loss']:.4f} ppl0 {rec['arms_perplexity0']:.0f}")  # fmt: skip

        train_rvq(clips, out, cfg, model_cfg, progress=progress, sources="; ".join(sources),
                  weights=weights)  # fmt: skip
    console.print(f"done: {out}")


def reconstruct(
    motion: Path = typer.Argument(..., help="G1Motion .npz or motion CSV."),
    out: Path = typer.Option(..., "-o", "--out", help="Reconstructed G1Motion .npz."),
    plot: Path | None = typer.Option(None, help="PNG: original vs reconstructed, 6 joints."),
    rvq: Path | None = typer.Option(None, help="Tokenizer checkpoint (default: shipped)."),
    levels: int | None = typer.Option(None, help="Decode with the first N residual levels."),
) -> None:
    """Encode a motion to tokens and decode it back (the paper's Figure 2 with --plot)."""
    from gesture.models.rvq import MotionTokenizer

    model, _ = MotionTokenizer.load(rvq)
    m = load_motions([motion])[0]
    rec = model.reconstruct(m, levels)
    rec.save(out)
    rmse = np.sqrt(((rec.joint_pos - m.joint_pos) ** 2).mean(0))
    console.print(f"{motion.name}: {m.duration:.1f} s, RMSE mean {rmse.mean():.4f} rad -> {out}")
    if plot is not None:
        plot_reconstruction(m, rec, plot)
        console.print(f"plot -> {plot}")


def plot_reconstruction(orig, rec, path: Path, joints: tuple[int, ...] | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = joints or (15, 16, 18, 22, 23, 25)  # both arms' shoulder pitch/roll and elbow
    fig, axes = plt.subplots(len(joints), 1, figsize=(10, 1.6 * len(joints)), sharex=True)
    for ax, j in zip(axes, joints):
        ax.plot(orig.times, orig.joint_pos[:, j], "b-", lw=1.2, label="original")
        ax.plot(rec.times, rec.joint_pos[:, j], "r--", lw=1.2, label="reconstructed")
        ax.set_ylabel(G1_JOINTS[j].replace("_", " "), fontsize=7)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("RVQ-VAE: original vs reconstructed G1 motion")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def bench_rvq(
    json_out: bool = typer.Option(False, "--json", help="Only the JSON line (no listing on stderr)."),
    data: Path | None = typer.Option(None, help="Corpus directory (its test split)."),
    motions: list[Path] = typer.Option([], "--motions", help="Clips or dirs to evaluate."),
    rvq: Path | None = typer.Option(None, help="Tokenizer checkpoint (default: shipped)."),
    g1_moves: Path | None = typer.Option(None, "--g1-moves", envvar="G1TALK_G1_MOVES",
                                         help="G1 Moves directory for the default split "
                                         "(default: the bundled copy)."),
) -> None:
    """Held-out reconstruction error, code usage and speed of the tokenizer."""
    import torch

    from control.motion.g1_moves import G1MovesSet
    from gesture.models.rvq import MotionTokenizer
    from gesture.models.rvq_training import evaluate, motion_sources

    torch.set_num_threads(1)
    model, meta = MotionTokenizer.load(rvq)
    moves = None
    if motions:
        clips = load_motions(motions)
    elif data is not None:
        clips = corpus_motions(data, "test")
    else:
        moves = G1MovesSet.locate(g1_moves)
        clips = motion_sources(moves, held_out=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = evaluate(model, clips)
    if moves is not None:
        metrics["g1_moves"] = moves.summary()
    metrics["checkpoint_step"] = meta.get("step")
    print_metrics(console, metrics, json_out, skip=("rmse_per_joint", "rmse_per_clip"))


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    train.command("rvq")(train_rvq_cmd)
    rvq_app.command("reconstruct")(reconstruct)
    app.add_typer(rvq_app, name="rvq")
    bench.command("rvq")(bench_rvq)
