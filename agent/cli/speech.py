"""Commands of the speech concern: speak, features, and the tts benchmark."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from agent.cli.output import print_metrics
from agent.speech import (
    TTS,
    Player,
    Word,
    assemble,
)
from control.errors import UserError

console = Console(stderr=True)



class SpeechCommandError(UserError):
    """A bad path or word file given to a speech command."""


def _check_out(path: Path, flag: str) -> None:
    parent = path.expanduser().resolve().parent
    if not parent.is_dir():
        raise SpeechCommandError(f"{flag} {path}: folder {parent} does not exist")


def words_json_path(wav: Path) -> Path:
    """Where `speak` puts the word timings of OUT.wav: OUT.words.json."""
    return wav.with_suffix(".words.json")


def _load_words(path: Path) -> list:
    try:
        rows = json.loads(path.read_text())
        words = [
            Word(
                str(r["text"]),
                float(r["start"]),
                float(r["end"]),
                float(r.get("stress_time", 0.5 * (float(r["start"]) + float(r["end"])))),
                int(r.get("stress", 0)),
                bool(r.get("aligned", True)),
            )
            for r in (rows["words"] if isinstance(rows, dict) else rows)
        ]
    except FileNotFoundError:
        raise SpeechCommandError(f"--words {path}: file not found") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise SpeechCommandError(
            f"--words {path}: not a word timing file ({exc}); expected what `g1talk speak -o` "
            "writes: [{{text, start, end, ...}}]"
        ) from None
    return words


def _word_table(words, prominence) -> Table:
    table = Table(title="word timings")
    for col, justify in (
        ("#", "right"),
        ("word", "left"),
        ("start s", "right"),
        ("end s", "right"),
        ("stress s", "right"),
        ("stress", "center"),
        ("prominence", "right"),
    ):
        table.add_column(col, justify=justify)  # fmt: skip
    for k, (w, p) in enumerate(zip(words, prominence)):
        mark = {2: "ˈ", 1: "ˌ"}.get(w.stress, "")
        score = f"[bold green]{p.score:.2f}[/]" if p.prominent else f"{p.score:.2f}"
        table.add_row(str(k + 1), w.text, f"{w.start:.3f}", f"{w.end:.3f}",
                      f"{w.stress_time:.3f}", mark, score)  # fmt: skip
    return table


def speak(
    text: str = typer.Argument(..., help="What the robot says."),
    out: Path | None = typer.Option(None, "-o", "--out", help="WAV file to write (16-bit mono)."),
    words: bool = typer.Option(False, "--words", help="Print a table of word timings."),
    voice: Path | None = typer.Option(None, "--voice", help="Other piper .onnx voice."),
    mute: bool = typer.Option(False, "--mute", help="Do not play the audio."),
) -> None:
    """Say TEXT with piper: play it, write OUT.wav and OUT.words.json, show word timings."""
    if out is not None:
        _check_out(out, "-o")
    with console.status("loading voice"):
        tts = TTS(voice)
    player = Player(mute=mute, report=lambda m: console.print(f"[yellow]{m}[/]"))
    chunks = []
    t0 = time.perf_counter()
    first_audio = None
    for chunk in tts.stream(text):
        if first_audio is None:
            first_audio = time.perf_counter() - t0
        player.play(chunk.audio, chunk.sample_rate)
        chunks.append(chunk)
    compute = sum(c.compute_s for c in chunks)
    player.wait()
    utt = assemble(chunks, tts.sample_rate)
    if out is not None:
        utt.save_wav(out)
        words_json_path(out).write_text(json.dumps({"words": utt.words_json()}, indent=1))
    if words:
        from gesture.audio_features import extract, word_prominence

        prominence = word_prominence(extract(utt.audio, utt.sample_rate), utt.words)
        Console().print(_word_table(utt.words, prominence))
    where = f" -> {out} (+ {words_json_path(out).name})" if out is not None else ""
    console.print(
        f"{len(utt.words)} words, {utt.duration:.2f} s of audio in {compute:.2f} s "
        f"(first audio {1000 * (first_audio or 0):.0f} ms){where}"
    )


def features(
    wav: Path = typer.Argument(..., help="Audio file (any rate, mono or stereo)."),
    out: Path = typer.Option(..., "-o", "--out", help="Feature .npz to write."),
    plot: Path | None = typer.Option(None, "--plot", help="PNG picture of the analysis."),
    words: Path | None = typer.Option(
        None, "--words", help="Word timings JSON (default: IN.words.json when it exists)."
    ),
) -> None:
    """Compute 50 fps gesture audio features of a WAV (and word prominence if words are known)."""
    from gesture.audio_features import FEATURE_DIM, extract_file, word_prominence

    _check_out(out, "-o")
    if plot is not None:
        _check_out(plot, "--plot")
    if words is None and words_json_path(wav).is_file():
        words = words_json_path(wav)
    word_list = _load_words(words) if words is not None else []
    t0 = time.perf_counter()
    feats = extract_file(wav)
    elapsed = time.perf_counter() - t0
    prominence = word_prominence(feats, word_list)
    feats.save(out, prominence)
    if plot is not None:
        plot_features(feats, wav, plot, prominence)
    console.print(
        f"{wav.name}: {feats.duration:.2f} s -> {feats.num_frames} frames x {FEATURE_DIM} "
        f"features in {elapsed:.2f} s, {len(feats.onset_times)} onsets, "
        f"{len(feats.beat_times)} beats, {sum(p.prominent for p in prominence)} prominent of "
        f"{len(prominence)} words -> {out}"
    )


def plot_features(feats, wav: Path, path: Path, prominence) -> Path:
    """Waveform with onsets and beats, pitch, and the prominence contour with words."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gesture.audio_features import load_wav, prominence_contour

    audio = load_wav(wav)
    t_audio = np.arange(len(audio)) / feats.sample_rate
    t = feats.times
    fig, axes = plt.subplots(3, 1, figsize=(12, 7), sharex=True)
    ax = axes[0]
    ax.plot(t_audio, audio, lw=0.5, color="0.3")
    for k, x in enumerate(feats.onset_times):
        ax.axvline(x, color="tab:red", lw=0.8, alpha=0.7, label="onset" if k == 0 else None)
    if len(feats.beat_times):
        ax.plot(feats.beat_times, np.full(len(feats.beat_times), audio.min(initial=0) * 1.05),
                "^", color="tab:blue", label="beat")  # fmt: skip
    ax.set_ylabel("waveform")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(t, feats.f0, color="tab:green")
    ax.set_ylabel("F0 Hz")
    ax = axes[2]
    contour = prominence_contour(feats)
    ax.plot(t, contour, color="tab:purple", lw=1)
    ax.set_ylabel("prominence")
    top = np.nanmax(contour) if len(contour) else 1.0
    for p in prominence:
        color = "tab:orange" if p.prominent else "0.5"
        ax.axvspan(p.start, p.end, color=color, alpha=0.25 if p.prominent else 0.08)
        ax.text(0.5 * (p.start + p.end), top, p.text, ha="center", va="bottom", fontsize=8,
                rotation=45, fontweight="bold" if p.prominent else "normal")  # fmt: skip
        if p.prominent:
            ax.axvline(p.peak_time, color="tab:orange", lw=1.2)
    axes[-1].set_xlabel("time s (50 fps motion frames)")
    fig.suptitle(f"{wav.name}: {feats.duration:.2f} s, tempo {feats.tempo:.0f} bpm")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bench_tts(
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    voice: Path | None = typer.Option(None, "--voice", help="Other piper .onnx voice."),
    repeats: int = typer.Option(3, help="Runs of the latency sentence (median is reported)."),
) -> None:
    """Speed and timing sanity of TTS over the 20 shipped sentences (voice loaded and warm)."""
    from agent.speech.bench import run_tts_bench

    metrics, note = run_tts_bench(voice, repeats)
    if not json_out:
        console.print(note)
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(speak)
    app.command()(features)
    bench.command("tts")(bench_tts)
