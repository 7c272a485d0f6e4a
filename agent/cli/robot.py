"""Commands of the real-robot concern: the DDS robot sim, the policy export, bench dds."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import typer
from rich.console import Console

from agent.cli.output import print_metrics

console = Console(stderr=True)


def robot_sim(
    interface: str = typer.Option("lo", "--interface", help="Network interface to serve on."),
    domain: int = typer.Option(1, "--domain", help="DDS domain (Unitree's simulator uses 1)."),
    seconds: float | None = typer.Option(None, "--seconds", help="Stop after this long."),
    start: str = typer.Option("hold", "--start", help="Before the first command: 'hold' (the "
                              "robot stands by itself) or 'damp'."),
    record: Path | None = typer.Option(None, "--record", help="Also record the robot (.rrd)."),
    stats: Path | None = typer.Option(None, "--stats", help="Write the running counters here "
                                      "(JSON, once a second)."),
) -> None:
    """A simulated G1 on Unitree's DDS topics: LowState at 500 Hz, LowCmd applied as the
    motor drivers do (Ctrl-C stops it and prints its counters)."""
    from control.unitree.channel import DdsConfig
    from control.unitree.robot_sim import RobotSim, RobotSimConfig, RobotSimError

    if start not in ("hold", "damp"):
        raise RobotSimError(f"--start {start!r}: use hold or damp")
    if record is not None and record.suffix != ".rrd":
        raise RobotSimError(f"--record {record}: the file name must end in .rrd")
    config = RobotSimConfig(dds=DdsConfig(interface, domain), seconds=seconds, start=start,
                            record=record, stats_path=stats)  # fmt: skip
    sim = RobotSim(config)
    console.print(f"robot sim: a G1 on {interface} domain {domain}, rt/lowstate at 500 Hz; "
                  "Ctrl-C stops it")  # fmt: skip
    signal.signal(signal.SIGTERM, lambda *_: sim.stop_event.set())
    try:
        result = sim.run()
    except KeyboardInterrupt:
        result = sim.finish()
        print(json.dumps(result.summary()))
        raise typer.Exit(130) from None
    print(json.dumps(result.summary()))


def export_policy(
    out: Path = typer.Option(Path("tracker.onnx"), "-o", "--out", help="The ONNX file."),
    checkpoint: Path | None = typer.Option(None, help="Tracker checkpoint (default: shipped)."),
) -> None:
    """The MotionTracker as ONNX, checked against torch on the observations of a rollout."""
    from control.tracker.bench import benchmark_clips
    from control.tracker.export import export_policy as export
    from control.tracker.export import rollout_observations
    from control.tracker.policy import DEFAULT_CHECKPOINT, load_checkpoint

    if out.suffix != ".onnx":
        raise typer.BadParameter(f"{out}: the file name must end in .onnx")
    model, _ = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT)
    clip = benchmark_clips("validation")[0]
    result = export(model, out, rollout_observations(model, clip.motion))
    console.print(f"{out}: max |onnx - torch| {result['max_abs_diff']:.2e} on "
                  f"{result['observations']} observations of {clip.name}")  # fmt: skip
    print(json.dumps(result))


def bench_dds(
    json_out: bool = typer.Option(False, "--json", help="Print only the JSON line."),
    interface: str = typer.Option("lo", "--interface", help="Loopback interface to run on."),
    domain: int = typer.Option(7, "--domain", help="DDS domain (away from a running sim's 1)."),
) -> None:
    """The robot sim and the controller as two processes on loopback: the bundled dialogue
    through DDS, rates, latency, CRC errors, falls, the difference to the in-process sim and
    the watchdog."""
    from agent.app.dds_bench import run_dds_bench

    metrics = run_dds_bench(interface, domain, report=console.print)
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    robot_app = typer.Typer(help="A G1 on Unitree's DDS topics: the simulated one.",
                            no_args_is_help=True)  # fmt: skip
    robot_app.command("sim")(robot_sim)
    app.add_typer(robot_app, name="robot")
    export_app = typer.Typer(help="Deployment artefacts.", no_args_is_help=True)
    export_app.command("policy")(export_policy)
    app.add_typer(export_app, name="export")
    bench.command("dds")(bench_dds)
