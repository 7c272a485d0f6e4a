"""Commands of the simulation concern: replay and the sim benchmark."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from agent.cli.output import print_metrics
from control.controllers import CONTROLLERS, ControllerError
from control.joints import G1_JOINTS, GainSet
from control.motion import G1Motion
from control.motion.keyframes import BUNDLED_MOTION
from control.robot import RobotConfig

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
    from control.sim_bench import run_sim_bench

    cfg = _robot_config(None, gains)
    metrics = run_sim_bench(hold_seconds, controller, cfg)
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(replay)
    bench.command("sim")(bench_sim)
