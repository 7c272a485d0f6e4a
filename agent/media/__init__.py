"""Media: rerun recordings of the G1, and videos and contact sheets rendered from them.

    rrd_writer.py        Recorder: writes a session's .rrd recording (meshes, joints, audio, words)
    rrd_reader.py        read_recording: reads an .rrd recording back into arrays and texts
    motion_replay.py     replay_to_recording: a reference motion tracked in the sim, to an .rrd
    video.py             the offscreen GL backend, the G1 render model and renderer, MP4 in/out
    timeline.py          Timeline: what a frame shows, on one time axis
    timeline_sources.py  a Timeline from a G1Motion or from an .rrd recording
    scene.py             the camera path and the reference ghost of each frame
    overlay.py           captions, gesture labels, alerts and the time drawn into frames
    render_options.py    RenderOptions, RenderResult, RenderError
    render_mp4.py        a Timeline to an MP4 with its audio
    render_sheet.py      a Timeline to a contact sheet PNG
    render.py            the entry points: a recording, a motion or a dialogue to .mp4 / .png
    av_sync.py           the audio/video sync check of `g1talk bench render`

This package sits below agent.app: a dialogue is rendered with the runner the caller passes
(`render_dialogue(..., run_dialogue=...)`), never by importing the agent.

The writer's names (`Recorder`, `ReplayOptions`, `replay_to_recording`) load on first use:
importing rerun takes seconds, and every `g1talk` command imports this package to build its
help, while only recording commands write .rrd files.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from agent.media.av_sync import SyncMeasurement, SyncTurn, measure_av_offset, write_sync_turn
from agent.media.render import (
    DialogueRunner,
    render_dialogue,
    render_file,
    render_motion,
    render_recording,
    render_timeline,
)
from agent.media.render_options import (
    CAMERAS,
    GHOST_ROOTS,
    DialogueUnavailable,
    RenderError,
    RenderOptions,
    RenderResult,
)
from agent.media.render_sheet import SheetLayout, sheet_layout
from agent.media.rrd_reader import RecordingContents, RecordingError, read_recording
from agent.media.timeline import Timeline
from agent.media.timeline_sources import timeline_from_motion, timeline_from_recording
from agent.media.video import (
    CameraPose,
    Mp4Info,
    OffscreenRenderer,
    RenderBackendError,
    VideoError,
    decode_audio,
    decode_frames,
    probe_mp4,
    select_backend,
)

if TYPE_CHECKING:
    from agent.media.motion_replay import ReplayOptions, replay_to_recording
    from agent.media.rrd_writer import Recorder, layout_path

_LOADED_ON_USE = {
    "Recorder": "agent.media.rrd_writer",
    "layout_path": "agent.media.rrd_writer",
    "ReplayOptions": "agent.media.motion_replay",
    "replay_to_recording": "agent.media.motion_replay",
}


def __getattr__(name: str) -> object:
    """Load a writer's name from its module the first time it is asked for."""
    module = _LOADED_ON_USE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


__all__ = [
    "CAMERAS",
    "GHOST_ROOTS",
    "CameraPose",
    "DialogueRunner",
    "DialogueUnavailable",
    "Mp4Info",
    "OffscreenRenderer",
    "RecordingContents",
    "RecordingError",
    "Recorder",
    "RenderBackendError",
    "RenderError",
    "RenderOptions",
    "RenderResult",
    "ReplayOptions",
    "SheetLayout",
    "layout_path",
    "SyncMeasurement",
    "SyncTurn",
    "Timeline",
    "VideoError",
    "decode_audio",
    "decode_frames",
    "measure_av_offset",
    "probe_mp4",
    "read_recording",
    "render_dialogue",
    "render_file",
    "render_motion",
    "render_recording",
    "render_timeline",
    "replay_to_recording",
    "select_backend",
    "sheet_layout",
    "timeline_from_motion",
    "timeline_from_recording",
    "write_sync_turn",
]
