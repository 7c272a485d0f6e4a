"""The robot sim's own recording: what the simulated G1 did, as rerun time series.

`robot/joint_pos` (29 series in G1_JOINTS order, rad) and `robot/pelvis_pos` (x, y, z, m)
at 50 Hz on the `sim_time` timeline: two log calls a frame, so recording costs the 500 Hz loop
little. The session's recording (agent.media) holds what the
controller saw; this one holds the ground truth the controller never sees.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from control.joints import G1_JOINTS
from control.robot import RobotIndex


class RobotRecorder:
    def __init__(self, path: str | Path, model: mujoco.MjModel):
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream("g1talk-robot-sim")
        self.rec.save(str(path))
        self.index = RobotIndex.of(model)
        self.rec.log("robot/joint_pos", rr.SeriesLines(names=list(G1_JOINTS)), static=True)

    def log_frame(self, t: float, data: mujoco.MjData) -> None:
        rr, rec = self._rr, self.rec
        rec.set_time("sim_time", duration=t)
        rec.log("robot/joint_pos", rr.Scalars(np.asarray(data.qpos[self.index.qpos_adr], np.float64)))
        rec.log("robot/pelvis_pos", rr.Scalars(np.asarray(data.qpos[:3], np.float64)))

    def close(self) -> None:
        self.rec.flush()
