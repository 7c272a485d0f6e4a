"""Commands of the gesture-synthesis concern: `gesture` and `bench sync`.

`g1talk gesture "text" -o OUT.rrd` speaks the text with piper, synthesizes the reference motion
phrase by phrase (retrieval + Motion-GPT beats + latent fusion) and records it kinematically
(no physics) with the audio, the words and the gesture events; `--npz` also saves the motion.
`g1talk bench sync` runs the stroke-timing benchmark of `gesture.sync_bench`.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from agent.cli.output import print_metrics

console = Console(stderr=True)

_LIBRARY_HELP = "Gesture library directory (default: the built-in G1 library)."


def _synthesizer(library: Path | None, beats: bool, seed: int):
    from gesture.library import load_library
    from gesture.synthesize import GestureSynthesizer

    lib = load_library(library) if library else None
    return GestureSynthesizer(lib, seed=seed, beats=beats)


def record_kinematic(out: Path, motion, utterance, events, title: str, speech_start: float = 0.0
                     ) -> Path:  # fmt: skip
    """A recording of a reference motion played kinematically, with its speech and events
    (the speech starting `speech_start` seconds into the motion)."""
    import mujoco

    from agent.media import Recorder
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
        seed: int = typer.Option(0, "--seed", help="Seeds the Motion-GPT beats."),
    ) -> None:
        """Speak TEXT, synthesize its gestures and record the kinematic motion (.rrd)."""
        import torch

        from agent.speech import assemble, get_tts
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
        turns: int = typer.Option(30, "--turns", help="Turns to synthesize."),
        library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
        beats: bool = typer.Option(True, "--beats/--no-beats", help="Motion-GPT beat gestures."),
        floor: float = typer.Option(0.0, "--floor", help="Fusion weight at prep start/retract end."),
        peak: float = typer.Option(1.0, "--peak", help="Fusion weight through the stroke."),
        seed: int = typer.Option(0, "--seed", help="Seeds the turn texts and the beats."),
        as_json: bool = typer.Option(False, "--json", help="Print the JSON metrics line."),
        plot: Path | None = typer.Option(None, "--plot", help="Also draw the stroke-offset "
                                         "histogram (PNG)."),
    ) -> None:
        """Stroke timing against the anchor words' prominent syllables over synthesized turns."""
        from rich.progress import track

        from agent.speech.tts import get_tts
        from gesture.sync_bench import SyncBenchConfig, run_sync_bench

        config = SyncBenchConfig(turns, library, beats, floor, peak, seed)
        result = run_sync_bench(config, get_tts().stream, lambda texts: track(
            texts, description="sync turns", console=console))
        if plot is not None:
            from gesture.sync_bench import plot_stroke_offsets

            path = plot_stroke_offsets(result.signed_offsets_ms, result.metrics, plot)
            console.print(f"plot -> {path}")
        print_metrics(console, result.metrics, as_json)
