"""Commands of the Motion-GPT concern: train it, gestures from a WAV, benchmark."""

from __future__ import annotations

import time
import warnings
from dataclasses import asdict
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from agent.cli.output import print_metrics
from control.errors import UserError

console = Console(stderr=True)


def _corpus(data: Path):
    from gesture.corpus import Corpus

    corpus = Corpus(data)
    if not corpus.compatible_features:
        raise UserError(f"{data} has another audio feature layout than this g1talk; rebuild it")
    return corpus


def train_gpt_cmd(
    data: Path = typer.Option(..., help="g1talk corpus directory (train/validation splits)."),
    out: Path = typer.Option(Path("runs/gpt/motion_gpt.safetensors"), "-o", "--out",
                             help="Checkpoint to write (resumes if it exists)."),
    rvq: Path | None = typer.Option(None, help="Tokenizer checkpoint (default: shipped)."),
    steps: int = typer.Option(2600, help="Optimizer steps."),
    batch: int = typer.Option(24, help="Windows per step."),
    lr: float = typer.Option(5e-4, help="Peak learning rate (cosine decay to a tenth)."),
    minutes: float = typer.Option(0.0, help="Stop (and save) after this many minutes; 0: no limit."),
    threads: int = typer.Option(1, help="torch threads."),
    cache: Path = typer.Option(Path("runs/gpt_cache"), help="Token cache (keyed by RVQ+corpus)."),
    levels: int = typer.Option(6, help="Residual levels it predicts (the tokenizer's first N; "
                               "finer levels of a deeper tokenizer are left out)."),
    init: Path | None = typer.Option(None, help="Start from this checkpoint's weights (a "
                                     "fine-tune with a fresh schedule)."),
    sampled_share: float = typer.Option(0.0, help="Scheduled sampling: share of previous-step "
                                        "inputs replaced by the model's own samples."),
    sampled_ramp: int = typer.Option(0, help="Steps over which that share rises from 0."),
    sampled_passes: int = typer.Option(2, help="Sampling passes per step (each samples from "
                                       "the inputs the previous one mixed)."),
    audio_dropout: float = typer.Option(0.0, help="Share of windows trained without their "
                                        "audio (for classifier-free guidance)."),
    energy_tau: float = typer.Option(0.0, help="> 0: the model also reads the voice's loudness "
                                     "averaged over about this many seconds."),
    lookahead: int = typer.Option(3, min=0, help="Token steps (80 ms) of future audio a step "
                                  "hears."),
) -> None:
    """Train the Motion-GPT (resumable; checkpoint, best, log and loss plot next to OUT)."""
    import torch

    from gesture.models.gpt_training import GPTTrainConfig, tokenize_corpus, train_gpt
    from gesture.models.motion_gpt import GPTConfig
    from gesture.models.rvq import MotionTokenizer

    torch.set_num_threads(threads)
    corpus = _corpus(data)
    tok, tok_meta = MotionTokenizer.load(rvq)
    if not 1 <= levels <= tok.cfg.levels:
        raise UserError(f"--levels must be 1..{tok.cfg.levels} (the tokenizer's), got {levels}")
    model_cfg = GPTConfig(levels=levels, energy_tau_s=energy_tau, lookahead=lookahead)
    console.print(f"tokenizing {corpus} (cached in {cache}) ...")
    tokens = tokenize_corpus(corpus, tok, model_cfg, cache)
    train_steps = tokens.splits["train"].steps
    console.print(f"{train_steps} training token steps ({train_steps * 0.08 / 60:.1f} min), "
                  f"RVQ-VAE {tokens.rvq_hash} (step {tok_meta.get('step')})")  # fmt: skip
    if init is not None and not init.is_file():
        raise UserError(f"--init {init}: no such checkpoint")
    if not 0.0 <= sampled_share <= 1.0:
        raise UserError(f"--sampled-share must be within 0..1, got {sampled_share}")
    cfg = GPTTrainConfig(steps=steps, batch=batch, lr=lr, max_minutes=minutes,
                         sampled_share=sampled_share, sampled_ramp=sampled_ramp,
                         sampled_passes=sampled_passes, init=str(init) if init else "",
                         audio_dropout=audio_dropout)  # fmt: skip
    with Progress(TextColumn("[bold]Motion-GPT"), BarColumn(), TextColumn("step {task.completed}"
                  "/{task.total}"), TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                  console=console) as bar:  # fmt: skip
        task = bar.add_task("gpt", total=steps, info="")
        last_val = [float("nan")]

        def progress(rec):
            last_val[0] = rec.get("val_loss", last_val[0])
            bar.update(task, completed=rec["step"],
                       info=f"loss {rec['loss']:.3f} val {last_val[0]:.3f}")  # fmt: skip

        train_gpt(tokens, out, tok_meta, cfg, model_cfg, progress=progress,
                  sources=f"corpus {data} ({corpus.kind}, {corpus.data_hash[:16]})")  # fmt: skip
    console.print(f"done: {out} (best validation: {out.with_suffix('.best.safetensors')})")


