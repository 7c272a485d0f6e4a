"""A user's own clip files as library entries: `motion_from_file` and `add_clip`.

A clip is a G1Motion .npz (resampled to the reference rate) or a BVH, retargeted onto the G1 in
upper-body mode (gesture.mocap.retarget). `add_clip` puts one into a library directory of the
user's (never inside the source tree), with its phases detected.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from control.errors import UserError
from control.motion import REFERENCE_FPS, G1Motion, MotionError
from gesture.library.entry import GestureEntry, normalize_label
from gesture.library.errors import LibraryError
from gesture.library.model import METADATA_FILE, GestureLibrary
from gesture.library.phases import detect_phases
from gesture.library.source_guard import refuse_inside_source_tree
from gesture.mocap import RetargetConfig, retarget_bvh


def motion_from_bvh(path: Path) -> tuple[G1Motion, dict]:
    """Retarget a BVH in upper-body mode (gesture.mocap.retarget) and resample to the reference rate."""
    result = retarget_bvh(path, RetargetConfig(upper_body=True, preset=None))
    motion = result.motion.resample(REFERENCE_FPS)
    motion.source = str(path)
    return motion, result.metrics.as_dict()


def motion_from_file(path: str | Path) -> G1Motion:
    """A G1 clip from a .npz (G1Motion) or a .bvh (retargeted, upper body)."""
    path = Path(path)
    if not path.is_file():
        raise LibraryError(f"clip not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        try:
            return G1Motion.load(path).resample(REFERENCE_FPS)
        except MotionError as exc:
            raise LibraryError(str(exc)) from None
    if suffix == ".bvh":
        try:
            return motion_from_bvh(path)[0]
        except UserError as exc:
            raise LibraryError(f"{path}: {exc}") from None
    raise LibraryError(f"{path}: a clip must be a .bvh or a G1Motion .npz, not {suffix or 'that'}")


def add_clip(library_dir: str | Path, clip: str | Path, label: str, meaning: str,
             description: str = "", example: str = "", tags: Iterable[str] = (),
             source: str = "", index: str = "") -> GestureEntry:  # fmt: skip
    """Add one clip to the library at `library_dir` (created when absent), phases detected."""
    out = Path(library_dir)
    refuse_inside_source_tree(out)
    if not normalize_label(label):
        raise LibraryError("--label must not be empty")
    library = GestureLibrary.load(out) if (out / METADATA_FILE).is_file() else GestureLibrary()
    motion = motion_from_file(clip)
    entry = GestureEntry(
        name=library.next_name(label), label=normalize_label(label), motion=motion,
        phases=detect_phases(motion), meaning=meaning.strip(), description=description.strip(),
        example=example.strip(), index=index.strip(), source=source.strip() or Path(clip).name,
        tags=tuple(t.strip() for t in tags if t.strip()), phases_from="auto",
    )  # fmt: skip
    library.add(entry)
    library.save(out)
    return entry
