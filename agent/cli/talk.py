"""Commands of the agent: chat, run, say, demo, view, and the turn and soak benchmarks."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import threading
from importlib import resources
from pathlib import Path

import typer
from rich.console import Console
from rich.progress import Progress

from agent.cli.output import print_metrics
from control.errors import UserError

console = Console(stderr=True)

DEMO_DIALOGUE = "demo.yaml"
CHAT_HELP = ("/help  this help    /save [PATH.rrd]  copy the recording so far    "
             "/quit  leave (Ctrl-D too)")  # fmt: skip


class AgentCommandError(UserError):
    """A bad path or option given to an agent command."""


def data_file(name: str) -> Path:
    return Path(str(resources.files("agent.data").joinpath(name)))


def _check_out(path: Path, flag: str, suffix: str) -> Path:
    path = path.expanduser()
    if path.suffix.lower() != suffix:
        raise AgentCommandError(f"{flag} {path}: the file name must end in {suffix}")
    if not path.resolve().parent.is_dir():
        raise AgentCommandError(f"{flag} {path}: folder {path.resolve().parent} does not exist")
    return path


def _config(controller: str, model: str | None, voice: Path | None, library: Path | None,
            realtime: bool, beats: bool = True, seed: int = 0, prompt_style: str | None = None,
            link: tuple = ("sim", None, False)):
    from agent.app.session import SessionConfig
    from control.controllers import CONTROLLERS

    if controller not in CONTROLLERS:
        raise AgentCommandError(f"--controller {controller!r}: use one of {', '.join(CONTROLLERS)}")
    if library is not None and not Path(library).is_dir():
        raise AgentCommandError(f"--library {library}: not a folder")
    # A robot on DDS lives on the wall clock: the session paces itself and idles at rest.
    realtime = realtime or link[0] != "sim"
    return SessionConfig(controller=controller, model=model,
                         voice=str(voice) if voice is not None else None, library=library,
                         realtime=realtime, beats=beats, seed=seed,
                         prompt_style=prompt_style, link=link[0], dds_domain=link[1],
                         real_robot=link[2])  # fmt: skip


# Options shared by the commands that run turns.
_MODEL = typer.Option(None, "--model", envvar="G1TALK_MODEL",
                      help="LLM: a GGUF file, or smollm2 / gemma3 (default gemma3).")  # fmt: skip
_STYLE = typer.Option(None, "--prompt-style", help="chatml, template (the GGUF's own chat "
                      "template) or transcript (base models); default: by model.")  # fmt: skip
_VOICE = typer.Option(None, "--voice", help="A piper .onnx voice (default: joe, en_US).")
_LIBRARY = typer.Option(None, "--library", help="A gesture library folder (default: built in).")
_CONTROLLER = typer.Option("policy", "--controller",
                           help="policy (the MotionTracker), baseline or pd.")  # fmt: skip
_VIDEO = typer.Option(None, "--video", help="Also render the recording to this MP4 (with sound).")
_ROBOT = typer.Option("sim", "--robot", help="sim (in-process MuJoCo) or dds[:INTERFACE]: a G1 "
                      "on Unitree's DDS topics (default interface lo: `g1talk robot sim`).")
_DOMAIN = typer.Option(None, "--domain", help="DDS domain (default: 1 on lo, 0 elsewhere).")
_REAL_ROBOT = typer.Option(False, "--real-robot", help="Allow a non-loopback interface: drive "
                           "a real G1 (prints the checklist first).")  # fmt: skip
_REALTIME = typer.Option(False, "--realtime/--offline",
                         help="Play the speech and pace the sim on the wall clock "
                         "(default: offline, as fast as it can).")  # fmt: skip


class _Printer:
    """Turn callbacks that show a turn in the terminal, one part per line.

    The reply streams on its own line as the LLM writes it; gesture notes and events that
    arrive meanwhile wait until that line is finished; then come the notes and the turn's
    stats, and the prompt starts on a clean line. The reply is printed again only where the
    spoken text differs from what streamed (the cleaning of markup, numbers, extra sentences).
    """

    def __init__(self, stream_tokens: bool = False):
        from agent.app.session import TurnCallbacks

        self.stream_tokens = stream_tokens
        self.callbacks = TurnCallbacks(
            on_token=self._token if stream_tokens else None,
            on_gesture=self._gesture,
            on_event=self._event,
        )
        self._lock = threading.Lock()  # tokens come from the text thread, notes from the main
        self._streamed = ""
        self._notes: list[str] = []

    def _token(self, piece: str) -> None:
        with self._lock:
            if not self._streamed:
                piece = piece.lstrip()
                if not piece:  # a reply opens on whitespace: wait for its first word
                    return
                console.print("[bold green]G1:[/] ", end="", highlight=False)
            self._streamed += piece
            console.print(piece, end="", soft_wrap=True, highlight=False, markup=False)

    def _note(self, line: str) -> None:
        with self._lock:
            if self._streamed:
                self._notes.append(line)
            else:
                console.print(line, highlight=False)

    def _gesture(self, t: float, ev) -> None:
        self._note(f"  [cyan]gesture[/] {ev.label} on '{ev.anchor_word}' at {t:.2f} s")

    def _event(self, t: float, kind: str, text: str) -> None:
        self._note(f"  [yellow]{kind}[/] at {t:.2f} s: {text}")

    def turn(self, result) -> None:
        with self._lock:
            streamed, notes = self._streamed, self._notes
            self._streamed, self._notes = "", []
        if streamed:
            console.print()  # end the streamed reply's line
            if " ".join(streamed.split()) != result.reply:
                console.print(f"  [dim]said:[/] {result.reply}", highlight=False)
        else:
            who = "G1" if result.role == "user" else "G1 (scripted)"
            console.print(f"[bold green]{who}:[/] {result.reply}", highlight=False)
        for line in notes:
            console.print(line, highlight=False)
        console.print(f"  [dim]{result.speech_s:.1f} s of speech in {result.wall_s:.1f} s, "
                      f"{len(result.gestures)} gestures, {result.falls} falls[/]")  # fmt: skip


def _render_video(rrd: Path, video: Path) -> None:
    from agent.media import RenderOptions, render_recording

    with console.status(f"rendering {video.name}"):
        result = render_recording(rrd, video, RenderOptions())
    console.print(f"{video}: {result.frames} frames, {result.duration_s:.1f} s"
                  + (", with audio" if result.audio else ""))  # fmt: skip


def _run_recorded(out: Path, video: Path | None, config, body) -> list:
    """Open a session on `out`, run `body(session, printer)`, finalize; then render the video."""
    from agent.app.session import Session

    out = _check_out(out, "-o", ".rrd")
    if video is not None:
        video = _check_out(video, "--video", ".mp4")
        from agent.media import select_backend

        select_backend()  # no GL backend: say so before the turns run
    printer = _Printer()
    with console.status("loading the voice, the gesture models and the tracker"):
        session = Session(config, out, report=lambda m: console.print(f"[yellow]{m}[/]"))
    with session:
        session.warm()
        results = body(session, printer)
    falls = session.falls
    console.print(f"{out}: {len(results)} turns, {session.time:.1f} s, {falls} falls")
    if video is not None:
        _render_video(out, video)
    return results


# ----------------------------------------------------------------------------- commands


def say(
    text: str = typer.Argument(..., help="What the robot says (verbatim)."),
    out: Path = typer.Option(Path("say.rrd"), "-o", "--out", help="The recording to write."),
    video: Path | None = _VIDEO,
    voice: Path | None = _VOICE,
    library: Path | None = _LIBRARY,
    controller: str = _CONTROLLER,
    realtime: bool = _REALTIME,
    robot: str = _ROBOT,
    domain: int | None = _DOMAIN,
    real_robot: bool = _REAL_ROBOT,
) -> None:
    """The robot says TEXT with gestures; the whole turn goes to a recording."""
    if not text.strip():
        raise AgentCommandError("nothing to say: the text is empty")
    config = _config(controller, None, voice, library, realtime,
                     link=(robot, domain, real_robot))

    def body(session, printer):
        result = session.say(text, printer.callbacks)
        printer.turn(result)
        return [result]

    _run_recorded(out, video, config, body)


def run(
    dialogue: Path = typer.Argument(..., metavar="DIALOGUE.yaml", help="A dialogue file."),
    out: Path = typer.Option(..., "-o", "--out", help="The recording to write (.rrd)."),
    video: Path | None = _VIDEO,
    model: str | None = _MODEL,
    prompt_style: str | None = _STYLE,
    voice: Path | None = _VOICE,
    library: Path | None = _LIBRARY,
    controller: str = _CONTROLLER,
    realtime: bool = _REALTIME,
    robot: str = _ROBOT,
    domain: int | None = _DOMAIN,
    real_robot: bool = _REAL_ROBOT,
) -> None:
    """Run a dialogue file (user: turns answered by the LLM, robot: turns said verbatim)."""
    from agent.app.dialogue import load_dialogue

    d = load_dialogue(dialogue)  # schema errors before anything loads
    config = _config(controller, model, voice, library, realtime, prompt_style=prompt_style,
                     link=(robot, domain, real_robot))
    _run_dialogue(d, out, video, config)


def _run_dialogue(d, out: Path, video: Path | None, config) -> None:
    def body(session, printer):
        results = []
        if d.title:
            session.log_event(session.time, f"dialogue: {d.title}", kind="session")
            console.print(f"[bold]{d.title}[/]")
        for turn in d.turns:
            if turn.role == "user":
                console.print(f"[bold blue]you:[/] {turn.text}", highlight=False)
            from agent.app.session import SessionError

            try:
                r = (session.respond if turn.role == "user" else session.say)(
                    turn.text, printer.callbacks, pause=turn.pause)  # fmt: skip
            except SessionError as exc:
                raise SessionError(f"{d.path}:{turn.line}: {exc}") from None
            printer.turn(r)
            results.append(r)
        return results

    _run_recorded(out, video, config, body)


def demo(
    out: Path = typer.Option(Path("demo.rrd"), "-o", "--out", help="The recording to write."),
    video: Path | None = _VIDEO,
    model: str | None = _MODEL,
    controller: str = _CONTROLLER,
    realtime: bool = _REALTIME,
    robot: str = _ROBOT,
    domain: int | None = _DOMAIN,
    real_robot: bool = _REAL_ROBOT,
) -> None:
    """The bundled dialogue (scripted lines and one LLM answer) into demo.rrd."""
    from agent.app.dialogue import load_dialogue

    d = load_dialogue(data_file(DEMO_DIALOGUE))
    _run_dialogue(d, out, video, _config(controller, model, None, None, realtime,
                                         link=(robot, domain, real_robot)))
    console.print(f"open it with `g1talk view {out}`, or `g1talk render {out} -o demo.mp4`")


def chat(
    record: Path | None = typer.Option(None, "--record", help="Keep the recording here (.rrd)."),
    model: str | None = _MODEL,
    prompt_style: str | None = _STYLE,
    voice: Path | None = _VOICE,
    library: Path | None = _LIBRARY,
    controller: str = _CONTROLLER,
    realtime: bool = typer.Option(True, "--realtime/--offline",
                                  help="Play speech and run the sim on the wall clock "
                                  "(default), or as fast as possible."),  # fmt: skip
    robot: str = _ROBOT,
    domain: int | None = _DOMAIN,
    real_robot: bool = _REAL_ROBOT,
) -> None:
    """Talk with the robot in the terminal: it answers, speaks and gestures (recorded)."""
    from agent.app.session import Session

    if record is not None:
        record = _check_out(record, "--record", ".rrd")
    config = _config(controller, model, voice, library, realtime, prompt_style=prompt_style,
                     link=(robot, domain, real_robot))
    tmp = None
    path = record
    if path is None:
        tmp = tempfile.TemporaryDirectory(prefix="g1talk-chat-")
        path = Path(tmp.name) / "chat.rrd"
    printer = _Printer(stream_tokens=True)
    try:
        with console.status("loading the LLM, the voice, the gesture models and the tracker"):
            session = Session(config, path, report=lambda m: console.print(f"[yellow]{m}[/]"))
            try:
                session.warm(llm=True)
            except BaseException:
                session.close(graceful=False)
                raise
        console.print(f"[bold]g1talk chat[/] ({session.llm.path.name}); {CHAT_HELP}")
        with session:
            while True:
                console.print("[bold blue]you>[/] ", end="")
                line = sys.stdin.readline()
                if not line:  # end of input
                    console.print()
                    break
                line = line.strip()
                if not line:
                    continue
                if line.startswith("/"):
                    if not _chat_command(line, session, path):
                        break
                    continue
                try:
                    printer.turn(session.respond(line, printer.callbacks, pause=0.3))
                except UserError as exc:  # one bad turn does not end the chat
                    console.print(f"[red]error:[/] {exc}", highlight=False)
        console.print(f"bye ({len(session.turns)} turns"
                      + (f", recorded in {record})" if record else ")"))  # fmt: skip
    finally:
        if tmp is not None:
            tmp.cleanup()


def _chat_command(line: str, session, path: Path) -> bool:
    """Handle a /command; False means quit."""
    cmd, _, arg = line.partition(" ")
    cmd = cmd.lower()
    if cmd in ("/quit", "/exit", "/q"):
        return False
    if cmd in ("/help", "/?"):
        console.print(CHAT_HELP)
        return True
    if cmd == "/save":
        dest = Path(arg.strip() or "chat.rrd").expanduser()
        try:
            dest = _check_out(dest, "/save", ".rrd")
        except AgentCommandError as exc:
            console.print(f"[red]{exc}[/]")
            return True
        session.recorder.flush()
        session.recorder.rec.flush()
        if dest.resolve() != path.resolve():
            from agent.media import layout_path

            shutil.copyfile(path, dest)
            if layout_path(path).is_file():
                shutil.copyfile(layout_path(path), layout_path(dest))
        console.print(f"saved the recording so far to {dest} ({session.time:.1f} s)")
        return True
    console.print(f"[red]unknown command {cmd}[/]; {CHAT_HELP}")
    return True


def view(
    recording: Path = typer.Argument(..., metavar="OUT.rrd", help="A g1talk recording."),
) -> None:
    """Open a recording in the rerun viewer, or say how to open it where none can start."""
    from agent.media import RecordingError

    if not recording.is_file():
        raise RecordingError(f"recording not found: {recording}")
    try:
        from rerun.chunk import RrdReader

        RrdReader(str(recording))
    except Exception as exc:
        raise RecordingError(f"{recording} is not a readable rerun recording ({exc})") from None
    from agent.media import layout_path

    files = [str(recording)]
    if layout_path(recording).is_file():
        files.append(str(layout_path(recording)))
    viewer = shutil.which("rerun")
    display = (sys.platform in ("darwin", "win32") or os.environ.get("DISPLAY")
               or os.environ.get("WAYLAND_DISPLAY"))  # fmt: skip
    if viewer and display:
        # This project never phones home: turn the viewer's analytics off first.
        subprocess.run([viewer, "analytics", "disable"], capture_output=True, check=False)
        subprocess.Popen([viewer, *files], start_new_session=True)
        console.print(f"opened {recording} in the rerun viewer")
        return
    why = "no display" if viewer else "no rerun viewer on PATH"
    names = " ".join(Path(f).name for f in files)
    typer.echo(f"{why} here, so no viewer can start. To look at {recording}:\n"
               f"  - on a machine with a screen: pip install rerun-sdk==0.41.*; "
               f"rerun analytics disable; rerun {names}\n"
               f"  - in a browser: rerun --serve-web {names}\n"
               f"  - or without a viewer: g1talk render {recording} -o "
               f"{recording.with_suffix('.mp4').name} (video) or -o "
               f"{recording.with_suffix('.png').name} (contact sheet)")  # fmt: skip


# ----------------------------------------------------------------------------- benchmarks


def bench_turn(
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    model: str | None = _MODEL,
    prompt_style: str | None = _STYLE,
    controller: str = _CONTROLLER,
    messages: Path | None = typer.Option(None, help="Messages, one a line (default: the 30)."),
    limit: int | None = typer.Option(None, help="Only the first N messages."),
    replies: Path | None = typer.Option(None, help="Also write each message and reply (JSONL)."),
    sets: bool = typer.Option(True, "--sets/--no-sets",
                              help="Also the gesture requests and the persona questions."),
) -> None:
    """Whole turns, offline, default models: latency, speed and reply quality over 30 messages,
    then gesture requests (honoured, false alarms) and identity questions (persona)."""
    from agent.app.bench import (load_bench_messages, load_persona_questions,
                                 load_request_cases, run_turn_bench, write_replies)  # fmt: skip

    msgs = load_bench_messages(messages)[:limit]
    asks = load_request_cases() if sets else []
    persona = load_persona_questions() if sets else []
    config = _config(controller, model, None, None, False, prompt_style=prompt_style)

    with Progress(console=console) as bar:
        task = bar.add_task("turns", total=len(msgs) + len(asks) + len(persona))

        def show(k: int, msg: str, r) -> None:
            bar.advance(task)
            if not json_out:
                console.print(f"{k + 1:>2} {msg} -> {r.reply}  [dim]({r.first_audio_s:.2f} s "
                              f"to audio, rtf {r.rtf:.2f})[/]", highlight=False)  # fmt: skip

        bench = run_turn_bench(config, msgs, on_turn=show, requests=asks, persona=persona)
    if replies is not None:
        write_replies(replies, bench)
    print_metrics(console, bench.metrics, json_out)


def bench_soak(
    json_out: bool = typer.Option(False, "--json", help="Print the metrics as JSON (last line)."),
    turns: int = typer.Option(100, "--turns", help="How many turns."),
    model: str | None = _MODEL,
    controller: str = _CONTROLLER,
    plot: Path | None = typer.Option(None, "--plot", help="Also draw memory per turn (PNG)."),
) -> None:
    """Many turns in one session (LLM turns on the bench messages): errors, falls, memory."""
    from agent.app.bench import plot_soak, run_soak_bench

    config = _config(controller, model, None, None, False)
    with Progress(console=console) as bar:
        task = bar.add_task("turns", total=turns)
        soak = run_soak_bench(config, turns, report=console.print, every=0 if json_out else 10,
                              on_turn=lambda k: bar.advance(task))
    metrics = soak.metrics
    if plot is not None:
        console.print(f"plot -> {plot_soak(soak.rss_mb, metrics, plot)}")
    print_metrics(console, metrics, json_out)


def register(app: typer.Typer, bench: typer.Typer, train: typer.Typer) -> None:
    app.command()(chat)
    app.command()(run)
    app.command()(say)
    app.command()(demo)
    app.command()(view)
    bench.command("turn")(bench_turn)
    bench.command("soak")(bench_soak)
