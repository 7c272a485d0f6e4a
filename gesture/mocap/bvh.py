"""BVH motion capture files: reader, forward kinematics and writer.

A hand-written parser, not `bvhio` (PyPI, 1.5.4): on a 64-joint, 241-frame SeG-style clip
bvhio loops forever on a file with missing frames or without MOTION, raises a bare IndexError on
a short frame line and a SyntaxError naming the wrong line on a non-number, accepts NaN, and
takes 2.5 s to read the clip plus 1.1 s for per-frame world positions (one PyGLM object per
joint per frame), against 0.17 s for both here. The format is small; this reader names the file
and line of every problem and does FK as a few batched matrix products.

What is accepted:
- `HIERARCHY` with one `ROOT`, nested `JOINT`s and `End Site`s, any whitespace and line endings;
- per joint any set of the six channels `X/Y/Zposition`, `X/Y/Zrotation` in any order (usually 3
  or 6). Rotations are intrinsic Euler angles in degrees in the order listed: for
  `Zrotation Xrotation Yrotation` the local rotation is Rz @ Rx @ Ry. A joint's position channels
  replace its OFFSET on those axes (the usual reading of the root's channels);
- `MOTION`, `Frames: N`, `Frame Time: dt`, then N lines of numbers. Lines after the N-th are
  ignored; fewer than N, a line with the wrong count, a non-number, NaN or inf is an error.

World frame conversion (the project's frame: z up, x forward, metres):
- up axis `"y"` (the BVH convention): world (x, y, z) = file (z, x, y), a proper rotation that
  takes file +Y to world +Z and file +Z (where Y-up characters usually face) to world +X;
- up axis `"z"`: file axes are kept;
- `"auto"`: the axis, of y and z, from the feet to the head (joints found by name), else the one
  along which the body is tallest (see `detect_up_axis`).
Units: `"m"`, `"cm"`, `"mm"`, a number (metres per file unit) or `"auto"`, which reads the size of
the zero pose: under 5 units is metres, under 500 centimetres, else millimetres.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.motion.rotations import AXIS_INDEX, axis_rotation, matrix_to_euler, matrix_to_quat

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}
# world = UP_CONVERSION[up] @ file
UP_CONVERSION = {
    "y": np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "z": np.eye(3),
}


class BVHError(UserError, ValueError):
    """A BVH file that cannot be read; the message names the file and line."""


# ----------------------------------------------------------------------------- data types


@dataclass(frozen=True)
class Skeleton:
    """Joint hierarchy in depth-first order (parents before children).

    End Sites are joints too (`is_end`, no channels), named `<parent>_End` (numbered if a joint has
    several) so that FK gives their positions: they mark head tops, finger tips and toe tips.
    offsets (J,3) are in file units in the parent's frame.
    """

    names: tuple[str, ...]
    parents: np.ndarray  # (J,) int, -1 for the root
    offsets: np.ndarray  # (J, 3)
    channels: tuple[tuple[str, ...], ...]  # per joint, in file order
    is_end: np.ndarray  # (J,) bool

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def num_channels(self) -> int:
        return sum(len(c) for c in self.channels)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in the skeleton") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    def channel_start(self) -> np.ndarray:
        """(J,) index of each joint's first channel in a frame row."""
        counts = np.array([len(c) for c in self.channels])
        return np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(int)

    def zero_pose_positions(self) -> np.ndarray:
        """(J,3) joint positions in file units with every rotation zero and the root at 0."""
        pos = np.zeros((self.num_joints, 3))
        for j in range(1, self.num_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos


@dataclass
class BVH:
    """A parsed BVH file: skeleton, frame time and the raw channel values (T, C)."""

    skeleton: Skeleton
    frame_time: float
    values: np.ndarray
    path: str = ""

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        return self.values.shape[0]

    def local_transforms(self, joints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local rotations (T,J,3,3) and translations (T,J,3), file units."""
        return local_transforms(self.skeleton, self.values, joints)

    def unit_scale(self, units: str | float = "auto") -> float:
        return unit_scale(self.skeleton, units)

    def fk(self, up: str = "auto", units: str | float = "auto") -> Pose:
        """World joint positions (metres) and orientations per frame; see module docstring."""
        rot, trans = self.local_transforms()
        pos, glob = forward_kinematics(self.skeleton, rot, trans)
        if up == "auto":
            top, bottom = _head_and_feet(self.skeleton.names)
            axis = detect_up_axis(pos, top, bottom)
        else:
            axis = up
        return to_world(pos, glob, axis, self.unit_scale(units), self.skeleton.names)


@dataclass
class Pose:
    """Joint positions (T,J,3) in metres and orientations (T,J,3,3) in the world frame."""

    positions: np.ndarray
    rotations: np.ndarray
    names: tuple[str, ...]
    up: str = "z"
    scale: float = 1.0  # metres per file unit

    def quaternions(self) -> np.ndarray:
        """Orientations as (T,J,4) wxyz quaternions."""
        return matrix_to_quat(self.rotations)


# ----------------------------------------------------------------------------- kinematics


def with_ancestors(skeleton: Skeleton, joints) -> np.ndarray:
    """Sorted joint indices of `joints` and all their ancestors (what FK of them needs)."""
    keep = set()
    for j in joints:
        j = int(j)
        while j >= 0 and j not in keep:
            keep.add(j)
            j = int(skeleton.parents[j])
    return np.array(sorted(keep), dtype=int)


def local_transforms(
    skeleton: Skeleton, values: np.ndarray, joints: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame local rotations (T,J,3,3) and translations (T,J,3), file units.

    joints: only these (ancestor-closed, see `with_ancestors`) are computed, others stay
    identity; retargeting skips the 30 finger joints of a SeG skeleton this way.
    """
    t = values.shape[0]
    nj = skeleton.num_joints
    sel = np.arange(nj) if joints is None else np.asarray(joints, dtype=int)
    trans = np.broadcast_to(skeleton.offsets, (t, nj, 3)).copy()
    # Every joint's rotation as a product of up to three elementary rotations; a missing one
    # points at an extra zero column (identity).
    angles = np.concatenate([np.deg2rad(values), np.zeros((t, 1))], axis=1)
    zero_col = values.shape[1]
    cols = np.full((nj, 3), zero_col)
    axes = np.zeros((nj, 3), dtype=int)
    start = skeleton.channel_start()
    for j in sel:
        k = 0
        for c, name in enumerate(skeleton.channels[j]):
            col = start[j] + c
            if name.endswith("position"):
                trans[:, j, AXIS_INDEX[name[0]]] = values[:, col]
            else:
                if k == 3:
                    raise BVHError(f"joint {skeleton.names[j]} has more than 3 rotation channels")
                cols[j, k], axes[j, k] = col, AXIS_INDEX[name[0]]
                k += 1
    rot = np.broadcast_to(np.eye(3), (t, nj, 3, 3)).copy()
    part = np.broadcast_to(np.eye(3), (t, len(sel), 3, 3)).copy()
    for k in range(3):
        step = np.empty((t, len(sel), 3, 3))
        for axis in range(3):
            mask = axes[sel, k] == axis
            if mask.any():
                step[:, mask] = axis_rotation(axis, angles[:, cols[sel[mask], k]])
        part = part @ step
    rot[:, sel] = part
    return rot, trans


def forward_kinematics(
    skeleton: Skeleton,
    local_rot: np.ndarray,
    local_trans: np.ndarray,
    joints: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Global positions (T,J,3) and rotations (T,J,3,3) in the file frame and units.

    joints: compute only these (ancestor-closed); the others are left as NaN.
    """
    t, nj = local_rot.shape[:2]
    sel = range(nj) if joints is None else [int(j) for j in joints]
    pos = np.full((t, nj, 3), np.nan)
    rot = np.full((t, nj, 3, 3), np.nan)
    parents = skeleton.parents
    for j in sel:
        p = parents[j]
        if p < 0:
            pos[:, j] = local_trans[:, j]
            rot[:, j] = local_rot[:, j]
            continue
        rot[:, j] = rot[:, p] @ local_rot[:, j]
        pos[:, j] = pos[:, p] + np.einsum("tij,tj->ti", rot[:, p], local_trans[:, j])
    return pos, rot


def to_world(
    positions: np.ndarray,
    rotations: np.ndarray,
    up: str,
    scale: float,
    names: tuple[str, ...],
) -> Pose:
    """Convert file-frame FK results to the world frame (see module docstring) in metres."""
    if up not in UP_CONVERSION:
        raise BVHError(f"up axis must be 'y', 'z' or 'auto', got {up!r}")
    c = UP_CONVERSION[up]
    return Pose(
        positions=(positions @ c.T) * scale,
        rotations=c @ rotations,
        names=names,
        up=up,
        scale=scale,
    )


def detect_up_axis(
    positions: np.ndarray, top: list[int] | None = None, bottom: list[int] | None = None
) -> str:
    """'y' or 'z': the file axis along which the body is tallest, over sampled frames.

    With top/bottom joint indices (e.g. head and feet; `BVH.fk` finds them by name) the axis of
    their median difference is used; otherwise the median bounding-box extent of all joints,
    which a T-pose with the arms along y or z can fool.
    """
    frames = positions[:: max(1, len(positions) // 50)]
    if top and bottom:
        d = np.median(frames[:, top].mean(1) - frames[:, bottom].mean(1), axis=0)
        return "y" if abs(d[1]) >= abs(d[2]) else "z"
    extent = np.median(frames.max(1) - frames.min(1), axis=0)
    return "y" if extent[1] >= extent[2] else "z"


def _head_and_feet(names: tuple[str, ...]) -> tuple[list[int], list[int]]:
    """Joints named like a head and like feet, for telling the up axis of a humanoid."""
    low = [n.rsplit(":", 1)[-1].lower() for n in names]
    top = [i for i, n in enumerate(low) if "head" in n and "end" not in n][:1]
    bottom = [i for i, n in enumerate(low) if any(k in n for k in ("foot", "ankle", "toe"))
              and "end" not in n]  # fmt: skip
    return top, bottom


def unit_scale(skeleton: Skeleton, units: str | float = "auto") -> float:
    """Metres per file unit."""
    if isinstance(units, (int, float)):
        if not (units > 0 and math.isfinite(units)):
            raise BVHError(f"units must be a positive number of metres per unit, got {units}")
        return float(units)
    if units in UNIT_SCALE:
        return UNIT_SCALE[units]
    if units != "auto":
        raise BVHError(f"units must be auto, m, cm, mm or a number, got {units!r}")
    pos = skeleton.zero_pose_positions()
    size = float(np.linalg.norm(pos.max(0) - pos.min(0)))
    if size < 5.0:
        return 1.0
    return 0.01 if size < 500.0 else 0.001


# ----------------------------------------------------------------------------- reading


class _Tokens:
    """Whitespace tokens of the hierarchy with their line numbers."""

    def __init__(self, lines: list[str], path: str):
        self.items: list[tuple[str, int]] = []
        self.path = path
        self.pos = 0
        for n, line in enumerate(lines, 1):
            for tok in line.replace("{", " { ").replace("}", " } ").split():
                self.items.append((tok, n))

    def error(self, message: str, line: int | None = None) -> BVHError:
        if line is None:
            line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return BVHError(f"{self.path}:{line}: {message}")

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def line(self) -> int:
        if self.pos < len(self.items):
            return self.items[self.pos][1]
        return self.items[-1][1] if self.items else 1

    def take(self, what: str = "a token") -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"the hierarchy ends early: expected {what}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.take(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {tok!r}", line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.take(what)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"{what} must be a number, found {tok!r}", line) from None
        if not math.isfinite(value):
            raise self.error(f"{what} is {tok}", line)
        return value


def _parse_hierarchy(tokens: _Tokens) -> Skeleton:
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    is_end: list[bool] = []

    def joint(parent: int, name: str, end: bool) -> None:
        index = len(names)
        names.append(name)
        parents.append(parent)
        is_end.append(end)
        tokens.expect("{")
        tokens.expect("OFFSET")
        offsets.append([tokens.number(f"OFFSET of {name}") for _ in range(3)])
        chans: tuple[str, ...] = ()
        if not end and (tokens.peek() or "").upper() == "CHANNELS":
            tokens.take()
            count_tok, line = tokens.take("the channel count")
            if not count_tok.isdigit():
                raise tokens.error(f"CHANNELS of {name} needs a count, found {count_tok!r}", line)
            listed = []
            for _ in range(int(count_tok)):
                tok, tline = tokens.take(f"a channel name of {name}")
                if tok not in _CHANNELS:
                    raise tokens.error(
                        f"CHANNELS of {name} declares {count_tok} channels but {tok!r} is not a "
                        f"channel name (expected {', '.join(_CHANNELS)})",
                        tline,
                    )
                listed.append(tok)
            if len(set(listed)) != len(listed):
                raise tokens.error(f"CHANNELS of {name} lists a channel twice", line)
            chans = tuple(listed)
        channels.append(chans)
        ends = 0
        while True:
            tok, line = tokens.take(f"'}}' closing {name}")
            upper = tok.upper()
            if tok == "}":
                return
            if end:
                raise tokens.error(
                    f"unexpected {tok!r} inside the End Site of {names[parent]}", line
                )
            if upper == "JOINT":
                child = _rest_of_line(tokens, line, "JOINT")
                joint(index, child, False)
            elif upper == "END":
                tokens.expect("Site")
                ends += 1
                joint(index, f"{name}_End" + (str(ends) if ends > 1 else ""), True)
            else:
                raise tokens.error(
                    f"expected JOINT, End Site or '}}' in {name}, found {tok!r}", line
                )

    tokens.expect("HIERARCHY")
    tok, line = tokens.take("ROOT")
    if tok.upper() != "ROOT":
        raise tokens.error(f"expected ROOT, found {tok!r}", line)
    joint(-1, _rest_of_line(tokens, line, "ROOT"), False)
    if (tokens.peek() or "").upper() == "ROOT":
        raise tokens.error("only one ROOT is supported")
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise tokens.error(f"joint name {dup!r} is used twice")
    return Skeleton(
        names=tuple(names),
        parents=np.array(parents, dtype=int),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        is_end=np.array(is_end, dtype=bool),
    )


def _rest_of_line(tokens: _Tokens, line: int, keyword: str) -> str:
    """A joint name: the tokens after ROOT/JOINT on the same line (names may contain spaces)."""
    parts = []
    while tokens.peek() is not None and tokens.line() == line and tokens.peek() != "{":
        parts.append(tokens.take()[0])
    if not parts:
        raise tokens.error(f"{keyword} needs a name", line)
    return " ".join(parts)


_FRAMES = re.compile(r"^\s*Frames\s*:\s*(\S+)\s*$", re.IGNORECASE)
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S+)\s*$", re.IGNORECASE)


def parse_bvh(text: str, path: str = "<string>") -> BVH:
    """Parse BVH text; any problem raises BVHError naming path and line."""
    lines = text.splitlines()
    motion_at = next((i for i, l in enumerate(lines) if l.strip().upper() == "MOTION"), None)
    if motion_at is None:
        raise BVHError(
            f"{path}:{len(lines)}: no MOTION section (the file ends after the hierarchy)"
        )
    tokens = _Tokens(lines[:motion_at], path)
    if not tokens.items:
        raise BVHError(f"{path}:1: no HIERARCHY before MOTION")
    skeleton = _parse_hierarchy(tokens)
    if tokens.peek() is not None:
        raise tokens.error(f"unexpected {tokens.peek()!r} after the hierarchy")

    rest = [(n, l) for n, l in enumerate(lines[motion_at + 1 :], motion_at + 2) if l.strip()]
    if len(rest) < 2:
        raise BVHError(f"{path}:{len(lines)}: MOTION needs 'Frames:' and 'Frame Time:' lines")
    (n_line, frames_line), (t_line, time_line) = rest[0], rest[1]
    m = _FRAMES.match(frames_line)
    if not m or not m.group(1).isdigit():
        raise BVHError(f"{path}:{n_line}: expected 'Frames: N', found {frames_line.strip()!r}")
    declared = int(m.group(1))
    m = _FRAME_TIME.match(time_line)
    try:
        frame_time = float(m.group(1)) if m else float("nan")
    except ValueError:
        frame_time = float("nan")
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise BVHError(
            f"{path}:{t_line}: expected 'Frame Time: seconds' (> 0), found {time_line.strip()!r}"
        )
    if declared == 0:
        raise BVHError(f"{path}:{n_line}: the file declares 0 frames")

    data = rest[2 : 2 + declared]
    if len(data) < declared:
        last = data[-1][0] if data else t_line
        raise BVHError(
            f"{path}:{last}: truncated: 'Frames: {declared}' but only {len(data)} frame lines"
        )
    values = _parse_frames(data, skeleton.num_channels, path)
    return BVH(skeleton=skeleton, frame_time=frame_time, values=values, path=path)


def _parse_frames(data: list[tuple[int, str]], channels: int, path: str) -> np.ndarray:
    for n, line in data:
        count = len(line.split())
        if count != channels:
            raise BVHError(
                f"{path}:{n}: frame has {count} values but the hierarchy declares "
                f"{channels} channels"
            )
    # One C-level parse of all frames (no per-token Python objects: long takes stay small);
    # on any unreadable token it stops early, and the slow path finds and names the line.
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            flat = np.fromstring(" ".join(line for _, line in data), sep=" ")
        except (ValueError, DeprecationWarning):
            flat = None
    if flat is None or flat.size != len(data) * channels:
        for n, line in data:
            for tok in line.split():
                try:
                    float(tok)
                except ValueError:
                    raise BVHError(f"{path}:{n}: {tok!r} is not a number") from None
            with warnings.catch_warnings():
                warnings.simplefilter("error", DeprecationWarning)
                try:
                    np.fromstring(line, sep=" ")
                except (ValueError, DeprecationWarning):
                    raise BVHError(f"{path}:{n}: this frame's values cannot be read") from None
        raise BVHError(f"{path}: the frame values cannot be read")
    values = flat.reshape(len(data), channels)
    bad = ~np.isfinite(values)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        token = data[r][1].split()[c]
        raise BVHError(f"{path}:{data[r][0]}: value {token!r} in column {c + 1} is not finite")
    return values


def load_bvh(path: str | Path) -> BVH:
    """Read a BVH file; a missing, unreadable or malformed file raises BVHError."""
    path = Path(path)
    if not path.is_file():
        raise BVHError(f"BVH file not found: {path}")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # names in old exporters' code pages
    return parse_bvh(text, str(path))


# ----------------------------------------------------------------------------- writing


def pose_to_values(
    skeleton: Skeleton,
    local_rot: np.ndarray,
    root_pos: np.ndarray | None = None,
    local_trans: np.ndarray | None = None,
) -> np.ndarray:
    """Channel values (T,C) for local rotations (T,J,3,3) in the skeleton's channel orders.

    Position channels take local_trans (T,J,3) if given, the root's take root_pos (T,3), and
    any other joint's take its OFFSET.
    """
    t = local_rot.shape[0]
    values = np.zeros((t, skeleton.num_channels))
    start = skeleton.channel_start()
    for j, chans in enumerate(skeleton.channels):
        if not chans:
            continue
        if local_trans is not None:
            trans = local_trans[:, j]
        elif j == 0 and root_pos is not None:
            trans = root_pos
        else:
            trans = np.broadcast_to(skeleton.offsets[j], (t, 3))
        rot_chans = [c for c in chans if c.endswith("rotation")]
        if rot_chans:
            order = "".join(c[0] for c in rot_chans)
            if len(order) != 3:
                raise BVHError(f"joint {skeleton.names[j]}: writing needs 3 rotation channels")
            eul = np.rad2deg(matrix_to_euler(local_rot[:, j], order))
        for c, name in enumerate(chans):
            col = start[j] + c
            if name.endswith("position"):
                values[:, col] = trans[:, AXIS_INDEX[name[0]]]
            else:
                values[:, col] = eul[:, rot_chans.index(name)]
    return values


def format_bvh(skeleton: Skeleton, values: np.ndarray, frame_time: float, digits: int = 6) -> str:
    """BVH text of a skeleton and channel values (T,C)."""
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        if skeleton.is_end[j]:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {skeleton.names[j]}")
        out.append(pad + "{")
        off = " ".join(f"{v:.{digits}f}" for v in skeleton.offsets[j])
        out.append(f"{pad}\tOFFSET {off}")
        if not skeleton.is_end[j]:
            chans = skeleton.channels[j]
            out.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}".rstrip())
        for c in skeleton.children(j):
            emit(c, depth + 1)
        out.append(pad + "}")

    emit(0, 0)
    out += ["MOTION", f"Frames: {len(values)}", f"Frame Time: {frame_time:.8f}"]
    out += [" ".join(f"{v:.{digits}f}" for v in row) for row in values]
    return "\n".join(out) + "\n"


def write_bvh(path: str | Path, skeleton: Skeleton, values: np.ndarray, frame_time: float) -> Path:
    """Write a BVH file (tab-indented hierarchy, one frame per line)."""
    if values.ndim != 2 or values.shape[1] != skeleton.num_channels:
        raise BVHError(
            f"values must be (T, {skeleton.num_channels}) for this skeleton, got {values.shape}"
        )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(format_bvh(skeleton, values, frame_time))
    return path
