"""Pack the G1 Moves CSV files into the compact copy bundled in control/motion/data/g1_moves/.

Usage: python scripts/bundle_g1_moves.py G1_MOVES_DIR

Each `<category>/<clip>.csv` (60 fps, 36 columns with six decimals: root position, root
quaternion x y z w, 29 joints) becomes `<category>/<clip>.npz` holding the values in millionths as
int32, differenced along time (small numbers compress well), plus the frame rate. Decoding
(`control.motion.g1_moves`) sums the differences and divides by 1e6, which gives exactly the
doubles the CSV text parses to: the bundled motions are bit-identical to the CSV files.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "control" / "motion" / "data" / "g1_moves"


def pack(csv: Path, out: Path) -> None:
    rows = [line.split(",") for line in csv.read_text().split()]
    micro = np.array([[int(round(float(v) * 1e6)) for v in r] for r in rows], dtype=np.int64)
    assert np.array_equal(micro / 1e6, np.array(rows, dtype=float)), csv  # six decimals exactly
    deltas = np.diff(micro, axis=0, prepend=0)
    assert np.abs(deltas).max() < 2**31
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out, micro_deltas=deltas.astype(np.int32), fps=np.float64(60.0))


def main(src: Path) -> None:
    files = sorted(src.glob("*/*.csv"))
    if not files:
        sys.exit(f"no */*.csv under {src}")
    for csv in files:
        pack(csv, OUT / csv.parent.name / f"{csv.stem}.npz")
        print(csv.relative_to(src))
    for name in ("manifest.json",):
        if (src / name).is_file():
            shutil.copy(src / name, OUT / name)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
