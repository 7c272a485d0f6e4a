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


def test_chat_screen_keeps_the_reply_on_its_own_line(monkeypatch):
    """Tokens stream on the reply's line; a gesture noted meanwhile waits below it; the reply is
    not printed twice when it was spoken as streamed."""
    import io
    from types import SimpleNamespace

    from rich.console import Console

    from agent.cli import talk

    out = io.StringIO()
    monkeypatch.setattr(talk, "console", Console(file=out, width=200, color_system=None))
    printer = talk._Printer(stream_tokens=True)
    for piece in (" I am a little", " shy, but"):
        printer.callbacks.on_token(piece)
    printer.callbacks.on_gesture(1.7, SimpleNamespace(label="ARMS SELF-EMBRACE", anchor_word="shy"))
    printer.callbacks.on_token(" I like to meet new people.")
    reply = "I am a little shy, but I like to meet new people."
    printer.turn(SimpleNamespace(role="user", reply=reply, speech_s=3.2, wall_s=1.1,
                                 gestures=[1], falls=0))  # fmt: skip
    lines = out.getvalue().splitlines()
    assert lines[0] == f"G1: {reply}"
    assert lines[1].strip() == "gesture ARMS SELF-EMBRACE on 'shy' at 1.70 s"
    assert "3.2 s of speech" in lines[2] and len(lines) == 3
    assert out.getvalue().count(reply) == 1
