"""Commands of the data concern: build corpora (bootstrap, prepare) and inspect them (stats)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from control.errors import UserError

console = Console(stderr=True)
data_app = typer.Typer(help="Paired speech-motion corpora for training.", no_args_is_help=True)


class DataCommandError(UserError):
    """A bad flag or path given to a data command."""


def _window(window: int, hop: int):
    from gesture.corpus.dataset import WindowSpec

    return WindowSpec(window, hop)


def _take_range(text: str) -> tuple[float, float]:
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise DataCommandError(f"--take-seconds {text!r}: give MIN,MAX seconds, e.g. 30,70") from None
    return lo, hi


def bootstrap(
    out: Path = typer.Option(..., "-o", "--out", help="Corpus directory (resumes if it exists)."),
    minutes: float = typer.Option(60.0, help="Minutes of speech to generate."),
    seed: int = typer.Option(0, help="Seed of every random choice (same seed, same corpus)."),
    workers: int = typer.Option(2, help="Worker processes (one per core)."),
    take_seconds: str = typer.Option("30,70", help="Take length range MIN,MAX in seconds."),
    window: int = typer.Option(128, help="Training window length in frames (50 fps)."),
    hop: int = typer.Option(64, help="Frames between window starts."),
    voice: Path | None = typer.Option(None, "--voice", help="Other piper .onnx voice."),
    library: Path | None = typer.Option(None, "--library", help="Other gesture library dir."),
    sentences: Path | None = typer.Option(None, "--sentences", help="Other sentence file."),
) -> None:
    """Generate the project's own speech + G1 gesture corpus (piper speech, built-in gestures)."""
    from gesture.corpus.bootstrap import bootstrap as run

    t0 = time.perf_counter()
    with Progress(TextColumn("[bold]bootstrap"), BarColumn(),
                  TextColumn("{task.completed:.1f}/{task.total:.1f} min"),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console) as bar:  # fmt: skip
        task = bar.add_task("takes", total=minutes, info="starting workers")

        def progress(p) -> None:
            how = "on disk" if p.compute_s == 0 else f"{p.take_s:.0f} s in {p.compute_s:.0f} s"
            bar.update(task, completed=p.done_s / 60.0,
                       info=f"{p.take_id} ({how}), {p.made} made, {p.skipped} resumed")  # fmt: skip

        result = run(out, minutes, seed, workers=workers, take_seconds=_take_range(take_seconds),
                     window=_window(window, hop), voice=voice, library=library,
                     sentences=sentences, progress=progress)  # fmt: skip
    wall = time.perf_counter() - t0
    console.print(f"{len(result.take_ids)} takes, {result.minutes:.1f} min "
                  f"({result.made} made, {result.skipped} already there) in {wall / 60:.1f} min "
                  f"-> {result.manifest}")  # fmt: skip
    console.print(_split_line(result.splits))


