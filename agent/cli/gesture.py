"""Commands of the gesture-synthesis concern: `gesture` and `bench sync`.

`g1talk gesture "text" -o OUT.rrd` speaks the text with piper, synthesizes the reference motion
phrase by phrase (retrieval + Motion-GPT beats + latent fusion) and records it kinematically
(no physics) with the audio, the words and the gesture events; `--npz` also saves the motion.

`g1talk bench sync --json` synthesizes 30 turns (pairs of the shipped labelled retrieval
sentences, seeded) and measures, for every semantic gesture placed, how far its stroke really is
from the anchor word's prominent syllable (`WordProminence.peak_time`: the stressed vowel's
energy/pitch peak). "Really" means found in the fused motion: the clip is slid over the decoded
arms and the best-matching shift is added to the planned stroke (`gesture.fusion.stroke_lag`).

    turns, gestures       turns synthesized, semantic gestures placed in them
    offset_ms_mean/_p95   |found stroke - prominent syllable| in ms
    signed_offset_ms_mean found - syllable (negative: the stroke leads)
    stroke_rmse_mean      rad, fused arms vs the clip over its stroke (how much of the gesture
                          survives the blend)
    latent_share          fraction of gestures blended in the latent (the rest: motion space)
    max_joint_speed       rad/s over all synthesized frames
    synth_rtf             seconds of speech synthesized into motion per wall second
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from agent.cli.output import print_metrics

console = Console(stderr=True)

_LIBRARY_HELP = "Gesture library directory (default: the built-in G1 library)."


def _synthesizer(library: Path | None, beats: bool, seed: int, floor: float = 0.0,
                 peak: float = 1.0):  # fmt: skip
    from dataclasses import replace

    from gesture.fusion import FusionConfig
    from gesture.library.model import load_library
    from gesture.synthesize import GestureSynthesizer, SynthesisConfig

    lib = load_library(library) if library else None
    cfg = SynthesisConfig(fusion=replace(FusionConfig(), floor=floor, peak=peak))
    return GestureSynthesizer(lib, seed=seed, beats=beats, config=cfg)


def record_kinematic(out: Path, motion, utterance, events, title: str, speech_start: float = 0.0
                     ) -> Path:  # fmt: skip
    """A recording of a reference motion played kinematically, with its speech and events
    (the speech starting `speech_start` seconds into the motion)."""
    import mujoco

    from agent.media.rrd_writer import Recorder
    from control.robot import RobotConfig, load_model

    model = load_model(RobotConfig())
    data = mujoco.MjData(model)
    qpos = motion.qpos()
    with Recorder(out, model, ghost=False) as rec:
        rec.log_event(0.0, title, kind="gesture_turn")
        t0 = speech_start
        rec.log_audio(t0, utterance.audio, utterance.sample_rate)
        for w in utterance.words:
            rec.log_word(t0 + w.start, w.text)
        for e in events:
            rec.log_event(t0 + e.stroke, f"{e.label} on '{e.anchor_word}' ({e.start:.2f}-"
                          f"{e.end:.2f} s)", kind="gesture")  # fmt: skip
        for i, t in enumerate(motion.times):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            rec.log_frame(float(t), data, qpos[i])
    return out


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    @app.command("gesture")
    def gesture_cmd(
        text: str = typer.Argument(..., help="What the robot says."),
        out: Path = typer.Option(..., "-o", "--out", help="Recording to write (.rrd)."),
        npz: Path | None = typer.Option(None, "--npz", help="Also save the motion (.npz)."),
        voice: str | None = typer.Option(None, "--voice", help="piper .onnx voice."),
        library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
        beats: bool = typer.Option(True, "--beats/--no-beats",
                                   help="Motion-GPT beat gestures under the semantic ones."),
        seed: int = typer.Option(0, "--seed"),
    ) -> None:
        """Speak TEXT, synthesize its gestures and record the kinematic motion (.rrd)."""
        import torch

        from agent.speech.tts import assemble, get_tts
        from gesture.synthesize import concat_motions

        torch.set_num_threads(1)
        if out.suffix != ".rrd":
            raise typer.BadParameter("the recording must end in .rrd", param_hint="--out")
        synth = _synthesizer(library, beats, seed)
        tts = get_tts(voice)
        turn = synth.turn()
        chunks, pieces, lead_in = [], [], 0.0
        for chunk in tts.stream(text):
            chunks.append(chunk)
            piece = turn.add(chunk)
            lead_in = lead_in or piece.lead_in
            pieces.append(piece.motion)
        pieces.append(turn.finish().motion)
        motion = concat_motions(pieces)
        utterance = assemble(chunks, tts.sample_rate)
        record_kinematic(out, motion, utterance, turn.events, f"gesture: {utterance.text}",
                         speech_start=lead_in)  # fmt: skip
        if npz:
            motion.save(npz)
        table = Table(title=f"{len(turn.events)} gesture(s), {motion.duration:.1f} s of motion")
        for col in ("label", "anchor word", "start", "stroke", "end", "blend"):
            table.add_column(col)
        for e in turn.events:
            table.add_row(e.label, e.anchor_word, f"{e.start:.2f}", f"{e.stroke:.2f}",
                          f"{e.end:.2f}", e.blend)  # fmt: skip
        console.print(table)
        console.print(f"wrote {out}" + (f" and {npz}" if npz else ""))

    @bench.command("sync")
    def bench_sync(
        turns: int = typer.Option(30, "--turns"),
        library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
        beats: bool = typer.Option(True, "--beats/--no-beats"),
        floor: float = typer.Option(0.0, "--floor", help="Fusion weight at prep start/retract end."),
        peak: float = typer.Option(1.0, "--peak", help="Fusion weight through the stroke."),
        seed: int = typer.Option(0, "--seed"),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON metrics line."),
    ) -> None:
        """Stroke timing against the anchor words' prominent syllables over synthesized turns."""
        print_metrics(console, run_sync_bench(turns, library, beats, floor, peak, seed), as_json)


