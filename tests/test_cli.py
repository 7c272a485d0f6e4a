import subprocess
import sys


def test_train_commands_are_registered_when_run_as_a_module():
    # `python -m agent.cli` runs the CLI as __main__; groups imported from agent.cli by the
    # command modules would be a second copy that the running app never shows.
    out = subprocess.run([sys.executable, "-m", "agent.cli", "train", "--help"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    for name in ("tracker", "rvq", "gpt"):
        assert name in out.stdout
