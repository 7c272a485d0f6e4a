import subprocess
import sys


def test_train_commands_are_registered_when_run_as_a_module():
    # `python -m agent.cli.main` runs the CLI as __main__; groups imported from agent.cli.main by the
    # command modules would be a second copy that the running app never shows.
    out = subprocess.run([sys.executable, "-m", "agent.cli", "train", "--help"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    for name in ("tracker", "rvq", "gpt"):
        assert name in out.stdout


def test_ctrl_c_and_exit_codes_reach_the_shell(monkeypatch, capsys):
    import pytest
    import typer

    from agent import cli

    def interrupted() -> None:
        raise KeyboardInterrupt

    def invalid() -> None:
        raise typer.Exit(1)

    cli.app.command("test-interrupted", hidden=True)(interrupted)
    cli.app.command("test-invalid", hidden=True)(invalid)
    monkeypatch.setattr(sys, "argv", ["g1talk", "test-interrupted"])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 2 and "interrupted" in capsys.readouterr().err
    monkeypatch.setattr(sys, "argv", ["g1talk", "test-invalid"])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == 1
