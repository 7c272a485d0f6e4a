"""The controller side on DDS: g1talk's controllers driving a G1 through LowState / LowCmd.

`DdsRobot` stands where control.sim.G1Sim stands in a session: the Stepper calls
`step_motors(targets)` at 50 Hz and the controllers read it as an
control.estimation.EstimatedRobot (measured joints and IMU, estimated base), since on the
robot nothing else exists. Underneath, a command thread answers every LowState (500 Hz on the
robot) with a LowCmd_ at once: the latest 50 Hz targets held, q* dq* tau_ff with the gain
set's kp kd, `mode_machine` copied from the state, the state's tick in reserve[0], the SDK's
CRC. No command is sent before `reset` (the start ramp), so the robot's own controller keeps
it standing until then.

Safety (control.safety): `reset(pose)` ramps from the measured pose to `pose` over `ramp_s`
under the baseline controller; the watchdog damps every motor (kp 0, kd `damping_kd`) and
fails the next step with `RobotFault` when the state is older than `state_timeout_s`, after
`crc_storm` bad states in a row, on a non-finite value or a fall (torso tilt from the IMU >
45 deg); `close()` damps before it returns, on every exit. Between the session's steps (a
reply being written, a user typing) a keeper thread stands the robot at its last targets under
the baseline controller, so a stalled pipeline never leaves it on bare PD.
"""

from __future__ import annotations

import sys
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
from control.sim import FALL_TILT_DEG, SimConfig, StepResult
from control.unitree.channel import Channel, DdsConfig
from control.unitree.codec import decode_lowstate, encode, new_lowcmd
from control.unitree.messages import LOWCMD_TOPIC, LOWSTATE_TOPIC, MODE_PR, MOTOR_ENABLE


class RobotConnectionError(UserError):
    """No LowState arrived: no robot (or robot sim) on that interface and domain."""


class RobotFault(UserError):
    """The watchdog damped the robot; the message says why (exit code 1)."""

    exit_code = 1


