"""The agent's session: dialogue files, the streamed turn pipeline, recordings, falls, Ctrl-C."""

import os
import time
import signal

import numpy as np
import pytest

from agent.app.dialogue import DialogueError, load_dialogue, parse_dialogue
from agent.app.llm import FALLBACK_REPLY
from agent.app.session import Session, SessionConfig, TurnCallbacks
from agent.app.streaming import ReplyStreamer
from agent.media import read_recording

BASELINE = SessionConfig(controller="baseline", beats=False)


@pytest.fixture(scope="module")
def synthesizer():
    from gesture.synthesize import GestureSynthesizer

    return GestureSynthesizer(beats=False)


# ----------------------------------------------------------------------------- dialogue files


def test_dialogue_forms_and_pauses():
    d = parse_dialogue("title: t\npause: 0.5\nturns:\n  - user: Hi there\n"
                       "  - robot: Hello!\n    pause: 1.25\n")
    assert d.title == "t"
    assert [(t.role, t.text, t.pause, t.line) for t in d.turns] == [
        ("user", "Hi there", 0.5, 4), ("robot", "Hello!", 1.25, 5)]
    assert d.needs_llm
    plain = parse_dialogue("- robot: One.\n- robot: Two.\n")
    assert [t.text for t in plain.turns] == ["One.", "Two."] and not plain.needs_llm


@pytest.mark.parametrize("text, line, what", [
    ("- user: hi\n- robot:\n", 2, "needs text"),
    ("turns:\n  - user: a\n  - robat: b\n", 3, "unknown turn key 'robat'"),
    ("- user: a\n  robot: b\n", 2, "both"),
    ("- user: a\n- just text\n", 2, "a turn must be"),
    ("- robot: a\n  pause: soon\n", 2, "pause"),
    ("title: x\n", 1, "no 'turns:'"),
    ("- user: [unclosed\n- robot: b\n", 2, "not valid YAML"),
    ("", 1, "empty"),
])
def test_dialogue_errors_name_the_line(text, line, what):
    with pytest.raises(DialogueError) as exc:
        parse_dialogue(text, "show.yaml")
    assert str(exc.value).startswith(f"show.yaml:{line}: ")
    assert what in str(exc.value)


def test_bundled_demo_mixes_user_and_robot_turns():
    from agent.cli.talk import DEMO_DIALOGUE, data_file

    d = load_dialogue(data_file(DEMO_DIALOGUE))
    assert 3 <= len(d.turns) <= 4 and {t.role for t in d.turns} == {"user", "robot"}


