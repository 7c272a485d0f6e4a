"""`g1talk say --video`: the recording and an MP4 with the speech; a bad -o is one line."""

import subprocess
import sys

import pytest
from typer.testing import CliRunner

from agent.cli.main import app
from agent.media import probe_mp4, read_recording, sheet_layout


@pytest.mark.slow
def test_say_writes_a_recording_and_a_video_with_sound(tmp_path):
    out, video = tmp_path / "hi.rrd", tmp_path / "hi.mp4"
    result = CliRunner().invoke(app, ["say", "Hi, I am G1.", "-o", str(out), "--video",
                                      str(video), "--controller", "baseline"])  # fmt: skip
    assert result.exit_code == 0, (result.output, result.exception)
    words = [w for _, _, w in read_recording(out, "speech").texts("/speech/words")]
    assert words == ["Hi", "I", "am", "G", "one"]
    t_end = read_recording(out, "joints/left_elbow").scalars("joints/left_elbow/sim")[0][-1]
    info = probe_mp4(video)
    assert info.audio_rate and info.audio_duration_s > 1.0
    assert abs(info.frames / info.fps - t_end) < 0.1  # the whole recording, at 25 frames/s


@pytest.mark.slow
def test_say_with_a_bad_out_is_one_line_exit_2(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "agent.cli", "say", "Hello", "-o",
                          str(tmp_path / "no" / "x.rrd")], capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.strip().startswith("error: -o")
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_render_runs_a_dialogue_file_through_the_agent(tmp_path):
    from PIL import Image

    show = tmp_path / "show.yaml"
    show.write_text("- robot: Hello there.\n")
    out = tmp_path / "show.png"
    args = ["render", str(show), "-o", str(out), "--frames", "2", "--columns", "2",
            "--width", "160", "--height", "120"]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, (result.output, result.exception)
    assert (tmp_path / "show.rrd").is_file()  # the agent recorded the dialogue beside the sheet
    layout = sheet_layout(2, 160, 120, 2)
    assert Image.open(out).size == (layout.width, layout.height)
    words = [w for _, _, w in read_recording(tmp_path / "show.rrd", "speech").texts("/speech")]
    assert words == ["Hello", "there"]
