"""Commands of the retargeting concern: BVH motion capture onto the G1, and its benchmark."""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from control.errors import UserError
from gesture.mocap import BUILTIN_PRESETS, RetargetConfig, RetargetError

console = Console(stderr=True)

_PRESET_HELP = (f"Skeleton preset: {', '.join(BUILTIN_PRESETS)} or a TOML file mapping roles to "
                "joint names (default: detect from the joint names).")  # fmt: skip


def _config(preset, upper_body, height, smooth, fps) -> RetargetConfig:
    return RetargetConfig(
        preset=preset,
        upper_body=upper_body,
        height=height,
        smooth=smooth,
        output_fps=fps if fps and fps > 0 else None,
    )


def _bvh_files(paths: list[Path]) -> list[tuple[Path, Path]]:
    """(file, path relative to its input) for files and folders (searched recursively)."""
    out = []
    for p in paths:
        if p.is_dir():
            found = sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() == ".bvh")
            if not found:
                raise RetargetError(f"no .bvh file in {p}")
            out += [(f, f.relative_to(p)) for f in found]
        elif p.is_file():
            out.append((p, Path(p.name)))
        else:
            raise RetargetError(f"no such file or folder: {p}")
    return out


@dataclass
class _Done:
    source: str
    out: str
    frames: int
    preset: str
    metrics: dict | None
    error: str = ""
    warnings: tuple[str, ...] = ()  # e.g. a stance foot the IK cannot bring to the floor


def _job(src: str, dst: str, config: RetargetConfig, csv: bool) -> _Done:
    """Worker: retarget one file; a user error comes back as text so the batch goes on."""
    from control.motion.csv_io import save_csv
    from gesture.mocap import retarget_bvh

    try:
        result = retarget_bvh(src, config)
        result.motion.save(dst)
        if csv:
            save_csv(result.motion, Path(dst).with_suffix(".csv"))
        return _Done(src, dst, result.metrics.frames, result.preset, result.metrics.as_dict(),
                     warnings=tuple(result.warnings))  # fmt: skip
    except UserError as exc:
        return _Done(src, dst, 0, "", None, str(exc))


def _table(done: list[_Done], title: str) -> Table:
    from gesture.mocap.bench import METRIC_KEYS, mean_metrics

    table = Table(title=title)
    for col in ("clip", "preset", "frames", "slide mm", "pen. mm", "float %", "self-coll %",
                "limits", "hand err mm", "jitter"):  # fmt: skip
        table.add_column(col, justify="left" if col in ("clip", "preset") else "right")
    ok = [d for d in done if d.metrics]
    for d in done:
        if d.metrics is None:
            table.add_row(Path(d.source).name, "[red]failed[/]", *[""] * (len(METRIC_KEYS) + 1))
            continue
        m = d.metrics
        table.add_row(Path(d.source).name, d.preset, str(d.frames),
                      *(f"{m[k]:g}" for k in METRIC_KEYS))  # fmt: skip
    if len(ok) > 1:
        mean = mean_metrics([d.metrics for d in ok])
        table.add_row("[bold]mean[/]", "", str(sum(d.frames for d in ok)),
                      *(f"{mean[k]:g}" for k in METRIC_KEYS))  # fmt: skip
    return table


def _print_warnings(done: list[_Done]) -> None:
    for d in done:
        for line in d.warnings:
            console.print(f"[yellow]warning:[/] {line}")  # each names its file


def retarget(
    source: Path = typer.Argument(..., help="A .bvh file, or a folder of them (recursive)."),
    out: Path = typer.Option(
        ...,
        "-o",
        "--out",
        help="Output .npz for a file, a folder for a folder (the input's layout is mirrored).",
    ),
    preset: str | None = typer.Option(None, "--preset", help=_PRESET_HELP),
    upper_body: bool = typer.Option(
        False,
        "--upper-body",
        help="Legs at the home pose, pelvis fixed; only waist and arms follow the capture.",
    ),
    height: float | None = typer.Option(
        None,
        "--height",
        help="Performer's stature in metres (sets the file's unit scale; default: from the file).",
    ),
    csv: bool = typer.Option(
        False,
        "--csv",
        help="Also write a GMR/BeyondMimic CSV (root xyz, "
        "quaternion xyzw, 29 joints) next to each .npz.",
    ),
    smooth: float = typer.Option(0.0, "--smooth", help="Gaussian smoothing sigma in seconds."),
    fps: float = typer.Option(50.0, "--fps", help="Output frame rate; 0 keeps the source rate."),
    jobs: int = typer.Option(0, "--workers", "-j", help="Worker processes (0: one per core)."),
) -> None:
    """Retarget BVH motion capture onto the G1 (GMR method, mink IK) and save G1Motion .npz."""
    config = _config(preset, upper_body, height, smooth, fps)
    if source.is_file():
        if out.suffix.lower() != ".npz":
            out = out / source.with_suffix(".npz").name
        with console.status(f"retargeting {source.name}"):
            done = _job(str(source), str(out), config, csv)
        if done.metrics is None:
            raise RetargetError(done.error)
        console.print(_table([done], f"{source.name} -> {out}"))
        _print_warnings([done])
        return
    files = _bvh_files([source])
    if out.suffix.lower() == ".npz":
        raise RetargetError(f"{source} is a folder: -o must be a folder too, not {out}")
    workers = jobs or min(len(files), os.cpu_count() or 1)
    done: list[_Done] = []
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeRemainingColumn(), console=console, transient=True) as bar:  # fmt: skip
        task = bar.add_task("retargeting", total=len(files))
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_job, str(f), str((out / rel).with_suffix(".npz")), config, csv)
                       for f, rel in files]  # fmt: skip
            for fut in as_completed(futures):
                d = fut.result()
                done.append(d)
                bar.update(task, advance=1, description=f"retargeting {Path(d.source).name}")
    done.sort(key=lambda d: d.source)
    console.print(_table(done, f"{len(files)} clips -> {out}"))
    _print_warnings(done)
    failed = [d for d in done if d.metrics is None]
    for d in failed:
        console.print(f"[red]error:[/] {d.error}")
    if failed:
        raise RetargetError(f"{len(failed)} of {len(files)} clips failed (listed above)")


def bench_retarget(
    files: list[Path] = typer.Argument(..., help="BVH files or folders of them."),
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    preset: str | None = typer.Option(None, "--preset", help=_PRESET_HELP),
    upper_body: bool = typer.Option(False, "--upper-body", help="Retarget in upper-body mode."),
    height: float | None = typer.Option(None, "--height", help="Performer's stature (m)."),
) -> None:
    """Retarget clips in one process; mean quality metrics and frames per second.

    fps = source frames retargeted per wall second of the retarget calls (skeleton FK, targets,
    IK, post-processing and metrics), leaving out the one-time model build and file parsing,
    the way GMR is timed; cpu_fps the same per second of this process's CPU time.
    """
    from gesture.mocap.bench import run_retarget_bench

    config = RetargetConfig(preset=preset, upper_body=upper_body, height=height)
    bench = run_retarget_bench([path for path, _ in _bvh_files(files)], config,
                               report=lambda line: console.print(f"[red]skipped:[/] {line}"))
    metrics = bench.metrics
    done = [_Done(c.source, "", c.frames, c.preset, c.metrics) for c in bench.clips]
    frames = metrics["frames"]
    if not json_out:
        console.print(_table(done, f"bench retarget: {len(done)} clips, {frames} frames, "
                                   f"{metrics['fps']} frames/s"))  # fmt: skip
    print(json.dumps(metrics))


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(retarget)
    bench.command("retarget")(bench_retarget)
