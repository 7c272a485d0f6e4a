"""Commands of the simulation concern: replay and the sim benchmark."""

from __future__ import annotations

import time
from pathlib import Path

import typer
from rich.console import Console

from agent.cli.output import print_metrics
from control.joints import G1_JOINTS, GainSet
from control.robot import RobotConfig
from control.controllers import CONTROLLERS, ControllerError, make_controller
from control.rollout import rollout
from control.sim import G1Sim, SimConfig
from control.motion.keyframes import BUNDLED_MOTION
from control.motion import G1Motion

console = Console(stderr=True)


def _robot_config(robot_xml: Path | None, gains: str) -> RobotConfig:
    try:
        gain_set = GainSet(gains)
    except ValueError:
        raise ControllerError(
            f"--gains must be one of {', '.join(g.value for g in GainSet)}, got {gains!r}"
        ) from None
    return RobotConfig(robot_xml=robot_xml, gain_set=gain_set)


def replay(
    motion: Path = typer.Argument(BUNDLED_MOTION, help="G1Motion .npz (default: bundled wave)."),
    out: Path = typer.Option(Path("replay.rrd"), "-o", "--out", help="Recording to write."),
    controller: str = typer.Option("baseline", help=f"One of {', '.join(CONTROLLERS)}."),
    gains: str = typer.Option("any2track", help="PD gain set: any2track or beyondmimic."),
    robot_xml: Path | None = typer.Option(None, "--robot-xml", help="Other G1 MuJoCo XML."),
) -> None:
    """Run a motion through the headless sim and record reference vs simulated robot."""
    from agent.media import ReplayOptions, replay_to_recording

    m = G1Motion.load(motion)
    problems = m.validate()
    if problems:
        console.print(f"[yellow]warning:[/] {motion}: {problems[0]}")
    opts = ReplayOptions(controller=controller, robot=_robot_config(robot_xml, gains))
    with console.status(f"simulating {m.duration:.1f} s with the {controller} controller"):
        result = replay_to_recording(m, out, opts)
    rmse = result.joint_rmse
    state = "[red]fell[/] at %.2f s" % result.fall_time if result.fell else "[green]stayed up[/]"
    console.print(f"{motion.name}: {m.duration:.1f} s, robot {state}; joint RMSE mean "
                  f"{rmse.mean():.4f} rad (worst {G1_JOINTS[int(rmse.argmax())]} "
                  f"{rmse.max():.4f}) -> {out}")  # fmt: skip


def bench_sim(
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    hold_seconds: float = typer.Option(10.0, help="Seconds to hold the home pose."),
    controller: str = typer.Option("baseline", help=f"One of {', '.join(CONTROLLERS)}."),
    gains: str = typer.Option("any2track", help="PD gain set: any2track or beyondmimic."),
) -> None:
    """Hold the home pose, then follow the bundled motion; report falls and speed (one core)."""
    import torch

    torch.set_num_threads(1)
    cfg = _robot_config(None, gains)
    sim = G1Sim(SimConfig(robot=cfg))
    ctl = make_controller(controller, sim)
    stand = G1Motion.standing(hold_seconds)
    wave = G1Motion.load(BUNDLED_MOTION)
    steps = 0
    t0 = time.perf_counter()
    hold = rollout(stand, sim, ctl)
    steps += len(hold.times)
    follow = None
    if not hold.fell:
        follow = rollout(wave, sim, ctl, start_from_reference=False)
        steps += len(follow.times)
    wall = time.perf_counter() - t0
    simulated = steps * sim.control_dt
    fell = hold.fell or (follow is not None and follow.fell)
    metrics = {
        "seconds": round(hold_seconds, 3),
        "fell": bool(fell),
        "rtf": round(simulated / wall, 2),
        "control_step_ms": round(1e3 * wall / max(steps, 1), 4),
        "controller": controller,
        "gains": cfg.gain_set.value,
        "simulated_s": round(simulated, 2),
        "hold_pelvis_min_m": round(float(hold.sim_root_pos[:, 2].min()), 4),
        "follow_joint_rmse_mean": round(float(follow.joint_rmse.mean()), 5) if follow else None,
        "follow_arm_rmse_mean": round(float(follow.joint_rmse[15:].mean()), 5) if follow else None,
    }
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(replay)
    bench.command("sim")(bench_sim)