@pytest.mark.slow
def test_cli_run_with_a_bad_dialogue_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.yaml"
    bad.write_text("- robot: fine\n- robot: also fine\n- narrator: no\n")
    proc = subprocess.run([sys.executable, "-m", "agent.cli", "run", str(bad), "-o",
                           str(tmp_path / "x.rrd")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        f"error: {bad}:3: unknown turn key 'narrator'; a turn is 'user: text' or 'robot: text' "
        "(optionally with 'pause: seconds')"]
    assert not (tmp_path / "x.rrd").exists()


# ----------------------------------------------------------------------------- reply streaming


def test_reply_streamer_emits_sentences_as_they_complete_and_stops_at_the_budget():
    r = ReplyStreamer()
    assert r.feed("Hello the") == []
    assert r.feed("re! I am G1") == ["Hello there!"]
    assert r.feed(". **Nice** to ") == ["I am G1."]
    assert r.feed("meet you. And more") == ["Nice to meet you."]
    assert r.full  # three sentences: the model can stop
    assert r.finish() == [] and r.reply == "Hello there! I am G1. Nice to meet you."


def test_reply_streamer_drops_a_sentence_cut_by_the_token_limit():
    r = ReplyStreamer()
    r.feed("I like music. It makes me feel")
    assert r.finish(truncated=True) == [] and r.reply == "I like music."
    empty = ReplyStreamer()
    empty.feed("*** ")
    assert empty.finish() == [FALLBACK_REPLY]


# ----------------------------------------------------------------------------- the pipeline


@pytest.mark.slow
def test_two_turn_dialogue_makes_a_consistent_recording(tmp_path, synthesizer):
    path = tmp_path / "two.yaml"
    # The gesture's word comes late enough in its phrase for the preparation (a gesture on a
    # turn's very first word cannot be prepared in time and is left out; gesture.fusion.place).
    path.write_text("- robot: Good morning! I think this idea is really big.\n  pause: 0.4\n"
                    "- robot: This is a big idea.\n")
    out = tmp_path / "two.rrd"
    sentences = []
    with Session(BASELINE, out, synthesizer=synthesizer) as s:
        results = s.run_dialogue(load_dialogue(path), TurnCallbacks(on_sentence=sentences.append))
    assert [r.reply for r in results] == ["Good morning! I think this idea is really big.",
                                         "This is a big idea."]
    assert sentences == ["Good morning!", "I think this idea is really big.", "This is a big idea."]
    first, second = results
    for r in results:  # where the time went: a robot turn has no LLM, every other stage worked
        assert r.stage_s["llm"] == 0.0
        assert all(0.0 < r.stage_s[k] < r.wall_s for k in ("speech", "gestures", "physics"))
    # One timeline: the second turn starts after the first one's speech, return to rest and pause.
    assert second.start >= first.start + first.speech_s + 0.4

    audio = read_recording(out, "audio").audio("/audio")
    assert [round(t, 3) for t, _ in audio] == [round(first.start, 3), round(second.start, 3)]
    words = read_recording(out, "speech").texts("/speech/words")
    assert [w for _, _, w in words] == ["Good", "morning", "I", "think", "this", "idea", "is",
                                        "really", "big", "This", "is", "a", "big", "idea"]
    for r, (lo, hi) in zip(results, ((0, 9), (9, 14))):
        times = [t for t, _, _ in words[lo:hi]]
        assert r.start <= min(times) and max(times) <= r.start + r.speech_s
    events = read_recording(out, "events")
    gestures = events.texts("/events/gesture")
    assert gestures, "no gesture events recorded"
    assert {round(t, 3) for t, _, _ in gestures} == {round(t, 3) for r in results
                                                      for t, _ in r.gestures}
    turns = events.texts("/events/turn")
    assert [round(t, 3) for t, _, _ in turns] == [round(first.start, 3), round(second.start, 3)]
    joints = read_recording(out, "joints/right_shoulder_pitch")
    t_sim, q_sim = joints.scalars("joints/right_shoulder_pitch/sim")
    t_ref, q_ref = joints.scalars("joints/right_shoulder_pitch/reference")
    assert np.allclose(np.diff(t_sim), 0.02, atol=1e-6)  # every 50 Hz frame, no gap, no repeat
    assert len(t_ref) == len(t_sim) and t_sim[0] == 0.0
    assert t_sim[-1] > second.start + second.speech_s
    # The arm moves during the turns (reference and the tracked robot) and rests before them.
    during = (t_ref > first.start) & (t_ref < first.start + first.speech_s)
    assert np.ptp(q_ref[during]) > 0.1 and np.ptp(q_sim[during]) > 0.05
    # Before the turn's motion (which may start up to lead_in_s before the speech) it rests.
    from gesture.synthesize import SynthesisConfig

    assert np.ptp(q_ref[t_ref < first.start - SynthesisConfig().lead_in_s - 0.02]) < 1e-9
    _, err = read_recording(out, "tracking").scalars("tracking/error")
    assert np.all(np.isfinite(err))


@pytest.mark.slow
def test_a_fall_is_logged_and_the_session_goes_on(tmp_path, synthesizer):
    out = tmp_path / "fall.rrd"
    with Session(BASELINE, out, synthesizer=synthesizer) as s:
        s.sim.apply_push(np.array([900.0, 0.0, 0.0]))  # shoved hard: it must go down
        s.idle(1.5)
        assert s.falls >= 1
        result = s.say("I am fine.")
        assert result.falls == 0 and not s.sim.fell
    falls = read_recording(out, "events").texts("/events/fall")
    assert falls and "reset standing" in falls[0][2]
    assert len(read_recording(out, "audio").audio("/audio")) == 1


@pytest.mark.slow
def test_ctrl_c_during_a_turn_leaves_a_finalized_recording(tmp_path, synthesizer):
    out = tmp_path / "interrupted.rrd"

    def interrupt(sentence):
        os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        with Session(BASELINE, out, synthesizer=synthesizer) as s:
            s.say("I will be interrupted. This sentence may never finish, "
                  "and neither will this one.", TurnCallbacks(on_sentence=interrupt))
    assert read_recording(out, "events").texts("/events/turn")
    assert read_recording(out, "audio").audio("/audio"), "the audio said before Ctrl-C is kept"
    t, _ = read_recording(out, "joints/left_elbow").scalars("joints/left_elbow/sim")
    assert len(t) > 0


@pytest.mark.slow
def test_no_audio_device_does_not_crash_real_time_mode(tmp_path, synthesizer, monkeypatch):
    import agent.speech.audio_out as playback

    monkeypatch.setattr(playback, "output_device",
                        lambda: playback.OutputDevice(False, "no audio output device"))
    monkeypatch.setattr(playback, "_reported", False)
    notes = []
    cfg = SessionConfig(controller="baseline", beats=False, realtime=True)
    with Session(cfg, tmp_path / "rt.rrd", synthesizer=synthesizer, report=notes.append) as s:
        r = s.say("Hi.")
        s.say("Bye.")
    assert r.reply == "Hi." and r.speech_s > 0
    assert len([n for n in notes if n.startswith("audio:")]) == 1


@pytest.mark.slow
def test_real_time_turn_plays_through_an_alsa_null_device(tmp_path):
    """With PortAudio and an ALSA `null` default device (no sound card needed), a real-time turn
    plays every phrase through sounddevice, paced on the wall clock, without underruns."""
    import json
    import subprocess
    import sys

    pytest.importorskip("sounddevice", exc_type=OSError)  # needs the PortAudio library
    (tmp_path / ".asoundrc").write_text("pcm.!default { type null }\n")
    script = (
        "import json, time\n"
        "from agent.app.session import Session, SessionConfig\n"
        "cfg = SessionConfig(controller='baseline', beats=False, realtime=True)\n"
        "with Session(cfg, None) as s:\n"
        "    t0 = time.perf_counter()\n"
        "    r = s.say('Hello there, I am G one. It is nice to meet you today.')\n"
        "    s.player.wait()\n"
        "    wall = time.perf_counter() - t0\n"
        "    print(json.dumps({'device': s.player.device.available, 'playing': s.player.playing,"
        " 'chunks': s.player.chunks_played, 'underruns': s.player.underruns,"
        " 'speech_s': r.speech_s, 'wall_s': wall}))\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300, env={**os.environ, "HOME": str(tmp_path)})
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["device"] and got["playing"] and got["chunks"] >= 2
    assert got["underruns"] == 0
    assert got["wall_s"] >= 0.9 * got["speech_s"], "real-time pacing"


class _LatePhrases:
    """A synthesizer whose turns make every phrase after the first `delay_s` late."""

    def __init__(self, synth, delay_s: float):
        self.synth, self.delay_s = synth, delay_s

    def __getattr__(self, name):
        return getattr(self.synth, name)

    def turn(self, *args, **kwargs):
        inner, delay, count = self.synth.turn(*args, **kwargs), self.delay_s, [0]

        class Late:
            def __getattr__(self, name):
                return getattr(inner, name)

            def add(self, chunk):
                count[0] += 1
                if count[0] > 1:
                    time.sleep(delay)
                return inner.add(chunk)

        return Late()


@pytest.mark.slow
def test_real_time_robot_holds_its_pose_while_a_phrase_is_late(tmp_path, synthesizer):
    """In real time the robot never waits: while the second phrase is late it holds the pose
    the first ends on, frame by frame at 50 Hz, and the second phrase's audio, words and
    gestures come that much later."""
    cfg = SessionConfig(controller="baseline", beats=False, realtime=True, mute=True)
    out = tmp_path / "late.rrd"
    with Session(cfg, out, synthesizer=_LatePhrases(synthesizer, 2.5)) as s:
        s.trace = []
        t0 = time.perf_counter()
        r = s.say("Hello there. This second sentence arrives late.")
        wall = time.perf_counter() - t0
        turn = s._turn
    assert r.falls == 0
    assert len(turn.chunk_held) >= 2 and turn.chunk_held[0] == 0
    held = turn.chunk_held[-1]
    # The delay less the first phrase's playing time (about 1.6 s) was held.
    assert 0.4 * 50 <= held <= 2.5 * 50, held
    # Stepped at the frame rate all along: the frames stepped cover the turn's wall time.
    assert len(s.trace) / 50 >= 0.9 * wall
    refs = np.stack([q for q, _ in s.trace])
    still = np.all(np.abs(np.diff(refs[:, 7:], axis=0)) < 1e-12, axis=1)
    longest, run = 0, 0
    for flag in still:
        run = run + 1 if flag else 0
        longest = max(longest, run)
    assert longest >= held - 1
    # The recording's words of the late phrase come later by the frames held.
    words = read_recording(out, "speech").texts("/speech/words")
    late = turn.chunks[-1].words[0]
    t_word = [t for t, _, text in words if text == late.text][-1]
    assert t_word == pytest.approx(turn.t_turn + held / 50 + late.start, abs=0.03)
    import io
    import wave

    (_, blob), = read_recording(out, "audio").audio("/audio")
    with wave.open(io.BytesIO(blob)) as w:
        samples, rate = w.getnframes(), w.getframerate()
    speech = sum(len(c.audio) for c in turn.chunks)
    assert samples == pytest.approx(speech + held * rate / 50, abs=rate / 50)


def test_played_audio_puts_the_held_frames_before_each_late_phrase():
    from types import SimpleNamespace

    from agent.app.turn import played_audio

    a, b = np.ones(100, np.float32), 2 * np.ones(50, np.float32)
    out = played_audio([SimpleNamespace(audio=a), SimpleNamespace(audio=b)], [0, 3], 1000, 50.0)
    assert len(out) == 100 + 60 + 50
    assert np.all(out[100:160] == 0) and np.all(out[160:] == 2) and np.all(out[:100] == 1)
