"""The robot sim's own recording: what the simulated G1 did, as rerun time series.

One entity per joint (`robot/joint_pos/<joint>`, rad) plus the pelvis position
(`robot/pelvis_pos`, m), at 50 Hz on the `sim_time` timeline. The session's recording (agent.media) holds what the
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

    def log_frame(self, t: float, data: mujoco.MjData) -> None:
        rr, rec = self._rr, self.rec
        rec.set_time("sim_time", duration=t)
        q = data.qpos[self.index.qpos_adr]
        for name, value in zip(G1_JOINTS, q):
            rec.log(f"robot/joint_pos/{name}", rr.Scalars(float(value)))
        rec.log("robot/pelvis_pos", rr.Scalars(np.asarray(data.qpos[:3], np.float64)))

    def close(self) -> None:
        self.rec.flush()
