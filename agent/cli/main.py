"""The `g1talk` command line: one typer app, commands grouped by concern.

Each concern keeps its commands in `agent/cli/<concern>.py` with a
`register(app, bench, train)` function (the groups are passed in, not imported: under
`python -m agent.cli.main` an import would see a second copy of this module); this module only
assembles them and turns user errors into one line and exit code 2.
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import version

import typer

from control.errors import UserError

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

app = typer.Typer(
    name="g1talk",
    help="Make a Unitree G1 (simulated, or over DDS) talk with meaningful co-speech gestures. "
    "Exit codes: 0 ok, 1 failure, 2 bad input or usage, 130 interrupted (Ctrl-C).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
bench_app = typer.Typer(
    help="Benchmarks: each prints one JSON object of metrics as its last stdout line; the "
    "human listing and progress go to stderr (--json leaves the listing out).",
    no_args_is_help=True,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"g1talk {version('g1talk')}")
        raise typer.Exit()


@app.callback()
def _root(show_version: bool = typer.Option(False, "--version", callback=_version,
                                            is_eager=True, help="Print the version and exit.")
          ) -> None:  # fmt: skip
    """Make a Unitree G1 (simulated, or over DDS) talk with meaningful co-speech gestures."""
app.add_typer(bench_app, name="bench")
train_app = typer.Typer(help="Train the project's models (resumable, logged, plotted).",
                        no_args_is_help=True)  # fmt: skip
app.add_typer(train_app, name="train")

def _register_commands() -> None:
    """Add every concern's commands, in the order they appear in --help."""
    try:
        from agent.cli import (
            data,
            doctor,
            gesture,
            gpt,
            library,
            render,
            retarget,
            retrieval,
            robot,
            rvq,
            sim,
            speech,
            talk,
            tracker,
        )
    except RuntimeError as exc:
        # mujoco rejects a bad MUJOCO_GL the moment it is imported, before any command runs.
        if "MUJOCO_GL" not in str(exc):
            raise
        value = os.environ.get("MUJOCO_GL", "")
        sys.stderr.write(f"error: MUJOCO_GL={value!r} is not a rendering backend; use egl, "
                         "osmesa or glfw, or unset it\n")  # fmt: skip
        sys.exit(2)
    for concern in (sim, speech, tracker, rvq, gpt, library, retrieval, gesture, retarget, render,
                    data, doctor, talk, robot):
        concern.register(app, bench_app, train_app)


_register_commands()


def limit_malloc_arenas(arenas: int = 2) -> None:
    """Cap glibc's malloc arenas before any thread starts (no-op elsewhere).

    A session runs the LLM, piper, the gesture synthesis and the physics on their own threads;
    glibc gives each thread its own arena and the freed pieces are rarely returned, so memory
    crept up by ~1 MB a turn. `g1talk bench soak --turns 100`: rss growth 194 MB with the
    default arenas, 160 MB with two, same speed.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-8, arenas)  # M_ARENA_MAX
    except (OSError, AttributeError):  # not glibc (musl): nothing to tune
        pass


def main() -> None:
    # Nothing is ever fetched at run time: keep the model hubs offline.
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
    limit_malloc_arenas()
    # Outside standalone mode typer returns a command's exit code (typer.Exit included)
    # instead of raising it, and turns Ctrl-C into exit code 130 on the way.
    try:
        code = app(standalone_mode=False)
    except UserError as exc:
        typer.echo(f"error: {exc}", err=True)
        # A fault on the robot (damped by the watchdog) is a failure, not a usage error.
        sys.exit(getattr(exc, "exit_code", EXIT_USAGE))
    except KeyboardInterrupt:  # before typer's own handling took over
        code = EXIT_INTERRUPTED
    except typer.Abort:  # click's answer to Ctrl-C at a prompt
        code = EXIT_INTERRUPTED
    except Exception as exc:
        if _is_usage_error(exc):  # a bad flag or missing argument: one line, exit 2
            typer.echo(f"error: {exc.format_message()}", err=True)
            sys.exit(EXIT_USAGE)
        raise  # a bug: the traceback, exit code 1
    if code == EXIT_INTERRUPTED:
        typer.echo("interrupted", err=True)
        leave_now(EXIT_INTERRUPTED)
    if isinstance(code, int) and code:
        sys.exit(code)


def leave_now(code: int) -> None:
    """Exit at once: recordings are finalized and the robot left by now, and the interpreter's
    teardown (garbage collection of the loaded models) would take seconds after a Ctrl-C."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _is_usage_error(exc: Exception) -> bool:
    """Click's usage exceptions, from whichever click copy typer uses (0.29 bundles one)."""
    return any(cls.__name__ == "ClickException" for cls in type(exc).__mro__) and hasattr(
        exc, "format_message"
    )


if __name__ == "__main__":
    main()
