"""Commands of the data concern: build corpora (bootstrap, prepare) and inspect them (stats).

The corpora themselves are gesture.corpus's; these commands parse flags, call it and print.
`SeededPiperSpeaker` is the speech `data bootstrap` hands to gesture.corpus.bootstrap: the
piper voice of agent.speech with its noise seeded per take, as gesture.corpus.TakeSpeaker asks.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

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

from agent.speech.seeded_voice import SeededPiperSpeaker
from control.errors import UserError

console = Console(stderr=True)
data_app = typer.Typer(help="Paired speech-motion corpora for training.", no_args_is_help=True)


class DataCommandError(UserError):
    """A bad flag or path given to a data command."""


def _window(window: int, hop: int):
    from gesture.corpus import WindowSpec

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
    from gesture.corpus import bootstrap as run_bootstrap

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

        result = run_bootstrap(out, minutes, seed, speaker=SeededPiperSpeaker, workers=workers,
                               take_seconds=_take_range(take_seconds),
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
    from gesture.corpus import PrepareError, find_pairs, prepare_corpus
    from gesture.library import refuse_inside_source_tree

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

        result = prepare_corpus(pairs, out, upper_body=upper_body, preset=preset,
                                workers=workers, window=_window(window, hop), seed=seed,
                                progress=progress)  # fmt: skip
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
    as_json: bool = typer.Option(False, "--json", help="Only the JSON line (the table and notes "
                                 "are left out); the JSON is always the last stdout line."),
) -> None:
    """Minutes, takes, gestures per minute and beat alignment of a corpus; --plot a window."""
    from gesture.corpus import Corpus, CorpusError, corpus_stats, plot_window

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
    if not as_json:
        _print_stats_table(table)
    if plot is not None:
        path = plot_window(c, plot, take, start)
        console.print(f"plot -> {path}")
    print(json.dumps({"corpus": str(c.root), "kind": c.kind, "data_hash": c.data_hash,
                      "splits": rows}))  # fmt: skip


def _print_stats_table(table: Table) -> None:
    from gesture.corpus import BEAT_SIGMA, ON_BEAT

    Console(stderr=True, width=max(console.width, 110)).print(table)  # wider than a pipe's 80
    console.print(
        "per minute: gest = gesture events (beat strokes + semantic gestures, bootstrap only), "
        "beat, sem(antic), strk = arm-speed peaks (any corpus); labels: distinct semantic "
        "gestures. Accents (prominent words, else prosody peaks) against the nearest arm-speed "
        f"peak: hit = share within ±{ON_BEAT * 1000:.0f} ms, BeatAl = BeatAlign "
        f"(mean exp(-d²/2σ²), σ = {BEAT_SIGMA:g} s), offs = median peak - accent; beat hit: "
        "the same hit share for the accents the beat strokes were placed on."
    )


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    data_app.command()(bootstrap)
    data_app.command()(prepare)
    data_app.command()(stats)
    app.add_typer(data_app, name="data")
