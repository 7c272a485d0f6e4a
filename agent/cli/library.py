"""Commands of the gesture-library concern: list, show, validate, add, import-seg, and the bench."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from agent.cli.output import print_metrics
from control.controllers import CONTROLLERS

# gesture.library (and through it the retargeting IK) loads with the command that uses it, so
# every other g1talk command starts without it.
if TYPE_CHECKING:
    from gesture.library import GestureLibrary, LibraryReport, ValidationOptions

console = Console(stderr=True)
library_app = typer.Typer(
    help="The semantic gesture library (SeG schema): browse, check, extend, import SeG.",
    no_args_is_help=True,
)

_LIBRARY_HELP = "Gesture library directory (default: the built-in G1 library)."


def _options(library: Path | None, simulate: bool, controller: str) -> ValidationOptions:
    """The built-in library is held to its authoring rules too (home pose, 1.2-4 s)."""
    from gesture.library import BUILTIN_VALIDATION, LibraryError, ValidationOptions

    if controller not in CONTROLLERS:
        raise LibraryError(f"--controller must be one of {', '.join(CONTROLLERS)}")
    if library is None:
        return ValidationOptions(**{**BUILTIN_VALIDATION.__dict__, "simulate": simulate,
                                    "controller": controller})  # fmt: skip
    return ValidationOptions(simulate=simulate, controller=controller)


def _validate(lib: GestureLibrary, options: ValidationOptions) -> LibraryReport:
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console, transient=True) as bar:  # fmt: skip
        task = bar.add_task("validating", total=len(lib))
        return lib.validate(options, progress=lambda r: bar.update(
            task, advance=1, description=f"validating {r.name}"))  # fmt: skip


def list_gestures(library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP)):
    """List the gestures of a library."""
    from gesture.library import load_library

    lib = load_library(library)
    table = Table(title=f"{len(lib)} gestures, {len(lib.labels)} labels "
                  f"({lib.root or 'built-in'})", show_lines=False)  # fmt: skip
    # The label is the name without its clip number (SeG naming), so it is not repeated.
    table.add_column("name", no_wrap=True)
    table.add_column("meaning", min_width=14)
    table.add_column("s", no_wrap=True, justify="right")
    table.add_column("stroke s", no_wrap=True)
    table.add_column("tags", overflow="ellipsis", no_wrap=True, max_width=14)
    for e in lib:
        p = e.phases
        table.add_row(e.name, e.meaning, f"{e.duration:.2f}",
                      f"{p.stroke_start:.2f}-{p.stroke_end:.2f}", ", ".join(e.tags))  # fmt: skip
    Console().print(table)


def show(
    label: str = typer.Argument(..., help="Label (HAND WAVE) or entry name (HAND_WAVE-1)."),
    library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
    out: Path | None = typer.Option(None, "-o", "--out", help="Write a preview recording (.rrd)."),
    controller: str = typer.Option("baseline", help=f"One of {', '.join(CONTROLLERS)}."),
):
    """Show one gesture's metadata; with -o, replay it in the sim into a rerun recording."""
    from gesture.library import load_library

    lib = load_library(library)
    e = lib.get(label)
    others = [x.name for x in lib.lookup(e.label) if x.name != e.name]
    out_console = Console()
    out_console.print(f"[bold]{e.label}[/] ({e.name}, index {e.index or '-'})")
    for key, value in (("meaning", e.meaning), ("description", e.description),
                       ("example", e.example), ("source", e.source),
                       ("tags", ", ".join(e.tags)), ("duration", f"{e.duration:.2f} s"),
                       ("other clips", ", ".join(others))):  # fmt: skip
        if value:
            out_console.print(f"  {key:>12}: {value}")
    marks = ", ".join(f"{k} {v:.2f}" for k, v in e.phases.to_dict().items())
    out_console.print(f"  {'phases':>12}: {marks} ({e.phases_from})")
    if out is None:
        return
    from agent.media import ReplayOptions, replay_to_recording

    with console.status(f"simulating {e.name} ({e.duration:.1f} s) with the {controller} "
                        "controller"):  # fmt: skip
        result = replay_to_recording(e.motion, out, ReplayOptions(controller=controller))
    state = f"[red]fell[/] at {result.fall_time:.2f} s" if result.fell else "[green]stayed up[/]"
    console.print(f"{e.name}: robot {state}; arm RMSE {result.joint_rmse[15:].mean():.4f} rad "
                  f"-> {out}")  # fmt: skip


def validate(
    directory: Path | None = typer.Argument(None, help="Library directory (default: built-in)."),
    simulate: bool = typer.Option(True, "--sim/--no-sim", help="Also run every clip in the sim."),
    controller: str = typer.Option("policy", help="The controller executing the clips: one of "
                                   f"{', '.join(CONTROLLERS)}."),
):
    """Check every clip: joint limits (5 % margin), self-collision, phases, falls in the sim."""
    from gesture.library import load_library

    lib = load_library(directory)
    report = _validate(lib, _options(directory, simulate, controller))
    bad = [r for r in report.entries if not r.ok]
    for r in bad:
        console.print(f"[red]{r.name}[/]: {r.summary()}")
    m = report.metrics()
    console.print(f"{m['entries']} clips, {m['labels']} labels: {m['limit_violations']} limit "
                  f"violations, {m['self_collision_frames']} self-collision frames, "
                  f"{m['falls']} falls" + ("" if simulate else " (not simulated)"))  # fmt: skip
    if bad:
        console.print(f"[red]{len(bad)} of {len(lib)} clips failed[/]")
        raise typer.Exit(1)
    console.print("[green]all clips valid[/]")


