"""`g1talk render`'s entry points: a recording, a motion or a dialogue to a video or a sheet.

    render_recording(rrd_path, out_path, options=RenderOptions()) -> RenderResult
        A g1talk recording (.rrd) to an MP4 with the turn's audio (out ends in .mp4) or to a
        contact sheet (out ends in .png); what is read from it: agent.media.timeline_sources.
    render_motion(motion_or_npz, out_path, options) -> RenderResult
        A G1Motion, kinematically, or tracked through the sim with options.controller.
    render_dialogue(dialogue_path, out_path, options, run_dialogue=runner) -> RenderResult
        Runs the dialogue into <out>.rrd with the `DialogueRunner` the caller passes (the agent's
        dialogue runner, which lives above this package), then renders that recording.
    render_file(input_path, out_path, options, run_dialogue=None) -> RenderResult
        Dispatches on the input's suffix: .npz, .rrd, .yaml / .yml (a dialogue needs a runner).
    render_timeline(timeline, out_path, options) -> RenderResult
        Any `Timeline` to .mp4 (agent.media.render_mp4) or .png (agent.media.render_sheet).

All user-fixable problems raise a RenderError (a UserError: the CLI prints one line, exit code
2); a dialogue given without a runner raises DialogueUnavailable. Video frame k shows the pose at
t0 + k/fps and audio sample n plays at t0 + n/rate, where t0 is the first time in the input: the
pose and the sound of the same instant coincide in the file (`g1talk bench render` measures it
from the decoded MP4, see agent.media.av_sync).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Protocol

from agent.media.render_mp4 import render_mp4
from agent.media.render_options import (
    DialogueUnavailable,
    RenderError,
    RenderOptions,
    RenderResult,
    out_kind,
)
from agent.media.render_sheet import render_sheet
from agent.media.timeline import Timeline
from agent.media.timeline_sources import timeline_from_motion, timeline_from_recording
from control.motion import G1Motion

MOTION_SUFFIXES = (".npz",)
RECORDING_SUFFIXES = (".rrd",)
DIALOGUE_SUFFIXES = (".yaml", ".yml")


class DialogueRunner(Protocol):
    """Runs a dialogue file into a recording at rrd_path (what it returns is not used)."""

    def __call__(self, dialogue_path: Path, rrd_path: Path, /) -> object: ...


def render_timeline(
    timeline: Timeline,
    out: str | Path,
    options: RenderOptions = RenderOptions(),
    setup_s: float = 0.0,
) -> RenderResult:
    """Render a timeline to an MP4 (with its audio) or a contact-sheet PNG, by out's suffix."""
    out = Path(out)
    kind = out_kind(out)
    options.check(kind == "sheet")
    if kind == "sheet":
        return render_sheet(timeline, out, options, setup_s)
    return render_mp4(timeline, out, options, setup_s)


def _start_backend() -> None:
    """Fail fast (before reading or simulating anything) when no GL backend works."""
    from agent.media.video import select_backend

    select_backend()


def render_recording(
    rrd_path: str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """A g1talk recording to an MP4 with its audio (.mp4) or a contact sheet (.png)."""
    out = Path(out_path)
    options.check(out_kind(out) == "sheet")
    _start_backend()
    t = time.perf_counter()
    timeline = timeline_from_recording(rrd_path)
    return render_timeline(timeline, out, options, time.perf_counter() - t)


def render_motion(
    motion: G1Motion | str | Path, out_path: str | Path, options: RenderOptions = RenderOptions()
) -> RenderResult:
    """A G1Motion (or .npz) kinematically, or tracked with options.controller, to .mp4/.png."""
    out = Path(out_path)
    options.check(out_kind(out) == "sheet")
    _start_backend()
    t = time.perf_counter()
    m = motion if isinstance(motion, G1Motion) else G1Motion.load(motion)
    timeline = timeline_from_motion(m, options.controller, options.robot)
    return render_timeline(timeline, out, options, time.perf_counter() - t)


def render_dialogue(
    dialogue_path: str | Path,
    out_path: str | Path,
    options: RenderOptions = RenderOptions(),
    *,
    run_dialogue: DialogueRunner | None = None,
) -> RenderResult:
    """Run a dialogue file into <out>.rrd with `run_dialogue`, then render that recording."""
    dialogue, out = Path(dialogue_path), Path(out_path)
    options.check(out_kind(out) == "sheet")
    if not dialogue.is_file():
        raise RenderError(f"dialogue file not found: {dialogue}")
    if run_dialogue is None:
        raise DialogueUnavailable(
            f"cannot render {dialogue}: no dialogue runner was given; record it with "
            "`g1talk run` and render the .rrd instead"
        )
    _start_backend()
    rrd = out.with_suffix(".rrd")
    run_dialogue(dialogue, rrd)
    return render_recording(rrd, out, options)


def render_file(
    input_path: str | Path,
    out_path: str | Path,
    options: RenderOptions = RenderOptions(),
    *,
    run_dialogue: DialogueRunner | None = None,
) -> RenderResult:
    """Render a .npz motion, a .rrd recording or a .yaml dialogue to .mp4 or .png.

    A dialogue is run with `run_dialogue` (see `render_dialogue`); the other inputs ignore it.
    """
    src, out = Path(input_path), Path(out_path)
    out_kind(out)
    if not src.is_file():
        raise RenderError(f"input not found: {src}")
    suffix = src.suffix.lower()
    if options.controller is not None and suffix not in MOTION_SUFFIXES:
        raise RenderError("--controller applies to a .npz motion only")
    if suffix in MOTION_SUFFIXES:
        return render_motion(src, out, options)
    if suffix in RECORDING_SUFFIXES:
        return render_recording(src, out, options)
    if suffix in DIALOGUE_SUFFIXES:
        return render_dialogue(src, out, options, run_dialogue=run_dialogue)
    kinds = ", ".join((*MOTION_SUFFIXES, *RECORDING_SUFFIXES, *DIALOGUE_SUFFIXES))
    raise RenderError(
        f"cannot render {src}: expected a G1Motion .npz, a g1talk recording .rrd or "
        f"a dialogue .yaml ({kinds})"
    )