def gesture_from_audio(
    wav: Path = typer.Argument(..., help="Speech audio (.wav)."),
    out: Path = typer.Option(..., "-o", "--out", help="Generated G1Motion .npz."),
    rrd: Path | None = typer.Option(None, "--rrd", help="Also write a rerun recording."),
    gpt: Path | None = typer.Option(None, help="Motion-GPT checkpoint (default: shipped)."),
    rvq: Path | None = typer.Option(None, help="Tokenizer checkpoint (default: shipped)."),
    seed: int = typer.Option(0, help="Sampling seed."),
    temperature: float | None = typer.Option(None, help="Sampling temperature (default: the "
                                             "synthesizer's)."),
    top_k: int | None = typer.Option(None, "--top-k", help="Sample among the k likeliest codes "
                                     "(default: the synthesizer's)."),
    rest: bool = typer.Option(True, "--rest/--no-rest", help="Render the arms at rest where "
                              "they decode near home, as the synthesizer does."),
) -> None:
    """Audio-driven beat gestures for a WAV file: Motion-GPT tokens decoded to a G1 motion."""
    import torch

    from control.joints import home_pose
    from gesture.audio_features import extract_file
    from gesture.models.arm_rest import ArmRest
    from gesture.models.motion_gpt import BeatGenerator
    from gesture.models.rvq import MotionTokenizer
    from gesture.synthesize import SynthesisConfig

    torch.set_num_threads(1)
    if not wav.is_file():
        raise UserError(f"audio file not found: {wav}")
    tok = MotionTokenizer.load(rvq)[0] if rvq else None
    gen = BeatGenerator.load(gpt, tok)
    feats = extract_file(wav)
    t0 = time.perf_counter()
    defaults = SynthesisConfig()  # sampled and rendered as the synthesizer does it
    codes = gen.stream(seed, defaults.temperature if temperature is None else temperature,
                       defaults.top_k if top_k is None else top_k).generate(feats.features)
    motion = gen.tokenizer.decode(codes, frames=feats.num_frames)
    if rest and defaults.rest is not None:
        motion.joint_pos = ArmRest(home_pose(), defaults.rest, seed).apply(motion.joint_pos)
    wall = time.perf_counter() - t0
    motion.source = f"motion-gpt:{wav.name}"
    motion.save(out)
    np.savez(out.with_suffix(".codes.npz"), **codes)
    console.print(f"{wav.name}: {motion.duration:.1f} s of motion in {wall:.2f} s -> {out}")
    if rrd is not None:
        _record(rrd, motion, wav, feats)
        console.print(f"recording -> {rrd}")


def _record(path: Path, motion, wav: Path, feats) -> None:
    """The generated reference on the robot model, with the audio and its onsets as events."""
    import mujoco

    from agent.media import Recorder
    from control.robot import load_model
    from gesture.audio_features import SAMPLE_RATE, load_wav

    model = load_model()
    data = mujoco.MjData(model)
    qpos = motion.qpos()
    with Recorder(path, model, ghost=False) as rec:
        rec.log_audio(0.0, load_wav(wav), SAMPLE_RATE)
        rec.log_event(0.0, f"Motion-GPT beat gestures for {wav.name}", kind="gesture")
        for k, t in enumerate(motion.times):
            data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(model, data)
            rec.log_frame(float(t), data)
        for t in feats.onset_times:
            rec.log_event(float(t), "onset", kind="audio")


