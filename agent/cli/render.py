"""Commands of the rendering concern: `g1talk render` and `g1talk bench render`.

agent.media renders; a dialogue input is run by the agent (agent.app.session.run_dialogue),
which this command hands to agent.media as the dialogue runner.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import typer
from rich.console import Console

from agent.cli.output import print_metrics
from agent.media import (
    CAMERAS,
    RenderOptions,
    measure_av_offset,
    render_file,
    render_recording,
    select_backend,
    write_sync_turn,
)

console = Console(stderr=True)


def run_dialogue(dialogue_path: Path, rrd_path: Path) -> None:
    """Run a dialogue file into a recording with the agent (imported only when one is rendered)."""
    from agent.app.session import run_dialogue as run_with_agent

    run_with_agent(dialogue_path, rrd_path)


def render(
    input_path: Path = typer.Argument(
        ..., metavar="INPUT", help="G1Motion .npz, g1talk recording .rrd or dialogue .yaml."
    ),
    out: Path = typer.Option(
        None,
        "-o",
        "--out",
        help="OUT.mp4 (video with sound) or OUT.png (contact sheet); default: INPUT with .mp4.",
    ),
    camera: str = typer.Option("three-quarter", help=f"One of {', '.join(CAMERAS)}."),
    ghost: bool | None = typer.Option(
        None,
        "--ghost/--no-ghost",
        help="Draw the reference pose as a translucent robot (default: when the input has one).",
    ),
    ghost_root: str = typer.Option(
        "robot",
        help="Ghost on the robot's pelvis (joint error) or at the reference root (drift, falls).",
    ),
    width: int | None = typer.Option(None, help="Frame width (default 640; sheet cells 320)."),
    height: int | None = typer.Option(None, help="Frame height (default 480; sheet cells 240)."),
    fps: float = typer.Option(25.0, help="Video frame rate."),
    frames: int = typer.Option(12, help="Contact sheet: number of frames."),
    columns: int | None = typer.Option(None, help="Contact sheet: columns (default: about 3:2)."),
    controller: str | None = typer.Option(
        None,
        help="A .npz only: track it through the sim with this controller (baseline, pd, policy).",
    ),
    captions: bool = typer.Option(
        True, "--captions/--no-captions", help="Draw words, gesture labels and the time."
    ),
    shadows: bool = typer.Option(False, "--shadows", help="Cast shadows (about 3x slower)."),
) -> None:
    """Render a motion, a recording or a dialogue to an MP4 with sound or a contact-sheet PNG."""
    out = out if out is not None else input_path.with_suffix(".mp4")
    opts = RenderOptions(
        width=width,
        height=height,
        fps=fps,
        camera=camera,
        ghost=ghost,
        ghost_root=ghost_root,
        captions=captions,
        frames=frames,
        columns=columns,
        controller=controller,
        shadows=shadows,
    )
    with console.status(f"rendering {input_path.name} -> {out.name}"):
        result = render_file(input_path, out, opts, run_dialogue=run_dialogue)
    for note in result.notes:
        console.print(f"[yellow]note:[/] {note}")
    what = (
        (
            f"{result.frames} frames, {result.duration_s:.1f} s"
            + (", with audio" if result.audio else "")
        )
        if result.kind == "video"
        else (f"{result.frames} frames in a {result.width}x{result.height} sheet")
    )
    console.print(f"{out}: {what}; {result.backend}, {result.frames_per_s:.1f} frames/s")


def bench_render(
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    seconds: float = typer.Option(10.0, help="Length of the test turn."),
    width: int = typer.Option(640, help="Frame width."),
    height: int = typer.Option(480, help="Frame height."),
    fps: float = typer.Option(25.0, help="Video frame rate."),
    camera: str = typer.Option("three-quarter", help=f"One of {', '.join(CAMERAS)}."),
    keep: Path | None = typer.Option(None, help="Also keep the rendered MP4 here."),
) -> None:
    """Render a test turn (robot, ghost, captions, audio) and measure speed and A/V offset.

    The turn's right arm strikes at known times while a click sounds; both are found again in
    the decoded MP4 (motion peak between frames, audio onset), and their offset is reported.
    """

    backend = select_backend()
    with tempfile.TemporaryDirectory(prefix="g1talk-bench-render-") as tmp:
        turn = write_sync_turn(Path(tmp) / "sync_turn.rrd", seconds)
        mp4 = Path(tmp) / "sync_turn.mp4"
        opts = RenderOptions(width=width, height=height, fps=fps, camera=camera)
        t0 = time.perf_counter()
        result = render_recording(turn.path, mp4, opts)
        total = time.perf_counter() - t0
        sync = measure_av_offset(mp4, turn.strokes)
        if keep is not None:
            keep.parent.mkdir(parents=True, exist_ok=True)
            keep.write_bytes(mp4.read_bytes())
    metrics = {
        "backend": backend,
        "width": width,
        "height": height,
        "fps": round(result.frames_per_s, 2),
        "av_offset_ms": round(sync.mean_ms, 1),
        "av_offset_max_ms": round(sync.max_abs_ms, 1),
        "strokes_found": f"{len(sync.offsets_ms)}/{len(turn.strokes)}",
        "frames": result.frames,
        "total_s": round(total, 2),
    }
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(render)
    bench.command("render")(bench_render)
