"""The G1 over DDS on loopback: robot sim and controller as separate processes, the watchdog
both ways, and a command with a bad CRC. Each test uses its own DDS domain."""

import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from control.joints import home_pose
from control.unitree.channel import Channel, DdsConfig
from control.unitree.codec import encode, new_lowcmd
from control.unitree.messages import LOWCMD_TOPIC
from control.unitree.robot_sim import RobotSim, RobotSimConfig

pytestmark = pytest.mark.slow


def _start_sim_process(domain: int, seconds: float) -> subprocess.Popen:
    code = ("from control.unitree.robot_sim import RobotSim, RobotSimConfig;"
            "from control.unitree.channel import DdsConfig;"
            f"RobotSim(RobotSimConfig(dds=DdsConfig('lo', {domain}), seconds={seconds})).run()")
    return subprocess.Popen([sys.executable, "-c", code])


def _sim_in_thread(domain: int, **kwargs) -> tuple[RobotSim, threading.Thread]:
    sim = RobotSim(RobotSimConfig(dds=DdsConfig("lo", domain), **kwargs))
    thread = threading.Thread(target=sim.run, daemon=True)
    thread.start()
    return sim, thread


def test_controller_process_drives_the_robot_sim_and_damps_when_it_dies():
    from control.baseline import BaselineController
    from control.command import MotorTargets
    from control.reference import ReferenceFrame
    from control.unitree.bridge import DdsRobot, RobotFault

    proc = _start_sim_process(41, 30.0)
    robot = DdsRobot(DdsConfig("lo", 41))
    try:
        robot.connect(timeout_s=15.0)
        robot.reset(home_pose())
        stand = BaselineController(robot)
        z = np.zeros(29)
        frame = ReferenceFrame(home_pose(), z, z, robot.root_pos, np.array([1.0, 0, 0, 0]))
        for _ in range(25):  # the 2 s ramp, then half a second standing under the baseline
            robot.step_motors(stand.motor_targets(frame))
        assert robot.fault is None
        assert robot.stats.commands > 200 and robot.stats.crc_errors == 0
        assert abs(robot.root_pos[2] - 0.78) < 0.05  # standing, by the estimator
        assert np.abs(robot.joint_pos - home_pose()).max() < 0.1
        proc.kill()
        t_kill = time.monotonic_ns()
        proc.wait()
        with pytest.raises(RobotFault, match="no LowState"):
            for _ in range(20):
                robot.step_motors(MotorTargets(home_pose(), z, z))
        assert (robot.stats.damped_at_ns - t_kill) / 1e6 < 250  # 50 ms by design; a busy CI
    finally:
        robot.close()
        if proc.poll() is None:
            proc.kill()


def test_robot_sim_holds_then_damps_after_the_command_timeout():
    sim, thread = _sim_in_thread(42, seconds=3.0, command_timeout_s=0.1)
    try:
        writer = Channel(DdsConfig("lo", 42)).writer(LOWCMD_TOPIC)
        cmd = new_lowcmd()
        mc = cmd["motor_cmd"]
        mc["mode"][:29], mc["q"][:29], mc["kp"][:29], mc["kd"][:29] = 1, home_pose(), 60.0, 2.0
        t0 = time.perf_counter()
        while sim.stats.commands < 50 and time.perf_counter() - t0 < 5.0:
            writer.write(encode(cmd))
            time.sleep(0.002)
        assert sim.stats.commands >= 50 and sim.stats.timeouts == 0
        t0 = time.perf_counter()  # no command for longer than the timeout
        while sim.stats.timeouts == 0 and time.perf_counter() - t0 < 2.0:
            time.sleep(0.02)
        assert sim.stats.timeouts == 1
        kp = -sim.sim.model.actuator_biasprm[sim.index.actuator_ids, 1]
        assert np.all(kp == 0.0)  # damping: no stiffness left
    finally:
        sim.stop_event.set()
        thread.join(timeout=5.0)


def test_robot_sim_rejects_a_command_with_a_bad_crc():
    sim, thread = _sim_in_thread(43, seconds=3.0)
    try:
        writer = Channel(DdsConfig("lo", 43)).writer(LOWCMD_TOPIC)
        cmd = new_lowcmd()
        cmd["motor_cmd"]["mode"][:29] = 1
        data = bytearray(encode(cmd))
        data[-1] ^= 0x5A  # the CRC word
        t0 = time.perf_counter()
        while sim.stats.crc_errors < 5 and time.perf_counter() - t0 < 5.0:
            writer.write(bytes(data))
            time.sleep(0.01)
        assert sim.stats.crc_errors >= 5
        assert sim.stats.commands == 0 and sim._command is None  # still standing by itself
    finally:
        sim.stop_event.set()
        thread.join(timeout=5.0)


_CONTROLLER = """
import sys, time
import numpy as np
from control.baseline import BaselineController
from control.joints import home_pose
from control.reference import ReferenceFrame
from control.unitree.bridge import DdsRobot
from control.unitree.channel import DdsConfig
from control.safety import SafetyConfig

robot = DdsRobot(DdsConfig("lo", 46), safety=SafetyConfig(ramp_s=0.5))
robot.connect(timeout_s=15.0)
robot.reset(home_pose())
stand = BaselineController(robot)
z = np.zeros(29)
frame = ReferenceFrame(home_pose(), z, z, robot.root_pos, np.array([1.0, 0, 0, 0]))
robot.ready()
for _ in range(10):
    robot.step_motors(stand.motor_targets(frame))
print("standing", flush=True)
time.sleep(60)
"""


def test_a_killed_controller_leaves_the_robot_damped():
    sim, thread = _sim_in_thread(46, seconds=30.0)
    proc = subprocess.Popen([sys.executable, "-c", _CONTROLLER], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "standing"
        assert sim._command is not None and sim._command["motor_cmd"]["kp"][:29].min() > 0
        proc.kill()  # SIGKILL: nothing of the controller runs any more, its command process does
        proc.wait()
        time.sleep(0.5)
        mc = sim._command["motor_cmd"]
        assert np.all(mc["kp"][:29] == 0.0) and np.all(mc["kd"][:29] > 0.0)  # damping
        t0 = time.perf_counter()  # the command process damps for 1 s, then ends: the robot
        while sim.stats.timeouts == 0 and time.perf_counter() - t0 < 5.0:  # times out
            time.sleep(0.05)
        assert sim.stats.timeouts == 1
    finally:
        if proc.poll() is None:
            proc.kill()
        sim.stop_event.set()
        thread.join(timeout=5.0)
