"""Write the project's own BVH takes for the retargeting benchmark's ground-contact check.

    python scripts/make_test_takes.py OUT_DIR
    g1talk bench retarget OUT_DIR --json

Four takes from the generated skeletons of tests/bvh_fixtures.py (SeG-like and LAFAN-like
joint names): a deep one-sided crouch on each skeleton in which the bent knee goes past the
G1's knee range, a walk and a standing gesture take.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from bvh_fixtures import (
    gesture_clip,
    lafan_spec,
    one_sided_crouch_clip,
    seg_spec,
    walk_clip,
    write_motion,
)


def main() -> None:
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    seg, lafan = seg_spec(), lafan_spec()
    write_motion(out / "crouch_l_seg.bvh", seg, *one_sided_crouch_clip(seg))
    write_motion(out / "crouch_r_lafan.bvh", lafan,
                 *one_sided_crouch_clip(lafan, side="r", knee_deg=175.0))  # fmt: skip
    write_motion(out / "walk_seg.bvh", seg, *walk_clip(seg, seconds=3.0))
    write_motion(out / "gesture_seg.bvh", seg, *gesture_clip(seg, seconds=3.0, seed=1))
    print(out)


if __name__ == "__main__":
    main()
