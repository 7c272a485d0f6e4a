"""The guard that keeps user data out of the g1talk source tree.

Libraries built from user data (a copy of SeG, one's own BVH clips) may not be redistributed,
so they are never written inside the checkout this package runs from: `refuse_inside_source_tree`
raises LibraryError for such a target. An installed package has no source tree to protect.
"""

from __future__ import annotations

from pathlib import Path

from gesture.library.errors import LibraryError


def source_tree() -> Path | None:
    """The g1talk checkout this module runs from (None for an installed package)."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "pyproject.toml").is_file() and (root / "gesture").is_dir() else None


def refuse_inside_source_tree(out: Path, what: str = "a gesture library") -> None:
    """Libraries built from user data (SeG, own BVH) must never land in the repository."""
    tree = source_tree()
    target = Path(out).resolve()
    if tree is not None and (target == tree or tree in target.parents):
        raise LibraryError(f"refusing to write {what} to {out}: it is inside the g1talk source "
                           f"tree {tree}, and user or SeG data must never be committed there; "
                           "choose a directory outside it")  # fmt: skip