def prepare(
    pairs: Path = typer.Option(..., "--pairs", help="Directory of stem.bvh + stem.wav pairs."),
    out: Path = typer.Option(..., "-o", "--out", help="Corpus directory (resumes if it exists)."),
    upper_body: bool = typer.Option(False, "--upper-body", help="Retarget waist and arms only."),
    preset: str | None = typer.Option(None, "--preset", help="Skeleton preset or TOML file."),
    workers: int = typer.Option(2, help="Worker processes (one per core)."),
    seed: int = typer.Option(0, help="Seed of the train/validation/test split."),
    window: int = typer.Option(128, help="Training window length in frames (50 fps)."),
    hop: int = typer.Option(64, help="Frames between window starts."),
) -> None:
    """Retarget paired mocap + speech (ZEGGS/BEAT layout) into a training corpus."""
    from gesture.library.model import refuse_inside_source_tree
    from gesture.corpus.from_mocap import PrepareError, find_pairs
    from gesture.corpus.from_mocap import prepare as run

    found, lonely = find_pairs(pairs)
    if not found:  # say so before any progress bar appears
        raise PrepareError(f"--pairs {pairs}: no stem.bvh + stem.wav pairs found "
                           f"({len(lonely)} unpaired .bvh/.wav files)")  # fmt: skip
    refuse_inside_source_tree(out.expanduser(), "a corpus prepared from user data")
    with Progress(TextColumn("[bold]prepare"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console) as bar:  # fmt: skip
        task = bar.add_task("pairs", total=len(found), info="starting workers")

        def progress(p) -> None:
            info = f"[red]{p.take_id} failed[/]" if p.error else p.take_id
            bar.update(task, completed=p.done, info=f"{info}, {p.skipped} resumed")

        result = run(pairs, out, upper_body=upper_body, preset=preset, workers=workers,
                     window=_window(window, hop), seed=seed, progress=progress)  # fmt: skip
    if result.unpaired:
        console.print(f"[yellow]{len(result.unpaired)} .bvh/.wav files without a partner were "
                      f"left out, e.g. {result.unpaired[0]}[/]")  # fmt: skip
    for take_id, error in result.failed.items():
        console.print(f"[red]{take_id}: {error}[/]")
    if result.manifest is not None:
        console.print(f"{len(result.take_ids)} takes, {result.minutes:.1f} min "
                      f"({result.made} made, {result.skipped} already there) in "
                      f"{result.seconds / 60:.1f} min -> {result.manifest}")  # fmt: skip
        console.print(_split_line(result.splits))
    if result.failed:
        raise DataCommandError(f"{len(result.failed)} of {len(found)} pairs failed (listed above)"
                               + ("; the corpus holds the others" if result.take_ids else ""))


def _split_line(splits: dict) -> str:
    return "  ".join(f"{name}: {s['takes']} takes, {s['minutes']:.1f} min, {s['windows']} windows"
                     for name, s in splits.items())  # fmt: skip


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def stats(
    corpus: Path = typer.Argument(..., help="Corpus directory."),
    plot: Path | None = typer.Option(None, "--plot", help="Write a picture of one window (PNG)."),
    take: str | None = typer.Option(None, "--take", help="Take to plot (default: a test take)."),
    start: float | None = typer.Option(None, "--start", help="Window start (s) to plot."),
    verify: bool = typer.Option(False, "--verify", help="Check every file against its sha256."),
    as_json: bool = typer.Option(False, "--json", help="Also print the numbers as one JSON line."),
) -> None:
    """Minutes, takes, gestures per minute and beat alignment of a corpus; --plot a window."""
    from gesture.corpus.dataset import BEAT_SIGMA, ON_BEAT, Corpus, CorpusError, corpus_stats

    c = Corpus(corpus)
    if plot is not None and not plot.parent.expanduser().resolve().is_dir():
        raise DataCommandError(f"--plot {plot}: folder {plot.parent} does not exist")
    if verify:
        problems = c.verify()
        if problems:
            raise CorpusError(f"{len(problems)} problem(s), first: {problems[0]}")
        console.print(f"[green]all {len(c.take_ids())} takes match {c.root / 'manifest.json'}[/]")
    with console.status("reading takes"):
        result = corpus_stats(c)
    has_events = any(st.beat_events + st.semantic_events for st in result.values())
    table = Table(title=f"{c.root} ({c.kind}, data {c.data_hash[:12]})", box=box.SIMPLE_HEAD,
                  pad_edge=False)  # fmt: skip
    columns = ("split", "takes", "min", "gest/m", "beat/m", "sem/m", "labels", "strk/m",
               "hit", "BeatAl", "offs ms", "beat hit")  # fmt: skip
    for k, name in enumerate(columns):
        table.add_column(name, justify="left" if k == 0 else "right")
    rows = {}
    for name, st in result.items():
        d = st.as_dict()
        rows[name] = d
        if st.takes == 0 and name != "all":
            continue
        def events(key: str, d: dict = d) -> str:
            return _fmt(d[key], ".1f") if has_events else "-"

        on = d["accents_on_stroke"]
        table.add_row(
            f"[bold]{name}[/]" if name == "all" else name, str(d["takes"]), f"{d['minutes']:.1f}",
            events("gestures_per_min"), events("beats_per_min"), events("semantic_per_min"),
            str(d["semantic_labels"]) if has_events else "-", _fmt(d["strokes_per_min"], ".1f"),
            "-" if on is None else f"{100 * on:.0f}%", _fmt(d["beat_align"], ".3f"),
            _fmt(d["median_offset_ms"], "+.0f"),
            "-" if d["beats_on_accent"] is None else f"{100 * d['beats_on_accent']:.0f}%",
        )  # fmt: skip
    out = Console()
    Console(width=max(out.width, 110)).print(table)  # wider than a default pipe's 80
    console.print(
        "per minute: gest = gesture events (beat strokes + semantic gestures, bootstrap only), "
        "beat, sem(antic), strk = arm-speed peaks (any corpus); labels: distinct semantic "
        "gestures. Accents (prominent words, else prosody peaks) against the nearest arm-speed "
        f"peak: hit = share within ±{ON_BEAT * 1000:.0f} ms, BeatAl = BeatAlign "
        f"(mean exp(-d²/2σ²), σ = {BEAT_SIGMA:g} s), offs = median peak - accent; beat hit: "
        "the same hit share for the accents the beat strokes were placed on."
    )
    if plot is not None:
        path = plot_window(c, plot, take, start)
        console.print(f"plot -> {path}")
    if as_json:
        print(json.dumps({"corpus": str(c.root), "kind": c.kind, "data_hash": c.data_hash,
                          "splits": rows}))  # fmt: skip


def plot_window(corpus, out: Path, take_id: str | None = None, start: float | None = None) -> Path:
    """One training window: audio envelope, word prominence and gestures, arm joint curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from control.joints import JOINT_INDEX
    from gesture.audio_features import FEATURE_SLICES
    from gesture.corpus.dataset import arm_speed, stroke_peaks

    if not out.parent.expanduser().resolve().is_dir():
        raise DataCommandError(f"--plot {out}: folder {out.parent} does not exist")
    ids = corpus.take_ids("test") or corpus.take_ids()
    take_id = take_id or ids[0]
    take = corpus.take(take_id)
    fps, n = corpus.fps, take.motion.num_frames
    length = min(corpus.window.length, n)
    info = take.info
    if start is None:
        # The window with the most gestures (or accents) in it shows the most.
        marks = [e["time"] for e in info.events] or info.accents
        best, start_f = -1, 0
        for s in range(0, max(1, n - length + 1), max(1, length // 4)):
            count = sum(s / fps <= t < (s + length) / fps for t in marks)
            if count > best:
                best, start_f = count, s
    else:
        start_f = int(round(start * fps))
        if not 0 <= start_f <= n - 2:
            raise DataCommandError(f"--start {start}: take {take_id} is {info.duration:.1f} s long")
    stop = min(n, start_f + length)
    t = np.arange(start_f, stop) / fps
    t0, t1 = t[0], t[-1]
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True, constrained_layout=True)
    # Audio: loudness and onset strength.
    rms = take.audio[start_f:stop, FEATURE_SLICES["rms_db"]][:, 0]
    onset = take.audio[start_f:stop, FEATURE_SLICES["onset_strength"]][:, 0]
    ax = axes[0]
    ax.plot(t, rms, color="tab:blue", label="loudness (dB)")
    ax.set_ylabel("dB")
    ax2 = ax.twinx()
    ax2.fill_between(t, onset, color="tab:gray", alpha=0.3, label="onset strength")
    ax2.set_yticks([])
    ax.set_title(f"{take_id} ({info.split}), {t0:.2f}-{t1:.2f} s")
    ax.legend(loc="upper left", fontsize=8)
    # Words: prominence at their peak times; accents; gestures as spans.
    ax = axes[1]
    for w in info.words:
        if t0 <= w.get("peak_time", w["start"]) <= t1 and "score" in w:
            colour = "tab:red" if w.get("prominent") else "tab:gray"
            ax.vlines(w["peak_time"], 0, w["score"], color=colour, lw=2)
            ax.text(w["peak_time"], w["score"] + 0.03, w["text"], rotation=60, fontsize=7,
                    ha="left", va="bottom")  # fmt: skip
    for a in info.accents:
        if t0 <= a <= t1:
            ax.axvline(a, color="tab:red", alpha=0.25, lw=0.8)
    for e in info.events:
        if e.get("kind") == "semantic" and e["end"] >= t0 and e["start"] <= t1:
            ax.axvspan(max(e["start"], t0), min(e["end"], t1), color="tab:green", alpha=0.15)
            ax.text(max(e["start"], t0), 1.35, e["label"], fontsize=8, color="darkgreen")
    ax.set_ylim(0, 1.5)
    ax.set_ylabel("prominence")
    # Arms: shoulder pitch and elbow of both arms, with the arm speed and its peaks.
    ax = axes[2]
    q = take.motion.joint_pos[start_f:stop]
    for name, style in (("left_shoulder_pitch", "-"), ("left_elbow", "-"),
                        ("right_shoulder_pitch", "--"), ("right_elbow", "--"),
                        ("left_shoulder_roll", ":"), ("right_shoulder_roll", ":")):  # fmt: skip
        ax.plot(t, q[:, JOINT_INDEX[name]], style, lw=1.2, label=name)
    ax.set_ylabel("rad")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper left", fontsize=7, ncol=3)
    ax3 = ax.twinx()
    speed = arm_speed(take.motion.joint_pos, fps)[start_f:stop]
    ax3.plot(t, speed, color="black", alpha=0.35, lw=1, label="arm speed")
    peaks = [p for p in stroke_peaks(take.motion.joint_pos, fps) if t0 <= p <= t1]
    ax3.plot(peaks, np.interp(peaks, t, speed), "v", color="black", alpha=0.6, ms=5)
    ax3.set_ylabel("arm speed (rad/s)")
    for a in info.accents:
        if t0 <= a <= t1:
            ax.axvline(a, color="tab:red", alpha=0.25, lw=0.8)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    data_app.command()(bootstrap)
    data_app.command()(prepare)
    data_app.command()(stats)
    app.add_typer(data_app, name="data")