# The paper's Table 1 (gesture generation RMSE per joint), for the side-by-side print.
PAPER_TABLE1 = {
    "left_hip_pitch": 0.029306, "left_hip_roll": 0.014403, "left_hip_yaw": 0.183834,
    "left_knee": 0.034635, "left_ankle_pitch": 0.019814, "left_ankle_roll": 0.011305,
    "right_hip_pitch": 0.020059, "right_hip_roll": 0.013712, "right_hip_yaw": 0.176344,
    "right_knee": 0.038665, "right_ankle_pitch": 0.017804, "right_ankle_roll": 0.009490,
    "waist_yaw": 0.034864, "waist_roll": 0.026776, "waist_pitch": 0.020413,
    "left_shoulder_pitch": 0.078946, "left_shoulder_roll": 0.044724,
    "left_shoulder_yaw": 0.159468, "left_elbow": 0.183838, "left_wrist_roll": 0.200901,
    "left_wrist_pitch": 0.081273, "left_wrist_yaw": 0.169707,
    "right_shoulder_pitch": 0.064324, "right_shoulder_roll": 0.040821,
    "right_shoulder_yaw": 0.159764, "right_elbow": 0.196378, "right_wrist_roll": 0.226248,
    "right_wrist_pitch": 0.086990, "right_wrist_yaw": 0.180439,
}  # fmt: skip


def bench_gpt(
    json_out: bool = typer.Option(False, "--json", help="Only the JSON line (no listing on stderr)."),
    data: Path | None = typer.Option(None, envvar="G1TALK_CORPUS",
                                     help="Corpus directory (its test split)."),  # fmt: skip
    gpt: Path | None = typer.Option(None, help="Motion-GPT checkpoint (default: shipped)."),
    rvq: Path | None = typer.Option(None, help="Tokenizer checkpoint (default: shipped)."),
    split: str = typer.Option("test", help="Corpus split to score."),
    seed: int = typer.Option(0, help="First sampling seed."),
    seeds: int = typer.Option(1, min=1, help="Sampling seeds to average over (seed, "
                              "seed+1000, ...); FGD varies from one to the next."),
    rest: bool = typer.Option(True, "--rest/--no-rest", help="Render the arms at rest where "
                              "they decode near home, as the synthesizer does."),
    temperature: str | None = typer.Option(None, help="Sampling temperature, or one per level "
                                           "(T0,T1,...; the last repeated); default: the "
                                           "synthesizer's."),
    guidance: float | None = typer.Option(None, help="Classifier-free guidance on the audio "
                                          "(1: none); default: the synthesizer's."),
) -> None:
    """Held-out FGD, Beat Consistency, Diversity, per-joint RMSE and speed of the Motion-GPT."""
    import torch

    from gesture.models.metrics import evaluate_over_seeds, fgd_resampled_ground_truth
    from gesture.models.motion_gpt import BeatGenerator
    from gesture.models.rvq import MotionTokenizer
    from gesture.synthesize import SynthesisConfig

    defaults = SynthesisConfig()  # sampled and rendered as the synthesizer does it
    rest_config = defaults.rest
    temps = defaults.temperature if temperature is None else _temperatures(temperature)
    guide = defaults.guidance if guidance is None else guidance
    torch.set_num_threads(1)
    if data is None:
        raise UserError("no corpus: pass --data DIR (made by `g1talk data bootstrap`) "
                        "or set G1TALK_CORPUS")  # fmt: skip
    if not data.is_dir():
        raise UserError(f"corpus directory not found: {data} (pass --data)")
    corpus = _corpus(data)
    tok = MotionTokenizer.load(rvq)[0] if rvq else None
    gen = BeatGenerator.load(gpt, tok)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metrics = evaluate_over_seeds(gen, corpus, split,
                                      tuple(seed + 1000 * i for i in range(seeds)),
                                      rest_config if rest else None, temps, guide)
        if corpus.kind == "bootstrap":
            metrics["fgd_resampled_gt"] = fgd_resampled_ground_truth(gen.tokenizer, corpus, split)
    metrics["checkpoint_step"] = gen.meta.get("step")
    metrics["temperature"] = temps
    metrics["guidance"] = guide
    metrics["rest"] = asdict(rest_config) if rest and rest_config else None
    table = Table("joint", "RMSE (rad)", "paper Table 1", title="per-joint RMSE vs the paper")
    for name, v in metrics["rmse_per_joint"].items():
        table.add_row(name, f"{v:.4f}", f"{PAPER_TABLE1.get(name, float('nan')):.4f}")
    console.print(table)  # stderr: the JSON stays the last stdout line
    print_metrics(console, metrics, json_out, skip=("rmse_per_joint",))


def _temperatures(text: str) -> float | tuple[float, ...]:
    """--temperature: one number, or one per level separated by commas."""
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"--temperature {text!r}: a number or T0,T1,...") from None
    if any(v < 0 for v in values):
        raise typer.BadParameter(f"--temperature {text!r}: temperatures are >= 0")
    return values[0] if len(values) == 1 else values


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    train.command("gpt")(train_gpt_cmd)
    app.command("gesture-from-audio")(gesture_from_audio)
    bench.command("gpt")(bench_gpt)
