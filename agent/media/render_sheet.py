"""Render a `Timeline` to a contact sheet PNG: a title bar over a grid of evenly spaced frames.

`sheet_layout` sizes the grid (about 3:2 unless the columns are given), `sheet_times` picks the
centres of equal slices of the timeline, and `render_sheet` draws each cell with the same
camera path a video of the timeline would use.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.media.overlay import Overlay, load_font
from agent.media.render_options import RenderError, RenderOptions, RenderResult, temp_path
from agent.media.scene import camera_path, ghost_poses, ghost_shown, renderer_look
from agent.media.timeline import Timeline


@dataclass(frozen=True)
class SheetLayout:
    """A contact sheet: a title bar, then rows x columns cells with gaps around them."""

    columns: int
    rows: int
    cell_width: int
    cell_height: int
    gap: int
    header: int

    @property
    def width(self) -> int:
        return self.columns * self.cell_width + (self.columns + 1) * self.gap

    @property
    def height(self) -> int:
        return self.header + self.rows * self.cell_height + (self.rows + 1) * self.gap

    def origin(self, i: int) -> tuple[int, int]:
        r, c = divmod(i, self.columns)
        return (
            self.gap + c * (self.cell_width + self.gap),
            self.header + self.gap + r * (self.cell_height + self.gap),
        )


def sheet_layout(
    n: int, cell_width: int, cell_height: int, columns: int | None = None
) -> SheetLayout:
    """Grid of n cells; by default as many columns as make the sheet about 3:2."""
    if columns is None:
        columns = max(1, min(n, math.ceil(math.sqrt(n * 1.5 * cell_height / cell_width) - 1e-9)))
    rows = math.ceil(n / columns)
    gap = max(2, cell_height // 40)
    header = max(16, int(cell_height * 0.14))
    return SheetLayout(columns, rows, cell_width, cell_height, gap, header)


def sheet_times(timeline: Timeline, n: int) -> np.ndarray:
    """n times at the centres of n equal slices of the timeline."""
    t0, t1 = timeline.span()
    return t0 + (np.arange(n) + 0.5) * (t1 - t0) / n


def render_sheet(
    timeline: Timeline, out: Path, options: RenderOptions, setup_s: float
) -> RenderResult:
    from PIL import Image, ImageDraw

    from agent.media.video import OffscreenRenderer

    t_setup = time.perf_counter()
    w, h = options.size(sheet=True)
    notes: list[str] = []
    ghost = ghost_shown(options, timeline, notes)
    n = options.frames
    layout = sheet_layout(n, w, h, options.columns)
    ts = sheet_times(timeline, n)
    qpos = timeline.robot.at(ts)
    ref = ghost_poses(timeline, ts, qpos, options) if ghost else None
    overlay = Overlay(timeline, w, h, sheet=True) if options.captions else None
    sheet = Image.new("RGB", (layout.width, layout.height), (24, 26, 30))
    with OffscreenRenderer(w, h, renderer_look(options), options.robot) as renderer:
        # A follow camera on a sheet: each cell centred on its own pose, smoothed over the clip.
        all_q = timeline.robot.at(timeline.frame_times(options.fps))
        cams_all = camera_path(
            options.camera, all_q, w, h, options.fps, float(renderer.model.vis.global_.fovy)
        )
        idx = np.clip(
            np.round((ts - timeline.span()[0]) * options.fps).astype(int),
            0,
            len(cams_all) - 1,
        )
        setup_s += time.perf_counter() - t_setup
        t_loop = time.perf_counter()
        for i, t in enumerate(ts):
            frame = renderer.render(qpos[i], cams_all[idx[i]], None if ref is None else ref[i])
            if overlay is not None:
                frame = overlay.draw(frame, float(t))
            sheet.paste(Image.fromarray(frame), layout.origin(i))
        render_s = time.perf_counter() - t_loop
    t0, t1 = timeline.span()
    title = f"{timeline.title}   {t1 - t0:.1f} s   {n} frames   camera {options.camera}"
    if ghost:
        title += "   blue: reference"
    font = load_font(max(8, int(layout.header * 0.6)), bold=True)
    ImageDraw.Draw(sheet).text(
        (layout.gap + 2, max(1, (layout.header - font.size) // 2 + 1)),
        title,
        font=font,
        fill=(235, 235, 235),
    )
    part = temp_path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        sheet.save(part, format="PNG")
        os.replace(part, out)
    except OSError as exc:
        raise RenderError(f"cannot write {out}: {exc}") from None
    finally:
        if part.exists():
            part.unlink()
    return RenderResult(
        out,
        "sheet",
        n,
        t1 - t0,
        layout.width,
        layout.height,
        options.fps,
        renderer.backend,
        options.camera,
        ghost,
        False,
        render_s,
        setup_s,
        notes,
    )
