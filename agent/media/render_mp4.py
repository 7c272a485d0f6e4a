"""Render a `Timeline` to an MP4 with its audio, frame by frame through the offscreen renderer.

Frame k shows the pose at t0 + k/fps and audio sample n plays at t0 + n/rate, where t0 is the
first time in the timeline; the file is written beside the output under a hidden name and moved
into place only when complete.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from agent.media.overlay import Overlay
from agent.media.render_options import RenderOptions, RenderResult, temp_path
from agent.media.scene import camera_path, ghost_poses, ghost_shown, renderer_look
from agent.media.timeline import Timeline


def render_mp4(
    timeline: Timeline, out: Path, options: RenderOptions, setup_s: float
) -> RenderResult:
    """Write the timeline to `out` (.mp4); setup_s is the time already spent reading the input."""
    from agent.media.video import Mp4Writer, OffscreenRenderer

    t_setup = time.perf_counter()
    w, h = options.size(sheet=False)
    notes: list[str] = []
    ghost = ghost_shown(options, timeline, notes)
    ft = timeline.frame_times(options.fps)
    qpos = timeline.robot.at(ft)
    ref = ghost_poses(timeline, ft, qpos, options) if ghost else None
    duration = len(ft) / options.fps
    audio = timeline.audio_track(float(ft[0]), duration)
    overlay = Overlay(timeline, w, h) if options.captions else None
    part = temp_path(out)
    with OffscreenRenderer(w, h, renderer_look(options), options.robot) as renderer:
        cams = camera_path(
            options.camera, qpos, w, h, options.fps, float(renderer.model.vis.global_.fovy)
        )
        setup_s += time.perf_counter() - t_setup
        t_loop = time.perf_counter()
        try:
            with Mp4Writer(
                part,
                w,
                h,
                options.fps,
                audio,
                timeline.audio.sample_rate if timeline.audio else 22050,
            ) as writer:
                for k, t in enumerate(ft):
                    frame = renderer.render(qpos[k], cams[k], None if ref is None else ref[k])
                    if overlay is not None:
                        frame = overlay.draw(frame, float(t))
                    writer.write(frame)
            os.replace(part, out)
        finally:
            if part.exists():
                part.unlink()
        render_s = time.perf_counter() - t_loop
    return RenderResult(
        out,
        "video",
        len(ft),
        duration,
        w,
        h,
        options.fps,
        renderer.backend,
        options.camera,
        ghost,
        audio is not None,
        render_s,
        setup_s,
        notes,
    )
