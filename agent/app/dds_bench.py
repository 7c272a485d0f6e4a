"""`g1talk bench dds`: the whole loop through DDS, the robot sim and the controller apart.

1. `g1talk robot sim` starts as its own process on the loopback interface (its counters in a
   stats file once a second).
2. This process runs the bundled dialogue (agent/data/demo.yaml) in a Session whose robot is
   the sim over DDS (control.unitree.bridge), recording each frame's reference and the joint
   positions the robot reported.
3. The same reference is replayed in the in-process sim with the same controller (estimated
   state) and the robot sim's physics step (2 ms): `rmse_vs_inprocess` is the joint RMSE
   between the two executions, what going through DDS in real time changes.
   `rmse_vs_inprocess_5ms` replays it at the in-process default step (5 ms): that adds the
   difference of the physics step itself.
4. The robot sim is killed (SIGKILL) while the controller holds the robot at rest:
   `watchdog_ms` is the time until the controller's watchdog damped (both clocks are the
   system's monotonic clock).

`state_hz` and `latency_ms_p50/_p99` (state published -> the command answering it received)
are the robot sim's; `cmd_hz` and `crc_errors` count what each side received and rejected.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path

import numpy as np

from agent.app.dialogue import load_dialogue
from agent.app.session import Session, SessionConfig
from control.robot import PHYSICS_DT
from control.unitree.bridge import RobotFault
from control.unitree.robot_sim import RobotSimConfig

STARTUP_S = 20.0


def _start_sim(interface: str, domain: int, stats: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-c", "from agent.cli.main import main; main()", "robot", "sim",
           "--interface", interface, "--domain", str(domain), "--stats", str(stats)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.perf_counter()
    while not stats.is_file():
        if proc.poll() is not None:
            raise RuntimeError(f"the robot sim exited: {proc.stderr.read().decode()[-500:]}")
        if time.perf_counter() - t0 > STARTUP_S:
            proc.kill()
            raise RuntimeError("the robot sim did not start")
        time.sleep(0.1)
    return proc


def _read_stats(path: Path) -> dict:
    return json.loads(path.read_text())


def _inprocess_rmse(trace: list, config: SessionConfig, physics_dt: float) -> float | None:
    """Replay the DDS run's reference in the in-process sim at `physics_dt`; joint RMSE
    between the runs."""
    from control.controllers import make_controller
    from control.motion import G1Motion
    from control.rollout import rollout
    from control.sim import G1Sim, SimConfig

    if len(trace) < 3:
        return None
    ref = np.stack([r for r, _ in trace])
    dds_q = np.stack([q for _, q in trace])
    motion = G1Motion(root_pos=ref[:, :3], root_quat=ref[:, 3:7], joint_pos=ref[:, 7:], fps=50.0)
    sim = G1Sim(SimConfig(physics_dt=physics_dt))
    result = rollout(motion, sim, make_controller(config.controller, sim), stop_on_fall=False)
    n = min(len(result.sim_joint_pos), len(dds_q) - 1)
    diff = result.sim_joint_pos[:n] - dds_q[1 : n + 1]  # rollout's step k is the trace's k + 1
    return float(np.sqrt(np.mean(diff**2)))


def _watchdog_ms(session: Session, sim: subprocess.Popen) -> float | None:
    """Kill the robot sim with the robot at rest; ms until the controller damped it."""
    robot = session.sim
    session.append_rest(2.0)
    session.step_to(session.k + 10)  # the robot holds its rest pose, commands flowing
    t_kill = time.monotonic_ns()
    sim.send_signal(signal.SIGKILL)
    sim.wait()
    try:
        session.step_to(session.k + 50)
    except RobotFault:
        pass
    if robot.stats.damped_at_ns is None:
        return None
    return (robot.stats.damped_at_ns - t_kill) / 1e6


def run_dds_bench(interface: str = "lo", domain: int = 7,
                  report: Callable[[str], None] = print) -> dict:  # fmt: skip
    dialogue = load_dialogue(Path(str(resources.files("agent.data").joinpath("demo.yaml"))))
    # Real time, as on the robot: the robot idles at rest under the tracker while speech and
    # motion are being made, instead of waiting for them (muted: the bench plays no audio).
    config = SessionConfig(link=f"dds:{interface}", dds_domain=domain, realtime=True, mute=True)
    with tempfile.TemporaryDirectory(prefix="g1talk-bench-dds-") as tmp:
        stats_path = Path(tmp) / "sim.json"
        report(f"starting the robot sim on {interface} domain {domain}")
        sim = _start_sim(interface, domain, stats_path)
        try:
            session = Session(config, Path(tmp) / "dds.rrd", report=report)
            session.trace = []
            with session:
                session.warm(llm=True)
                report("playing the bundled dialogue through DDS")
                robot = session.sim
                t0, sim0 = time.perf_counter(), _read_stats(stats_path)
                c0, s0 = robot.stats.commands, robot.stats.states
                try:
                    session.run_dialogue(dialogue)
                except RobotFault as exc:  # reported, not raised: the bench says what happened
                    report(f"the dialogue ended early: {exc}")
                wall = time.perf_counter() - t0
                time.sleep(1.1)  # the sim rewrites its counters once a second
                sim_stats = _read_stats(stats_path)
                rates = {
                    "state_hz": (sim_stats["states"] - sim0["states"])
                    / max(sim_stats["seconds"] - sim0["seconds"], 1e-9),
                    "cmd_hz": (robot.stats.commands - c0) / (wall + 1.1),
                    "controller_state_hz": (robot.stats.states - s0) / (wall + 1.1),
                }
                crc = sim_stats["crc_errors"] + robot.stats.crc_errors
                faults = session.sim.fault
                late = robot.late_steps
                kept = robot.kept_steps
                realtime = int(robot.link.block["realtime"])
                watchdog = _watchdog_ms(session, sim) if faults is None else None
        finally:
            if sim.poll() is None:
                sim.kill()
    report("replaying the same reference in the in-process sim")
    rmse = _inprocess_rmse(session.trace, config, RobotSimConfig().physics_dt)
    rmse_5ms = _inprocess_rmse(session.trace, config, PHYSICS_DT)
    return {
        **{k: round(v, 1) for k, v in rates.items()},
        "latency_ms_p50": sim_stats["latency_ms_p50"],
        "latency_ms_p99": sim_stats["latency_ms_p99"],
        "crc_errors": crc,
        "falls": sim_stats["falls"] + (1 if faults else 0),
        "rmse_vs_inprocess": round(rmse, 5) if rmse is not None else None,
        "rmse_vs_inprocess_5ms": round(rmse_5ms, 5) if rmse_5ms is not None else None,
        "watchdog_ms": round(watchdog, 1) if watchdog is not None else None,
        "turns": len(session.turns),
        "frames": len(session.trace),
        "dialogue_wall_s": round(wall, 1),
        "overruns": sim_stats["overruns"],
        "sim_max_gap_ms": sim_stats["max_gap_ms"],
        "command_loop_realtime": bool(realtime),
        "late_control_steps": late,  # 50 Hz steps that began over a period late
        "kept_steps": kept,  # periods the keeper stood the robot (the session not stepping)
        "fault": faults,
    }