def add(
    clip: Path = typer.Argument(..., help="A .bvh (retargeted, upper body) or G1Motion .npz."),
    label: str = typer.Option(..., "--label", help="SeG-style label, e.g. 'HAND WAVE'."),
    meaning: str = typer.Option(..., "--meaning", help="Contextual meaning, e.g. 'greeting'."),
    out: Path = typer.Option(..., "-o", "--out", help="Library directory (created if absent)."),
    description: str = typer.Option("", help="What the gesture looks like."),
    example: str = typer.Option("", help="An example sentence it goes with."),
    tags: str = typer.Option("", help="Comma-separated tags."),
    source: str = typer.Option("", help="Copyright source (default: the file name)."),
):
    """Add one clip to a library directory, with its phases detected automatically."""
    from gesture.library import add_clip

    with console.status(f"adding {clip.name}"):
        e = add_clip(out, clip, label, meaning, description=description, example=example,
                     tags=tags.split(","), source=source)  # fmt: skip
    p = e.phases
    console.print(f"added {e.name} ({e.duration:.2f} s, stroke {p.stroke_start:.2f}-"
                  f"{p.stroke_end:.2f} s) to {out}")  # fmt: skip


def import_seg(
    seg_dir: Path = typer.Argument(..., help="SeG_dataset/ (SeG_list.xlsx and bvh/)."),
    out: Path = typer.Option(..., "-o", "--out", help="New library directory, outside the repo "
                             "(an interrupted import there resumes)."),
    workers: int = typer.Option(min(2, os.cpu_count() or 1), "--workers", "-j",
                                help="Processes retargeting and checking clips."),
    controller: str = typer.Option("policy", help="Executes every clip in the sim to mark the "
                                   f"ones it falls on: one of {', '.join(CONTROLLERS)}."),
    check: bool = typer.Option(True, "--check/--no-check", help="Execute every clip in the sim."),
):
    """Import a SeG dataset you downloaded yourself into a robot-ready gesture library.

    Every clip is retargeted (upper body), kept within the joint limits' 5 % margin and clear of
    self-collision, its phases detected and executed in the sim; clips the controller falls on
    are kept but marked, and retrieval never picks them. Bad rows and files are reported and
    skipped. Exit 0 when anything was imported, 2 when nothing could be.
    """
    from gesture.library import ClipCheck, LibraryError, check_import_target, plan_seg_import
    from gesture.library import import_seg as run_import

    if controller not in CONTROLLERS:
        raise LibraryError(f"--controller must be one of {', '.join(CONTROLLERS)}")
    check_import_target(out)  # refuse the source tree before any work
    plan = plan_seg_import(seg_dir)
    console.print(f"{len(plan.rows)} labels, {plan.num_clips} clips on {workers} process(es)")
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console) as bar:  # fmt: skip
        task = bar.add_task("importing", total=plan.num_clips)
        result = run_import(seg_dir, out, workers=workers, plan=plan,
                            check=ClipCheck(controller if check else None),
                            progress=lambda done, total, name: bar.update(
                                task, completed=done, description=f"imported {name}"))  # fmt: skip
    _import_summary(result, out)
    if result.library is None:
        raise LibraryError(f"nothing of {seg_dir} could be imported")


def _import_summary(result, out: Path) -> None:
    """What was left out and why, then one table: imported, marked, skipped by reason."""
    plan = result.plan
    for issue in plan.issues + result.failed:
        console.print(f"[yellow]skipped:[/] {issue.where}: {issue.reason}")
    for path in plan.unmatched_files:
        console.print(f"[yellow]no label:[/] {path.name}")
    for label in plan.labels_without_files:
        console.print(f"[yellow]no file:[/] {label}")
    lib = result.library
    table = Table(title=f"import of {plan.num_clips} clips into {out}")
    table.add_column("")
    table.add_column("count", justify="right")
    rows = [("clips imported", len(lib) if lib else 0),
            ("labels imported", len(lib.labels) if lib else 0),
            ("  of which resumed", result.resumed),
            ("clips marked (the controller falls)", len(result.marked)),
            ("clips that failed to retarget", len(result.failed)),
            ("sheet rows skipped", len(plan.issues)),
            ("files without a label", len(plan.unmatched_files)),
            ("labels without a file", len(plan.labels_without_files))]  # fmt: skip
    for name, count in rows:
        table.add_row(name, str(count))
    console.print(table)
    if lib:
        console.print(f"check it with `g1talk library validate {out}`")


def bench_library(
    library: Path | None = typer.Option(None, "--library", help=_LIBRARY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    controller: str = typer.Option("policy", help="The controller executing the clips: one of "
                                   f"{', '.join(CONTROLLERS)}."),
):
    """Validate every clip (limits, self-collision, sim rollout) and report library metrics."""
    from gesture.library import load_library

    lib = load_library(library)
    report = _validate(lib, _options(library, True, controller))
    metrics = report.metrics()
    if not json_out:
        for r in report.entries:
            if not r.ok:
                console.print(f"[red]{r.name}[/]: {r.summary()}")
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    library_app.command("list")(list_gestures)
    library_app.command()(show)
    library_app.command()(validate)
    library_app.command()(add)
    library_app.command("import-seg")(import_seg)
    app.add_typer(library_app, name="library")
    bench.command("library")(bench_library)