def sync_turn_texts(n: int, seed: int = 0) -> list[str]:
    """n turns of two labelled sentences each from the shipped retrieval set."""
    from gesture.retrieval.retriever import load_cases

    cases = [c.text for c in load_cases() if c.label]
    rng = random.Random(seed)
    return [" ".join(rng.sample(cases, 2)) for _ in range(n)]


def run_sync_bench(turns: int, library: Path | None, beats: bool, floor: float, peak: float,
                   seed: int) -> dict:  # fmt: skip
    import torch

    from agent.speech.tts import get_tts
    from control.joints import ARM_JOINTS
    from gesture.fusion import stroke_lag
    from gesture.synthesize import concat_motions

    torch.set_num_threads(1)
    synth = _synthesizer(library, beats, seed, floor, peak)
    tts = get_tts()
    offsets, signed, rmses, modes, speeds = [], [], [], [], []
    speech_s, synth_s = 0.0, 0.0
    from rich.progress import track

    for text in track(sync_turn_texts(turns, seed), description="sync turns", console=console):
        chunks = list(tts.stream(text))
        turn = synth.turn()
        t0 = time.perf_counter()
        pieces = [turn.add(c).motion for c in chunks]
        pieces.append(turn.finish().motion)
        synth_s += time.perf_counter() - t0
        speech_s += chunks[-1].end
        m = concat_motions(pieces)
        arms = m.joint_pos[:, list(ARM_JOINTS)]
        first = turn.first_frame  # placements are in the turn's internal time
        speeds.append(float(np.abs(np.diff(m.joint_pos, axis=0)).max() * m.fps))
        for p, e in zip(turn.placements, turn.events):
            found = p.stroke + stroke_lag(arms, first, p)
            signed.append(1000 * (found - p.anchor_time))
            offsets.append(abs(signed[-1]))
            modes.append(e.blend)
            ph = p.entry.phases
            t = m.times + first / m.fps
            stroke = (t >= p.turn_time(ph.stroke_start)) & (t <= p.turn_time(ph.stroke_end))
            if stroke.any():
                clip = p.clip_joints(t[stroke])[:, list(ARM_JOINTS)]
                rmses.append(float(np.sqrt(np.mean((arms[stroke] - clip) ** 2))))
    off = np.array(offsets) if offsets else np.zeros(1)
    return {
        "turns": turns,
        "gestures": len(offsets),
        "offset_ms_mean": round(float(off.mean()), 1),
        "offset_ms_p95": round(float(np.percentile(off, 95)), 1),
        "signed_offset_ms_mean": round(float(np.mean(signed)) if signed else 0.0, 1),
        "stroke_rmse_mean": round(float(np.mean(rmses)) if rmses else 0.0, 4),
        "latent_share": round(modes.count("latent") / max(len(modes), 1), 3),
        "max_joint_speed": round(max(speeds), 2),
        "synth_rtf": round(speech_s / max(synth_s, 1e-9), 2),
        "beats": synth.beats,
        "fusion": {"floor": floor, "peak": peak},
    }
