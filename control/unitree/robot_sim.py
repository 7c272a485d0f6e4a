"""A MuJoCo G1 that answers on the real robot's DDS topics the way the robot does.

`RobotSim.run` steps the project's G1 model (control.robot: the same actuators, armature,
limits and contacts) in real time at `physics_dt` = 2 ms and after every step publishes a
LowState_ on `rt/lowstate`: 500 Hz, the robot's rate, with a valid CRC, `tick` in ms,
`mode_machine` 5 (the 29-DoF G1), the IMU of the pelvis (quaternion w,x,y,z, gyro in the pelvis
frame, accelerometer as specific force, rpy) and each motor's q, dq, tau_est in G1_JOINTS order.

Commands (`rt/lowcmd`) are applied the way the motor drivers do: for each enabled motor
(mode 1) tau = kp (q* - q) + kd (dq* - dq) + tau_ff, clipped to its effort limit; a disabled
motor gives no torque. MuJoCo applies that law as an affine actuator (force = ctrl - kp q - kd
qdot with ctrl = kp q* + kd dq* + tau_ff), so the implicit integrator treats kd exactly as it
treats the in-process servos. A command with a bad CRC is counted and dropped. The last good
command is held; after `command_timeout_s` without one every motor damps (kp 0, kd
`damping_kd`). Until the first command the robot stands by itself at home (`start="hold"`,
like the robot's own controller before it is released) or damps (`start="damp"`).

g1talk's controller writes the tick of the LowState it answered into LowCmd_.reserve[0]
(the robot ignores the reserve words); the sim uses it to time state published -> command
back (`RobotSimStats.latency_ms`).
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.baseline import BaselineController
from control.errors import UserError
from control.joints import NUM_JOINTS, gains, home_pose
from control.motion.rotations import quat_to_rpy
from control.reference import ReferenceFrame
from control.robot import RobotConfig, RobotIndex, load_model
from control.safety import SafetyConfig
from control.sim import G1Sim, SimConfig
from control.unitree.channel import Channel, DdsConfig
from control.unitree.codec import CodecError, decode_lowcmd, encode, new_lowstate
from control.unitree.messages import LOWCMD_TOPIC, LOWSTATE_TOPIC, MOTOR_ENABLE

MODE_MACHINE_G1_29 = 5


class RobotSimError(UserError):
    """A bad robot-sim option."""



@dataclass(frozen=True)
class RobotSimConfig:
    dds: DdsConfig = field(default_factory=DdsConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    physics_dt: float = 0.002  # one LowState per step: 500 Hz
    command_timeout_s: float = 0.1
    damping_kd: float = SafetyConfig().damping_kd
    start: str = "hold"  # "hold": stand at home until the first command; "damp"
    seconds: float | None = None  # None: until stopped
    record: Path | None = None  # rerun recording of what the robot did (.rrd)
    stats_path: Path | None = None  # the counters as JSON, rewritten once a second


@dataclass
class RobotSimStats:
    states: int = 0
    commands: int = 0
    crc_errors: int = 0
    timeouts: int = 0  # times the command timeout switched to damping
    overruns: int = 0  # steps that started more than one period late
    falls: int = 0
    seconds: float = 0.0
    max_gap_ms: float = 0.0  # the longest time between two published states
    latency_ms: list = field(default_factory=list)

    @property
    def state_hz(self) -> float:
        return self.states / self.seconds if self.seconds > 0 else 0.0

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms)
        return {
            "seconds": round(self.seconds, 2), "states": self.states, "state_hz": round(self.state_hz, 1),
            "commands": self.commands, "crc_errors": self.crc_errors, "timeouts": self.timeouts,
            "overruns": self.overruns, "falls": self.falls, "max_gap_ms": round(self.max_gap_ms, 1),
            "latency_ms_p50": round(float(np.percentile(lat, 50)), 3) if len(lat) else None,
            "latency_ms_p99": round(float(np.percentile(lat, 99)), 3) if len(lat) else None,
        }  # fmt: skip


class RobotSim:
    """The simulated G1 behind `rt/lowstate` / `rt/lowcmd` (module docstring)."""

    def __init__(self, config: RobotSimConfig = RobotSimConfig()):
        self.config = config
        model = load_model(config.robot)
        model.opt.timestep = config.physics_dt
        self.sim = G1Sim(SimConfig(robot=config.robot, physics_dt=config.physics_dt), model=model)
        self.sim.decimation = 1
        self.index: RobotIndex = self.sim.index
        g = gains(config.robot.gain_set)
        self._default_kp, self._default_kd = g.kp, g.kd
        act = self.index.actuator_ids
        model.actuator_gainprm[act, 0] = 1.0  # the affine motor law of the module docstring
        model.actuator_biasprm[act, 0] = 0.0
        self.stats = RobotSimStats()
        self._state = new_lowstate()
        self._state["mode_machine"] = MODE_MACHINE_G1_29
        self._state["motor_state"]["mode"][:NUM_JOINTS] = MOTOR_ENABLE
        self._state["motor_state"]["temperature"][:NUM_JOINTS] = 35
        self._published: deque = deque(maxlen=1000)  # (tick, monotonic ns)
        self._command: np.ndarray | None = None
        self._last_command_t = -np.inf
        self._damping = config.start == "damp"
        self._standing = BaselineController(self.sim)  # the robot's own stand, before release
        self._stand_law: tuple | None = None
        self._steps = 0
        self._t0 = time.perf_counter()
        self._recorder = None
        self.stop_event = threading.Event()

    # ------------------------------------------------------------------ motor law
    def _set_law(self, kp: np.ndarray, kd: np.ndarray, ctrl: np.ndarray) -> None:
        m, act = self.sim.model, self.index.actuator_ids
        m.actuator_biasprm[act, 1] = -kp
        m.actuator_biasprm[act, 2] = -kd
        self.sim.data.ctrl[act] = ctrl

    def _apply(self, now: float) -> None:
        """The motor law for this step: the held command, the start hold, or damping."""
        n = NUM_JOINTS
        if self._command is not None and now - self._last_command_t > self.config.command_timeout_s:
            if not self._damping:
                self.stats.timeouts += 1
            self._damping = True
            self._command = None
        if self._damping:
            zero = np.zeros(n)
            self._set_law(zero, np.full(n, self.config.damping_kd), zero)
        elif self._command is None:  # before the first command: the robot stands by itself
            self._set_law(*self._stand())
        else:
            mc = self._command["motor_cmd"][:n]
            on = mc["mode"] == MOTOR_ENABLE
            kp = np.where(on, mc["kp"], 0.0).astype(np.float64)
            kd = np.where(on, mc["kd"], 0.0).astype(np.float64)
            ctrl = np.where(on, kp * mc["q"] + kd * mc["dq"] + mc["tau"], 0.0)
            self._set_law(kp, kd, ctrl)

    def _stand(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The standing law at home: PD plus inverse dynamics, renewed at 50 Hz."""
        if self._stand_law is None or self._steps % 10 == 0:
            t = self._standing.motor_targets(ReferenceFrame.still(home_pose(), self.sim.root_pos))
            kp, kd = self._default_kp, self._default_kd
            self._stand_law = (kp, kd, kp * t.q + kd * t.dq + t.tau)
        return self._stand_law

    def _receive(self, reader, now: float) -> None:
        for data in reader.take():
            try:
                rec, crc_ok = decode_lowcmd(data)
            except CodecError:  # not a LowCmd of this size and encoding: counted with the CRCs
                crc_ok = False
            if not crc_ok:
                self.stats.crc_errors += 1
                continue
            self.stats.commands += 1
            self._command = rec
            self._last_command_t = now
            self._damping = False
            self._time_reply(int(rec["reserve"][0]))

    def _time_reply(self, tick: int) -> None:
        t_ns = time.monotonic_ns()
        for published_tick, sent_ns in reversed(self._published):
            if published_tick == tick:
                self.stats.latency_ms.append((t_ns - sent_ns) / 1e6)
                return

    # ------------------------------------------------------------------ state
    def _publish(self, writer) -> None:
        s, d = self._state, self.sim.data
        meas = self.sim.measurement()  # the IMU and encoders, as the in-process path reads them
        imu = s["imu_state"]
        imu["quaternion"] = meas.quat
        imu["gyroscope"] = meas.gyro
        imu["accelerometer"] = meas.accel
        imu["rpy"] = quat_to_rpy(meas.quat)
        ms = s["motor_state"]
        ms["q"][:NUM_JOINTS] = meas.joint_pos
        ms["dq"][:NUM_JOINTS] = meas.joint_vel
        ms["tau_est"][:NUM_JOINTS] = d.actuator_force[self.index.actuator_ids]
        tick = round(d.time * 1000.0) & 0xFFFFFFFF
        s["tick"] = tick
        data = encode(s)
        now_ns = time.monotonic_ns()
        if self._published:
            self.stats.max_gap_ms = max(self.stats.max_gap_ms, (now_ns - self._published[-1][1]) / 1e6)
        self._published.append((tick, now_ns))
        writer.write(data)
        self.stats.states += 1

    # ------------------------------------------------------------------ loop
    def _write_stats(self) -> None:
        path = self.config.stats_path
        if path is None:
            return
        tmp = Path(f"{path}.tmp")
        tmp.write_text(json.dumps(self.stats.summary()))
        os.replace(tmp, path)

    def _record(self, recorder) -> None:
        """Every tenth step (50 Hz) into the recording: the robot as the sim has it."""
        if recorder is not None and self._steps % 10 == 0:
            recorder.log_frame(self.sim.time, self.sim.data)

    def finish(self) -> RobotSimStats:
        """Close the recording and write the counters (after run, or when it was interrupted)."""
        self.stats.seconds = time.perf_counter() - self._t0
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None
        self._write_stats()
        return self.stats

    def run(self) -> RobotSimStats:
        """Step in real time until `seconds` pass or `stop_event` is set. (At normal priority:
        given real-time scheduling too, on two cores it starved the controller's 50 Hz step.)"""
        channel = Channel(self.config.dds)
        writer, reader = channel.writer(LOWSTATE_TOPIC), channel.reader(LOWCMD_TOPIC)
        if self.config.record is not None:
            from control.unitree.recording import RobotRecorder

            self._recorder = RobotRecorder(self.config.record, self.sim.model)
        try:
            self._loop(writer, reader)
        finally:
            self.finish()
        return self.stats

    def _loop(self, writer, reader) -> None:
        dt = self.config.physics_dt
        t0 = self._t0 = time.perf_counter()
        due = t0
        fell = False
        next_stats = t0 + 1.0
        while not self.stop_event.is_set():
            now = time.perf_counter()
            if self.config.seconds is not None and now - t0 >= self.config.seconds:
                break
            self._receive(reader, now)
            self._apply(now)
            result = self.sim.step(self.sim.data.ctrl[self.index.actuator_ids].copy())
            if result.unstable:
                raise RuntimeError("the robot simulation became unstable")
            if result.fell and not fell:
                self.stats.falls += 1
            fell = result.fell
            self._steps += 1
            self._publish(writer)
            self._record(self._recorder)
            if now >= next_stats:
                self.stats.seconds = now - t0
                self._write_stats()
                next_stats = now + 1.0
            due += dt
            # Wait for the next step on the command reader: a command is timed when it
            # arrives and applied at the next step, as the drivers do.
            while (wait := due - time.perf_counter()) > 0:
                if reader.wait(wait):
                    self._receive(reader, time.perf_counter())
            if wait < -dt:
                self.stats.overruns += 1
                if wait < -0.1:  # a long stall: carry on from now, do not rush to catch up
                    due = time.perf_counter()
