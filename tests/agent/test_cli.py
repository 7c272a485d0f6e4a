"""The CLI contract (docs/design/cli.md): help, version, exit codes, JSON last, Ctrl-C mid-turn."""

from __future__ import annotations

import ast
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from agent.cli import main as cli

ROOT = Path(__file__).resolve().parents[2]
LONG_LINE = ("Hello there! Let me give you a friendly wave. " * 2
             + "I can talk for a long time, and I will keep talking while you listen. " * 6)


def _commands(group, path=()):
    for name, sub in group.commands.items():
        if hasattr(sub, "commands"):
            yield from _commands(sub, (*path, name))
        else:
            yield (*path, name), sub


def _g1talk(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.cli", *args], capture_output=True,
                          text=True, timeout=300, cwd=kwargs.pop("cwd", None), **kwargs)


@pytest.mark.slow
def test_train_commands_are_registered_when_run_as_a_module():
    # `python -m agent.cli` runs the CLI as __main__; groups imported from agent.cli.main by the
    # command modules would be a second copy that the running app never shows.
    out = _g1talk("train", "--help")
    assert out.returncode == 0, out.stderr
    for name in ("tracker", "rvq", "gpt"):
        assert name in out.stdout


def test_every_option_of_every_command_has_help():
    missing = [f"{' '.join(path)} {'/'.join(p.opts)}"
               for path, command in _commands(typer.main.get_command(cli.app))
               for p in command.params
               if type(p).__name__.endswith("Option") and p.name != "help" and not p.help]
    assert missing == []


def test_g1talk_variables_are_option_envvars():
    """Every G1TALK_* variable a command reads is declared on its option (so --help shows it)."""
    envvars = {e for _, command in _commands(typer.main.get_command(cli.app))
               for p in command.params for e in ([p.envvar] if isinstance(p.envvar, str)
                                                 else p.envvar or [])}  # fmt: skip
    assert {"G1TALK_MODEL", "G1TALK_G1_MOVES", "G1TALK_CORPUS"} <= envvars


@pytest.mark.slow
def test_version():
    out = _g1talk("--version")
    assert out.returncode == 0 and out.stdout.startswith("g1talk ")


@pytest.mark.slow
def test_bad_flag_is_one_line_and_exit_code_2():
    out = _g1talk("bench", "tracker", "--no-such-flag")
    assert out.returncode == 2
    assert out.stderr.strip().startswith("error:") and len(out.stderr.strip().splitlines()) == 1


def test_ctrl_c_and_exit_codes_reach_the_shell(monkeypatch, capsys):
    def interrupted() -> None:
        raise KeyboardInterrupt

    def failed() -> None:
        raise typer.Exit(1)

    monkeypatch.setattr(cli, "leave_now", sys.exit)  # the real one ends the process at once
    cli.app.command("test-interrupted", hidden=True)(interrupted)
    cli.app.command("test-failed", hidden=True)(failed)
    monkeypatch.setattr(sys, "argv", ["g1talk", "test-interrupted"])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 130 and "interrupted" in capsys.readouterr().err
    monkeypatch.setattr(sys, "argv", ["g1talk", "test-failed"])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 1


def test_every_bench_command_ends_with_its_json_line():
    """Statically: each bench command's last statement prints the metrics' JSON."""
    benches = {name for (group, *rest), _ in _commands(typer.main.get_command(cli.app))
               if group == "bench" for name in rest}  # fmt: skip
    found = {}
    for path in (ROOT / "agent" / "cli").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and node.name.startswith("bench_"):
                last = ast.unparse(node.body[-1])
                found[node.name.removeprefix("bench_")] = last
    assert benches <= set(found), benches - set(found)
    for name in benches:
        assert "print_metrics(" in found[name] or "json.dumps" in found[name], (name, found[name])


@pytest.mark.slow
@pytest.mark.parametrize("flag", [[], ["--json"]])
def test_bench_json_is_the_last_stdout_line(flag):
    out = _g1talk("bench", "tts", "--repeats", "1", *flag)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    metrics = json.loads(lines[-1])
    assert metrics["words"] > 0 and metrics["timing_monotonic"]
    assert len(lines) == 1, "the human listing goes to stderr"


def _interrupt_mid_turn(args: list[str], cwd: Path) -> tuple[int, float, str]:
    """Start g1talk, wait for the first gesture of the turn, send SIGINT; (code, seconds, err)."""
    proc = subprocess.Popen([sys.executable, "-m", "agent.cli", *args], cwd=cwd, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # fmt: skip
    err = []
    try:
        deadline = time.monotonic() + 240
        for line in proc.stderr:
            err.append(line)
            if "gesture" in line or time.monotonic() > deadline:
                break
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
        elapsed = time.monotonic() - t0
        err.append(proc.stderr.read())
    finally:
        proc.kill()
    return code, elapsed, "".join(err)


@pytest.mark.slow
def test_sigint_mid_turn_exits_130_with_a_valid_recording(tmp_path):
    from agent.media import read_recording

    dialogue = tmp_path / "talk.yaml"
    dialogue.write_text(f"turns:\n  - robot: {LONG_LINE}\n  - robot: And one more line.\n")
    for args in (["say", LONG_LINE, "-o", "say.rrd", "--controller", "baseline"],
                 ["run", str(dialogue), "-o", "run.rrd", "--controller", "baseline"]):
        code, elapsed, err = _interrupt_mid_turn(args, tmp_path)
        assert "gesture" in err, err
        assert code == 130, err
        assert elapsed < 2.0, f"{args[0]}: {elapsed:.2f} s to exit"
        rrd = tmp_path / args[args.index("-o") + 1]
        events = read_recording(rrd, "events").texts("/events/turn")
        assert events, f"{args[0]}: the recording holds the turn"
