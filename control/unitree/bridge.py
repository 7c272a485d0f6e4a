"""The controller side on DDS: g1talk's controllers driving a G1 through LowState / LowCmd.

`DdsRobot` stands where control.sim.G1Sim stands in a session: the Stepper calls
`step_motors(targets)` at 50 Hz and the controllers read it as an
control.estimation.EstimatedRobot (measured joints and IMU, estimated base), since on the
robot nothing else exists. Underneath, a command process (control.unitree.link) answers every
LowState (500 Hz on the robot) with a LowCmd_ at once: the latest 50 Hz targets held, q* dq*
tau_ff with the gain set's kp kd, `mode_machine` copied from the state, the state's tick in
reserve[0], the SDK's CRC. No command is sent before the first step (the start ramp), so the
robot's own controller keeps it standing while the models load.

Safety (control.safety): `reset(pose)` ramps from the measured pose to `pose` over `ramp_s`
under the baseline controller; the watchdog damps every motor (kp 0, kd `damping_kd`) and
fails the next step with `RobotFault` (control.unitree.link lists when); `close()` damps
before it returns, on every exit. Between the session's steps (a
reply being written, a user typing) a keeper thread stands the robot at its last targets under
the baseline controller, so a stalled pipeline never leaves it on bare PD.
"""

from __future__ import annotations

import subprocess
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from control.baseline import BaselineController
from control.command import MotorTargets
from control.errors import UserError
from control.estimation import EstimatedRobot, RobotMeasurement, check_measurement
from control.joints import NUM_JOINTS, gains, home_pose
from control.reference import ReferenceFrame
from control.robot import CONTROL_DT, load_model
from control.safety import SafetyConfig, TargetFilter, ramp_targets
from control.sim import SimConfig, StepResult
from control.unitree.channel import DdsConfig
from control.unitree.link import Link, start_command_loop


class RobotConnectionError(UserError):
    """No LowState arrived: no robot (or robot sim) on that interface and domain."""


class RobotFault(UserError):
    """The watchdog damped the robot; the message says why (exit code 1)."""

    exit_code = 1


@dataclass
class BridgeStats:
    """The command process's counters, read from the shared block."""

    link: Link
    started: float = field(default_factory=time.perf_counter)

    @property
    def states(self) -> int:
        return int(self.link.block["states"])

    @property
    def commands(self) -> int:
        return int(self.link.block["commands"])

    @property
    def crc_errors(self) -> int:
        return int(self.link.block["crc_errors"])

    @property
    def damped_at_ns(self) -> int | None:
        return int(self.link.block["damped_at_ns"]) if self.link.fault else None

    def rates(self) -> dict:
        dt = max(time.perf_counter() - self.started, 1e-9)
        return {"state_hz": round(self.states / dt, 1), "cmd_hz": round(self.commands / dt, 1),
                "crc_errors": self.crc_errors}  # fmt: skip


