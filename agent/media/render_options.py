"""What `g1talk render` is asked for and what it reports: options, results, output naming, errors.

`RenderOptions` says what to draw and how (size, frame rate, camera, ghost, captions, contact
sheet grid); `check` turns every out-of-range option into a `RenderError`, a UserError the CLI
prints as one line. `RenderResult` is what a render made and how long it took. `out_kind` tells
a video output (.mp4) from a contact sheet (.png); `temp_path` is the hidden file a render
writes before it moves the finished output into place, so no half-written file is left behind.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from control.errors import UserError
from control.robot import RobotConfig

CAMERAS = ("front", "side", "three-quarter", "follow")
GHOST_ROOTS = ("robot", "reference")
VIDEO_SUFFIX = ".mp4"
SHEET_SUFFIX = ".png"

VIDEO_SIZE = (640, 480)
SHEET_CELL = (320, 240)


class RenderError(UserError):
    """An input, output or option that g1talk render cannot use."""


class DialogueUnavailable(RenderError):
    """A dialogue was to be rendered, but the caller gave no runner to record it with."""


@dataclass(frozen=True)
class RenderOptions:
    """What to render and how. width/height None: 640x480 videos, 320x240 sheet cells."""

    width: int | None = None
    height: int | None = None
    fps: float = 25.0  # 25 divides the 50 Hz reference rate: every frame is a recorded pose
    camera: str = "three-quarter"
    ghost: bool | None = None  # None: when the input has a reference pose
    # "robot": the ghost stands on the robot's pelvis, so it shows the joint tracking error (what
    # gestures are judged by) instead of covering the robot whenever the pelvis sways a few cm;
    # "reference": the ghost at the reference's own root (shows drift and falls).
    ghost_root: str = "robot"
    captions: bool = True
    frames: int = 12  # contact sheet cells
    columns: int | None = None  # contact sheet columns; None: a sheet about 3:2
    controller: str | None = None  # .npz only: track through the sim with this controller
    shadows: bool = False
    robot: RobotConfig = RobotConfig()

    def size(self, sheet: bool) -> tuple[int, int]:
        dw, dh = SHEET_CELL if sheet else VIDEO_SIZE
        return (self.width or dw, self.height or dh)

    def check(self, sheet: bool) -> None:
        w, h = self.size(sheet)
        for flag, v in (("--width", w), ("--height", h)):
            if not 16 <= v <= 4096 or v % 2:
                raise RenderError(f"{flag} must be an even number of pixels in 16..4096, got {v}")
        if not 1.0 <= self.fps <= 120.0:
            raise RenderError(f"--fps must be in 1..120, got {self.fps:g}")
        if self.ghost_root not in GHOST_ROOTS:
            raise RenderError(
                f"--ghost-root must be one of {', '.join(GHOST_ROOTS)}, got {self.ghost_root!r}"
            )
        if self.camera not in CAMERAS:
            raise RenderError(f"--camera must be one of {', '.join(CAMERAS)}, got {self.camera!r}")
        if not 1 <= self.frames <= 200:
            raise RenderError(f"--frames must be in 1..200, got {self.frames}")
        if self.columns is not None and not 1 <= self.columns <= self.frames:
            raise RenderError(f"--columns must be in 1..{self.frames}, got {self.columns}")


@dataclass
class RenderResult:
    """What a render wrote (a video or a sheet), its size and timing, and notes for the user."""

    path: Path
    kind: str  # "video" or "sheet"
    frames: int
    duration_s: float
    width: int
    height: int
    fps: float
    backend: str
    camera: str
    ghost: bool
    audio: bool
    render_s: float  # wall time of the frame loop (render, overlay, encode)
    setup_s: float  # reading the input and starting the renderer
    notes: list[str] = field(default_factory=list)

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.render_s if self.render_s > 0 else float("inf")


def out_kind(out: Path) -> str:
    """The kind of output by its suffix: "video" (.mp4) or "sheet" (.png); else RenderError."""
    suffix = out.suffix.lower()
    if suffix == VIDEO_SUFFIX:
        return "video"
    if suffix == SHEET_SUFFIX:
        return "sheet"
    raise RenderError(
        f"output {out} must end in {VIDEO_SUFFIX} (a video) or {SHEET_SUFFIX} (a contact sheet)"
    )


def temp_path(out: Path) -> Path:
    """The hidden file beside `out` that a render writes first and then renames to `out`."""
    return out.with_name(f".{out.stem}.part{out.suffix}")
