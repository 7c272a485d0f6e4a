"""G1 motion as CSV: the G1 Moves / GMR / BeyondMimic layout.

One row per frame, no header, 36 columns: root position x y z (m, world, z up), root
quaternion x y z w, then the 29 joint angles (rad) in G1_JOINTS order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.joints import NUM_JOINTS
from control.motion.g1motion import G1Motion, MotionError

CSV_COLUMNS = 3 + 4 + NUM_JOINTS


def load_csv(path: str | Path, fps: float = 60.0) -> G1Motion:
    """Read a motion CSV (quaternion x y z w); errors name the file and line."""
    path = Path(path)
    if not path.is_file():
        raise MotionError(f"motion CSV not found: {path}")
    rows = []
    with path.open() as f:
        for lineno, line in enumerate(f, start=1):
            line = line.strip()
            if not line:
                continue
            parts = line.replace(";", ",").split(",")
            if len(parts) != CSV_COLUMNS:
                raise MotionError(
                    f"{path}:{lineno}: expected {CSV_COLUMNS} values (root pos 3, quat xyzw 4, "
                    f"{NUM_JOINTS} joints), got {len(parts)}"
                )
            try:
                rows.append([float(p) for p in parts])
            except ValueError:
                raise MotionError(f"{path}:{lineno}: not a number in {line[:60]!r}") from None
    if not rows:
        raise MotionError(f"{path} has no frames")
    a = np.asarray(rows)
    if not np.all(np.isfinite(a)):
        bad = int(np.argwhere(~np.isfinite(a))[0][0]) + 1
        raise MotionError(f"{path}: non-finite value in frame {bad}")
    quat_wxyz = a[:, [6, 3, 4, 5]]
    return G1Motion(fps, a[:, :3], quat_wxyz, a[:, 7:], source=str(path))


def save_csv(motion: G1Motion, path: str | Path) -> Path:
    """Write the CSV layout above (what GMR / BeyondMimic tooling reads)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    quat_xyzw = motion.root_quat[:, [1, 2, 3, 0]]
    table = np.concatenate([motion.root_pos, quat_xyzw, motion.joint_pos], axis=1)
    np.savetxt(path, table, delimiter=",", fmt="%.6f")
    return path