class DdsRobot(EstimatedRobot):
    """A G1 on DDS as the session's robot (module docstring)."""

    def __init__(self, dds: DdsConfig, config: SimConfig = SimConfig(),
                 safety: SafetyConfig = SafetyConfig()):  # fmt: skip
        super().__init__(load_model(config.robot), config, source=self)
        self.dds, self.safety = dds, safety
        g = gains(config.robot.gain_set)
        self.kp, self.kd = g.kp.astype(np.float32), g.kd.astype(np.float32)
        self.decimation = 1
        self.link = Link.create()
        self._process = None
        self._targets: MotorTargets | None = None
        self.stats = BridgeStats(self.link)
        self._running = True
        self._filter = TargetFilter(safety, dt=CONTROL_DT)
        self._tick_due: float | None = None
        self.time_s = 0.0
        self._stand = BaselineController(self)  # the start ramp's and the keeper's controller
        self._step_lock = threading.Lock()
        self._last_step = 0.0
        self._keeper = threading.Thread(target=self._keep, name="g1talk-keeper", daemon=True)
        self._pending: np.ndarray | None = None  # the pose the first step ramps to
        self.late_steps: list[float] = []  # s each late control step started after its time
        self.kept_steps = 0  # control periods the keeper filled

    @property
    def control_dt(self) -> float:
        return CONTROL_DT

    # ------------------------------------------------------------------ connection
    @property
    def fault(self) -> str | None:
        return self.link.fault

    def connect(self, timeout_s: float = 5.0) -> None:
        """Start the command process and wait for the first LowState."""
        self._process = start_command_loop(self.link, self.dds.interface, self.dds.domain,
                                           self.safety)  # fmt: skip
        t0 = time.perf_counter()
        while self.link.state() is None:
            if self.link.fault is not None or self._process.poll() is not None:
                why = self.link.fault or f"the command process exited ({self._process.returncode})"
                self.close()
                raise RobotConnectionError(f"DDS on {self.dds.interface}: {why}")
            if time.perf_counter() - t0 > timeout_s:
                self.close()
                raise RobotConnectionError(
                    f"no LowState on {self.dds.interface} domain {self.dds.domain} within "
                    f"{timeout_s:.0f} s: is the robot (or `g1talk robot sim`) running there?")
            time.sleep(0.01)
        self.restart()

    def measurement(self) -> RobotMeasurement:
        s = self.link.state()
        imu, ms = s["imu_state"], s["motor_state"][:NUM_JOINTS]
        return RobotMeasurement(
            imu["quaternion"].astype(np.float64), imu["gyroscope"].astype(np.float64),
            imu["accelerometer"].astype(np.float64), ms["q"].astype(np.float64),
            ms["dq"].astype(np.float64),
        )  # fmt: skip

    def _set_targets(self, t: MotorTargets) -> None:
        self._targets = t
        self.link.put_targets(t.q, t.dq, t.tau, self.kp, self.kd)

    # ------------------------------------------------------------------ the Stepper's side
    def reset(self, joint_pos: np.ndarray | None = None, root_xy=(0.0, 0.0), root_quat=None) -> None:
        """Start estimating where the robot stands; the first step then ramps from the measured
        pose to `joint_pos` (home) in real time. Until then nothing is commanded: the models
        load while the robot's own controller still holds it."""
        self.restart()
        self._pending = home_pose() if joint_pos is None else np.asarray(joint_pos, np.float64)

    def _ramp(self, goal: np.ndarray) -> None:
        start = self.joint_pos
        self._filter.reset(start)
        steps = max(1, int(round(self.safety.ramp_s / CONTROL_DT)))
        z = np.zeros(NUM_JOINTS)
        for k in range(1, steps + 1):
            q = ramp_targets(start, goal, k * CONTROL_DT, self.safety.ramp_s)
            frame = ReferenceFrame(q, z, z, self.root_pos, np.array([1.0, 0.0, 0.0, 0.0]))
            self.step_motors(self._stand.motor_targets(frame), filtered=False)
        if not self._keeper.is_alive():
            self._keeper.start()

    def _keep(self) -> None:
        """While the session does not step (a reply being written, a user typing), stand at
        the last targets under the baseline at 50 Hz: held targets alone let the robot drift."""
        z = np.zeros(NUM_JOINTS)
        while self._running and self.fault is None:
            time.sleep(CONTROL_DT)
            with self._step_lock:
                if time.perf_counter() - self._last_step < 2 * CONTROL_DT or self._targets is None:
                    continue
                q = self._targets.q.astype(np.float64)
                meas = self.measurement()
                if check_measurement(meas):
                    self.update(meas, CONTROL_DT)
                frame = ReferenceFrame(q, z, z, self.root_pos, np.array([1.0, 0.0, 0.0, 0.0]))
                t = self._stand.motor_targets(frame)
                self._set_targets(MotorTargets(q, z, t.tau))
                self.kept_steps += 1

    def step(self, ctrl: np.ndarray) -> StepResult:
        """Folded servo targets (control.command): sent as q* with no feed-forward."""
        z = np.zeros(NUM_JOINTS)
        return self.step_motors(MotorTargets(np.asarray(ctrl, dtype=np.float64), z, z))

    def step_motors(self, targets: MotorTargets, filtered: bool = True) -> StepResult:
        """Hand the targets to the command thread and wait out the control period."""
        if self.fault is not None:
            raise RobotFault(f"robot damped: {self.fault}")
        if self._pending is not None:
            goal, self._pending = self._pending, None
            self._ramp(goal)
        if not filtered:  # the Stepper filters its controllers; the ramp filters here
            targets = self._filter(targets)
        with self._step_lock:
            self._set_targets(targets)
        now = time.perf_counter()
        self._tick_due = (now if self._tick_due is None or now - self._tick_due > 0.1
                          else self._tick_due) + CONTROL_DT  # fmt: skip
        wait = self._tick_due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        else:
            self.late_steps.append(-wait)
        with self._step_lock:
            meas = self.measurement()
            if not check_measurement(meas):
                self.link.trip("the robot reported a non-finite value")
            else:
                self.update(meas, CONTROL_DT)
            self._last_step = time.perf_counter()
        self.time_s += CONTROL_DT
        if self.fault is not None:
            raise RobotFault(f"robot damped: {self.fault}")
        return StepResult(time=self.time_s, fell=False, unstable=False)

    def apply_push(self, force_xyz, body=None) -> None:
        raise RobotFault("a real robot cannot be pushed by software")

    def clear_push(self) -> None:
        """Nothing to clear: no software forces act on a real robot."""

    @property
    def unstable(self) -> bool:
        return False

    @property
    def fell(self) -> bool:
        return self.fault is not None

    def close(self) -> None:
        """Damp every motor, then stop the command process (safe to call twice)."""
        if not self._running:
            return
        self._running = False
        if self._keeper.is_alive():
            self._keeper.join(timeout=1.0)
        if self._process is not None and self._process.poll() is None:
            self.link.block["stop"] = 1  # the loop damps for 0.1 s, then ends
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
        self.link.close()
