"""`g1talk chat` driven through stdin (in process), and `g1talk view` on a bad file."""

import subprocess
import sys
import warnings

import pytest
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


@pytest.mark.slow
def test_chat_in_a_pseudo_terminal_shows_each_part_on_its_own_line(tmp_path):
    """A real terminal: the streamed reply is one line, printed once; notes and stats below."""
    import os
    import pty
    import re
    import select
    import time

    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "agent.cli", "chat", "--offline",
                             "--controller", "baseline", "--record", str(tmp_path / "c.rrd")],
                            stdin=slave, stdout=slave, stderr=slave, close_fds=True,
                            env={**os.environ, "COLUMNS": "160", "TERM": "xterm"})  # fmt: skip
    os.close(slave)
    screen, sent = b"", False
    deadline = time.monotonic() + 240
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            ready, _, _ = select.select([master], [], [], 0.5)
            if ready:
                try:
                    screen += os.read(master, 4096)
                except OSError:
                    break
            text = screen.decode(errors="replace")
            if not sent and "you" in text.lower() and ">" in text.split("\n")[-1]:
                os.write(master, b"Hi! Can you wave at me?\n")
                sent = True
            if sent and "s of speech in" in text:
                os.write(master, b"/quit\n")
                sent = "quit"
    finally:
        proc.wait(timeout=60)
        os.close(master)
    plain = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", screen.decode(errors="replace")).replace("\r", "")
    lines = [ln for ln in plain.split("\n") if ln.strip()]
    reply_lines = [ln for ln in lines if ln.startswith("G1:")]
    assert len(reply_lines) == 1, plain
    i = lines.index(reply_lines[0])
    assert "gesture" not in reply_lines[0] and "s of speech in" not in reply_lines[0]
    after = lines[i + 1:]
    assert any("s of speech in" in ln for ln in after), plain
    reply = reply_lines[0][len("G1:"):].strip()
    assert plain.count(reply) == 1 or any(ln.strip().startswith("said:") for ln in after)
