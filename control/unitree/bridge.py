"""The controller side on DDS: g1talk's controllers driving a G1 through LowState / LowCmd.

`DdsRobot` stands where control.sim.G1Sim stands in a session: the Stepper calls
`step_motors(targets)` at 50 Hz and the controllers read it as an
control.estimation.EstimatedRobot (measured joints and IMU, estimated base), since on the
robot nothing else exists. Underneath, a command process (control.unitree.link) answers every
LowState (500 Hz on the robot) with a LowCmd_ at once: the latest 50 Hz targets held, q* dq*
tau_ff with the gain set's kp kd, `mode_machine` copied from the state, the state's tick in
reserve[0], the SDK's CRC. No command is sent before the session's first step (the start
ramp): while the models load the robot stays as it is.

Safety (control.safety): the first step ramps from the pose measured then to the session's
first pose over `ramp_s` under the baseline controller; the watchdog damps every motor (kp 0, kd `damping_kd`) and
fails the next step with `RobotFault` (control.unitree.link lists when); `close()` damps
before it returns, on every exit. Between the session's steps (a
reply being written, a user typing) a keeper thread stands the robot at its last targets under
the baseline controller, so a stalled pipeline never leaves it on bare PD.
"""

from __future__ import annotations

import subprocess
import threading
import time
from dataclasses import dataclass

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

G1_29DOF_MACHINES = (5,)  # LowState_.mode_machine of the 29-DoF G1 (Unitree SDK2's G1 config)
LINK_TIMEOUT_NS = 100_000_000  # no state passed on by the command process for 0.1 s


class RobotConnectionError(UserError):
    """No LowState arrived: no robot (or robot sim) on that interface and domain."""


class RobotFault(UserError):
    """The watchdog damped the robot; the message says why (exit code 1)."""

    exit_code = 1


@dataclass
class BridgeStats:
    """The command process's counters, read from the shared block."""

    link: Link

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


class DdsRobot(EstimatedRobot):
    """A G1 on DDS as the session's robot (module docstring)."""

    def __init__(self, dds: DdsConfig, config: SimConfig = SimConfig(),
                 safety: SafetyConfig = SafetyConfig()):  # fmt: skip
        super().__init__(load_model(config.robot), config, source=self)
        self.dds, self.safety = dds, safety
        g = gains(config.robot.gain_set)
        self.kp, self.kd = g.kp.astype(np.float32), g.kd.astype(np.float32)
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
        self._stepping = False  # the main thread is computing a step: the keeper waits
        self._estimated_at: float | None = None
        self.late_steps = 0  # 50 Hz steps that began more than a period late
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
        machine = int(self.link.state()["mode_machine"])
        if machine not in G1_29DOF_MACHINES:
            self.close()
            raise RobotConnectionError(
                f"the robot on {self.dds.interface} reports mode_machine {machine}: not the "
                f"29-DoF G1 g1talk drives ({', '.join(map(str, G1_29DOF_MACHINES))})")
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
        if not (np.all(np.isfinite(t.q)) and np.all(np.isfinite(t.dq))
                and np.all(np.isfinite(t.tau))):  # fmt: skip
            self.link.trip("the controller produced a non-finite target")
            raise RobotFault(f"robot damped: {self.fault}")
        self._targets = t
        self.link.put_targets(t.q, t.dq, t.tau, self.kp, self.kd)

    def _check_link(self) -> None:
        """Raise RobotFault when the watchdog damped, or the command process is gone or stuck."""
        if self.fault is None:
            if self._process is not None and self._process.poll() is not None:
                self.link.trip(f"the command process exited ({self._process.returncode})")
            elif (self._targets is not None
                  and time.monotonic_ns() - int(self.link.block["state_ns"]) > LINK_TIMEOUT_NS):
                self.link.trip("the command process stopped passing on LowStates")
        if self.fault is not None:
            raise RobotFault(f"robot damped: {self.fault}")

    # ------------------------------------------------------------------ the Stepper's side
    def reset(self, joint_pos: np.ndarray | None = None, root_xy=(0.0, 0.0), root_quat=None) -> None:
        """The pose the robot ramps to when the session starts stepping (`ready`). Until then
        nothing is commanded and the robot stays as it is (released for low-level control:
        damped in its gantry) while the models load."""
        self._pending = home_pose() if joint_pos is None else np.asarray(joint_pos, np.float64)

    def ready(self) -> bool:
        """Before each control step's targets are computed: run the start ramp the first time
        (True then: the Stepper restarts its filter at the pose reached), and keep the keeper
        off while the step is being computed."""
        self._check_link()
        ramped = False
        if self._pending is not None:
            goal, self._pending = self._pending, None
            self._ramp(goal)
            ramped = True
        with self._step_lock:
            self._stepping = True
        return ramped

    def _ramp(self, goal: np.ndarray) -> None:
        """From the pose measured now to `goal` over `ramp_s`, under the baseline controller."""
        self.restart()
        start = self.joint_pos
        self._filter.reset(start)
        steps = max(1, round(self.safety.ramp_s / CONTROL_DT))
        for k in range(1, steps + 1):
            q = ramp_targets(start, goal, k * CONTROL_DT, self.safety.ramp_s)
            frame = ReferenceFrame.still(q, self.root_pos)
            self.step_motors(self._filter(self._stand.motor_targets(frame)))
        if not self._keeper.is_alive():
            self._keeper.start()

    def _keep(self) -> None:
        """While the session does not step (a reply being written, a user typing), stand at
        the last targets under the baseline at 50 Hz: held targets alone let the robot drift."""
        while self._running and self.fault is None:
            time.sleep(CONTROL_DT)
            with self._step_lock:
                idle = time.perf_counter() - self._last_step >= 2 * CONTROL_DT
                if self._stepping or not idle or self._targets is None or self.fault is not None:
                    continue
                if not self._observe():
                    continue
                frame = ReferenceFrame.still(self._targets.q.astype(np.float64), self.root_pos)
                try:
                    self._set_targets(self._stand.motor_targets(frame))
                except RobotFault:
                    return
                self.kept_steps += 1

    def _observe(self) -> bool:
        """One estimator step on the newest report (False, and the robot damped, when the report
        is not finite), over the time since the previous step."""
        meas = self.measurement()
        if not check_measurement(meas):
            self.link.trip("the robot reported a non-finite value")
            return False
        now = time.perf_counter()
        dt = CONTROL_DT if self._estimated_at is None else now - self._estimated_at
        self.update(meas, float(np.clip(dt, 0.002, 0.1)))
        self._estimated_at = now
        return True

    def step_motors(self, targets: MotorTargets) -> StepResult:
        """Hand filtered targets to the command process and wait out the control period."""
        self._check_link()
        with self._step_lock:
            self._set_targets(targets)
            self._last_step = time.perf_counter()
        now = time.perf_counter()
        self._tick_due = (now if self._tick_due is None or now - self._tick_due > 0.1
                          else self._tick_due) + CONTROL_DT  # fmt: skip
        wait = self._tick_due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        elif -wait > CONTROL_DT:
            self.late_steps += 1
        with self._step_lock:
            self._observe()
            self._last_step = time.perf_counter()
            self._stepping = False
        self.time_s += CONTROL_DT
        self._check_link()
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
        if self._process is not None and self._process.poll() is None:
            self.link.block["stop"] = 1  # first: the loop damps for 0.1 s, then ends
        if self._keeper.is_alive():
            self._keeper.join(timeout=1.0)
        if self._process is not None:
            try:
                self._process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
        self.link.close()
