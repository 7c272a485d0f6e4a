"""G1 Moves, the real motion capture bundled with g1talk (CC BY 4.0; see data/g1_moves/README.md).

59 clips (dance, karate, bonus), already retargeted to the G1 by the dataset's authors, 60 fps.
They are stored in `data/g1_moves/<category>/<clip>.npz` as exact integer differences of the
original CSV's six-decimal values (`scripts/bundle_g1_moves.py`), so a bundled clip is
bit-identical to its CSV. `G1MovesSet.locate()` finds the set: a directory given by the caller,
else `$G1TALK_G1_MOVES`, else the bundled copy. A directory may hold the bundled `.npz` layout or
the original `<category>/<clip>.csv` files. Every consumer records `G1MovesSet.summary()` (count
and content hash) in its results, so numbers say which data they came from.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.motion.csv_io import load_csv
from control.motion.g1motion import G1Motion

BUNDLED_DIR = Path(__file__).parent / "data" / "g1_moves"
ENV = "G1TALK_G1_MOVES"
BUNDLED_CLIPS = 59


class G1MovesError(UserError):
    """G1 Moves missing, empty or unreadable."""


@dataclass(frozen=True)
class G1MovesSet:
    """The clips of one G1 Moves directory, by name `<category>/<clip>`, sorted."""

    root: Path
    files: tuple[Path, ...]

    @classmethod
    def locate(cls, directory: Path | None = None) -> G1MovesSet:
        """The set in `directory`, else `$G1TALK_G1_MOVES`, else the bundled copy."""
        env = os.environ.get(ENV)
        root = Path(directory) if directory is not None else Path(env) if env else BUNDLED_DIR
        where = "--g1-moves" if directory is not None else ENV if env else "the bundled copy"
        if not root.is_dir():
            raise G1MovesError(f"G1 Moves: {root} ({where}) is not a directory")
        files = tuple(sorted(root.glob("*/*.npz"))) or tuple(sorted(root.glob("*/*.csv")))
        if not files:
            raise G1MovesError(f"G1 Moves: no <category>/<clip>.npz or .csv files in {root} "
                               f"({where})")  # fmt: skip
        return cls(root, files)

    @property
    def names(self) -> list[str]:
        return [f"{f.parent.name}/{f.stem}" for f in self.files]

    def __len__(self) -> int:
        return len(self.files)

    def load(self, index: int) -> G1Motion:
        """Clip `index` of the sorted list, at its own 60 fps."""
        path = self.files[index]
        if path.suffix == ".csv":
            return load_csv(path)
        try:
            with np.load(path) as data:
                micro = np.cumsum(data["micro_deltas"].astype(np.int64), axis=0)
                fps = float(data["fps"])
        except (OSError, KeyError, ValueError) as exc:
            raise G1MovesError(f"G1 Moves: cannot read {path}: {exc}") from None
        a = micro / 1e6
        return G1Motion(fps, a[:, :3], a[:, [6, 3, 4, 5]], a[:, 7:], source=str(path))

    def digest(self) -> str:
        """sha256 (first 16 hex digits) over the clips' names and bytes."""
        h = hashlib.sha256()
        for name, f in zip(self.names, self.files):
            h.update(name.encode())
            h.update(f.read_bytes())
        return h.hexdigest()[:16]

    def summary(self) -> dict:
        """What a benchmark or a training config records of the data it used."""
        bundled = self.root.resolve() == BUNDLED_DIR.resolve()
        return {"clips": len(self), "sha256": self.digest(),
                "source": "bundled" if bundled else str(self.root)}  # fmt: skip
