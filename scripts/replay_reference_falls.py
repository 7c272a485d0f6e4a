"""Falls of a controller on a recording's reference motion, under different slew limits.

    python scripts/replay_reference_falls.py long.rrd --speeds 7 5 4 [--controller policy]

The recording's reference joints (what the gesture stack sent) are replayed in windows of
`--window` seconds, each starting at the reference pose, once per joint-speed limit; the slew
limit is the synthesizer's own. The last stdout line is a JSON object: per limit, the falls and
the windows they happened in.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from agent.media.rrd_reader import read_recording
from control.controllers import make_controller
from control.joints import G1_JOINTS
from control.rollout import rollout
from control.sim import G1Sim
from gesture.synthesize import FPS, _rate_limited, stance_motion


def reference_rows(path: Path) -> np.ndarray:
    rec = read_recording(path)
    cols = []
    for j in G1_JOINTS:
        e = rec.entities[f"/joints/{j}/reference"]
        cols.append(np.asarray([np.ravel(v)[0] for v in next(iter(e.columns.values()))], float))
    return np.stack(cols, 1)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("recording", type=Path)
    p.add_argument("--speeds", type=float, nargs="+", default=[7.0], help="rad/s limits to try.")
    p.add_argument("--controller", default="policy", help="policy, baseline or pd.")
    p.add_argument("--window", type=float, default=20.0, help="Seconds per replay window.")
    args = p.parse_args()
    rows = reference_rows(args.recording)
    n = int(args.window * FPS)
    sim = G1Sim()
    controller = make_controller(args.controller, sim)
    out = {}
    for speed in args.speeds:
        limited = _rate_limited(rows, rows[0], speed / FPS)
        falls = []
        for w0 in range(0, len(limited) - int(FPS), n):
            result = rollout(stance_motion(limited[w0 : w0 + n]), sim, controller)
            if result.fell:
                falls.append(round(w0 / FPS + result.fall_time, 2))
        out[str(speed)] = {"falls": len(falls), "fall_times_s": falls}
        print(f"{speed} rad/s: {out[str(speed)]}", file=sys.stderr)
    print(json.dumps({"recording": str(args.recording), "controller": args.controller,
                      "seconds": round(len(rows) / FPS, 1), "by_max_joint_speed": out}))  # fmt: skip


if __name__ == "__main__":
    main()