@dataclass
class BridgeStats:
    states: int = 0
    commands: int = 0
    crc_errors: int = 0
    started: float = field(default_factory=time.perf_counter)
    damped_at_ns: int | None = None  # time.monotonic_ns() when the watchdog damped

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
        self._channel = Channel(dds)
        self._reader = self._channel.reader(LOWSTATE_TOPIC)
        self._writer = self._channel.writer(LOWCMD_TOPIC)
        self._lock = threading.Lock()
        self._state: np.ndarray | None = None
        self._state_t = 0.0
        self._bad_run = 0
        self._targets: MotorTargets | None = None
        self._cmd = new_lowcmd()
        self._cmd["mode_pr"] = MODE_PR
        self.fault: str | None = None
        self.stats = BridgeStats()
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="g1talk-lowcmd", daemon=True)
        self._filter = TargetFilter(safety, dt=CONTROL_DT)
        self._tick_due: float | None = None
        self.time_s = 0.0
        self._stand = BaselineController(self)  # the start ramp's and the keeper's controller
        self._step_lock = threading.Lock()
        self._last_step = 0.0
        self._keeper = threading.Thread(target=self._keep, name="g1talk-keeper", daemon=True)
        self._pending: np.ndarray | None = None  # the pose the first step ramps to

    @property
    def control_dt(self) -> float:
        return CONTROL_DT

    # ------------------------------------------------------------------ connection
    def connect(self, timeout_s: float = 3.0) -> None:
        """Start the command thread and wait for the first LowState."""
        # The command thread must get the GIL within a fraction of its 2 ms period while the
        # main thread computes: Python's default switch interval is 5 ms.
        sys.setswitchinterval(0.0005)
        self._thread.start()
        t0 = time.perf_counter()
        while self._state is None:
            if time.perf_counter() - t0 > timeout_s:
                self.close()
                raise RobotConnectionError(
                    f"no LowState on {self.dds.interface} domain {self.dds.domain} within "
                    f"{timeout_s:.0f} s: is the robot (or `g1talk robot sim`) running there?")
            time.sleep(0.01)

    def measurement(self) -> RobotMeasurement:
        with self._lock:
            s = self._state
        imu, ms = s["imu_state"], s["motor_state"][:NUM_JOINTS]
        return RobotMeasurement(
            imu["quaternion"].astype(np.float64), imu["gyroscope"].astype(np.float64),
            imu["accelerometer"].astype(np.float64), ms["q"].astype(np.float64),
            ms["dq"].astype(np.float64),
        )  # fmt: skip

    # ------------------------------------------------------------------ command thread
    def _loop(self) -> None:
        while self._running:
            self._reader.wait(0.005)
            # Take even after a timeout: the wait may have returned late, waiting for the GIL.
            fresh = self._take_state()
            now = time.perf_counter()
            if fresh is not None:
                with self._lock:
                    self._state, self._state_t = fresh, now
                self.stats.states += 1
            self._watch(now)
            if fresh is not None or self.fault is not None:
                self._send(fresh)

    def _take_state(self) -> np.ndarray | None:
        """The newest waiting LowState whose CRC holds; bad ones are counted."""
        fresh = None
        for data in self._reader.take():
            try:
                rec, ok = decode_lowstate(data)
            except ValueError:
                ok = False
            if not ok:
                self.stats.crc_errors += 1
                self._bad_run += 1
                continue
            self._bad_run = 0
            fresh = rec
        return fresh

    def _watch(self, now: float) -> None:
        if self.fault is not None or self._state is None:
            return
        if now - self._state_t > self.safety.state_timeout_s:
            self._trip(f"no LowState for {1e3 * (now - self._state_t):.0f} ms")
        elif self._bad_run >= self.safety.crc_storm:
            self._trip(f"{self._bad_run} LowStates in a row failed their CRC")
        elif not np.all(np.isfinite(self._state["motor_state"]["q"][:NUM_JOINTS])):
            self._trip("the robot reported a non-finite joint position")
        elif self._targets is not None:
            q = self._state["imu_state"]["quaternion"].astype(np.float64)
            up = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]) / max(float(q @ q), 1e-12)  # R[2, 2]
            tilt = np.degrees(np.arccos(np.clip(up, -1.0, 1.0)))
            if tilt > FALL_TILT_DEG:
                self._trip(f"the robot fell (pelvis tilted {tilt:.0f} deg)")

    def _trip(self, why: str) -> None:
        if self.fault is None:
            self.fault = why
            self.stats.damped_at_ns = time.monotonic_ns()

    def _send(self, state: np.ndarray | None) -> None:
        mc = self._cmd["motor_cmd"]
        if self.fault is not None:
            mc["mode"][:NUM_JOINTS] = MOTOR_ENABLE
            mc["q"][:NUM_JOINTS] = 0.0
            mc["dq"][:NUM_JOINTS] = 0.0
            mc["tau"][:NUM_JOINTS] = 0.0
            mc["kp"][:NUM_JOINTS] = 0.0
            mc["kd"][:NUM_JOINTS] = self.safety.damping_kd
        else:
            t = self._targets
            if t is None:
                return  # not started: the robot's own controller still holds it
            mc["mode"][:NUM_JOINTS] = MOTOR_ENABLE
            mc["q"][:NUM_JOINTS] = t.q
            mc["dq"][:NUM_JOINTS] = t.dq
            mc["tau"][:NUM_JOINTS] = t.tau
            mc["kp"][:NUM_JOINTS] = self.kp
            mc["kd"][:NUM_JOINTS] = self.kd
        if state is not None:
            self._cmd["mode_machine"] = state["mode_machine"]
            self._cmd["reserve"][0] = state["tick"]
        self._writer.write(encode(self._cmd))
        self.stats.commands += 1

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
                self._targets = MotorTargets(q.astype(np.float32), z.astype(np.float32),
                                             t.tau.astype(np.float32))  # fmt: skip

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
            self._targets = MotorTargets(targets.q.astype(np.float32),
                                         targets.dq.astype(np.float32),
                                         targets.tau.astype(np.float32))  # fmt: skip
        now = time.perf_counter()
        self._tick_due = (now if self._tick_due is None or now - self._tick_due > 0.1
                          else self._tick_due) + CONTROL_DT  # fmt: skip
        wait = self._tick_due - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        with self._step_lock:
            meas = self.measurement()
            if not check_measurement(meas):
                self._trip("the robot reported a non-finite value")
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
        """Damp every motor, then stop the command thread (safe to call twice)."""
        if not self._running:
            return
        if self._state is not None:
            if self.fault is None:
                self._trip("closed")
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < 0.1 and self._thread.is_alive():
                time.sleep(0.01)  # the thread sends damping on every state meanwhile
        self._running = False
        for thread in (self._thread, self._keeper):
            if thread.is_alive():
                thread.join(timeout=1.0)
