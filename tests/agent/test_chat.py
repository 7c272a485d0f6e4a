import pytest

"""`g1talk chat` driven through stdin (in process), and `g1talk view` on a bad file."""

import subprocess
import sys
import warnings

from typer.testing import CliRunner

from agent.cli.main import app
from agent.media import read_recording


@pytest.mark.slow
def test_chat_through_stdin_answers_saves_and_quits(tmp_path):
    record, saved = tmp_path / "chat.rrd", tmp_path / "saved.rrd"
    result = CliRunner().invoke(
        app, ["chat", "--offline", "--controller", "baseline", "--record", str(record)],
        input=f"Hello! Who are you?\n/help\n/save {saved}\n/quit\nnever read\n")  # fmt: skip
    assert result.exit_code == 0, (result.output, result.exception)
    out = result.stderr
    assert "/save [PATH.rrd]" in out and "bye (1 turns" in out
    reply = out.split("G1:", 2)[-1].split("\n")[0].strip()
    assert reply and "never read" not in out
    assert read_recording(record, "speech").texts("/speech/words")
    assert len(read_recording(record, "audio").audio("/audio")) == 1
    # The /save copy is taken mid-session (no footer yet): rerun and g1talk still read it all.
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        paths = {c.entity_path for c in RrdReader(str(saved)).stream()}
    assert "/speech/words" in paths and "/audio/speech" in paths
    copy = read_recording(saved)
    assert copy.texts("/speech/words") == read_recording(record).texts("/speech/words")


@pytest.mark.slow
def test_view_of_a_bad_file_is_one_line_exit_2(tmp_path):
    junk = tmp_path / "junk.rrd"
    junk.write_bytes(b"not a recording")
    view = subprocess.run([sys.executable, "-m", "agent.cli", "view", str(junk)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert view.returncode == 2 and "not a readable rerun recording" in view.stderr
    assert len(view.stderr.strip().splitlines()) == 1
