"""Whole-turn benchmarks of the agent: `bench turn` (latency, speed, reply quality) and
`bench soak` (many turns in one session: errors, falls, memory).

Both run real sessions offline with the default models into a temporary recording. The metrics'
names are the CLI's contract (docs/design/cli.md).
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import psutil

from agent.app.llm import reply_ok
from agent.app.session import Session, SessionConfig, SessionError
from agent.app.turn import TurnResult
from control.errors import UserError
from gesture.retrieval import get_embedder

BENCH_MESSAGES = "bench_messages.txt"


def load_bench_messages(path: Path | None = None) -> list[str]:
    """The bench's user messages, one a line (# comments), default the shipped 30."""
    p = path or Path(str(resources.files("agent.data").joinpath(BENCH_MESSAGES)))
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise SessionError(f"--messages {p}: {exc}") from None
    msgs = [ln.strip() for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not msgs:
        raise SessionError(f"--messages {p}: no messages")
    return msgs


@dataclass
class TurnBench:
    messages: list[str]
    turns: list[TurnResult]
    relevance: list[float]  # cosine similarity of each message and its reply
    metrics: dict


def _relevance(messages: list[str], replies: list[str]) -> list[float]:
    embedder = get_embedder()
    va, vb = embedder.encode(messages), embedder.encode(replies)
    return [float(x @ y) for x, y in zip(va, vb)]


def run_turn_bench(config: SessionConfig, messages: list[str],
                   on_turn: Callable[[int, str, TurnResult], None] | None = None
                   ) -> TurnBench:  # fmt: skip
    """One LLM turn per message in one session; `on_turn(k, message, result)` after each."""
    rows: list[TurnResult] = []
    with tempfile.TemporaryDirectory(prefix="g1talk-bench-turn-") as tmp:
        with Session(config, Path(tmp) / "bench.rrd") as session:
            session.warm(llm=True)
            for k, msg in enumerate(messages):
                r = session.respond(msg, pause=0.3)
                rows.append(r)
                if on_turn is not None:
                    on_turn(k, msg, r)
            model_name = session.llm.path.name
    rel = _relevance(messages, [r.reply for r in rows])
    metrics = _turn_metrics(rows, rel) | {"model": model_name, "controller": config.controller}
    return TurnBench(messages, rows, rel, metrics)


def _turn_metrics(rows: list[TurnResult], rel: list[float]) -> dict:
    speech = sum(r.speech_s for r in rows)
    wall = sum(r.wall_s for r in rows)
    tokens = sum(r.llm_tokens for r in rows)
    llm_s = sum(r.llm_s for r in rows)
    fa = [r.first_audio_s for r in rows if r.first_audio_s is not None]
    fm = [r.first_motion_s for r in rows if r.first_motion_s is not None]
    return {
        "turns": len(rows),
        "time_to_first_audio_s": round(sum(fa) / len(fa), 3),
        "time_to_first_motion_s": round(sum(fm) / len(fm), 3),
        "turn_rtf": round(speech / wall, 3),
        "llm_tok_s": round(tokens / llm_s, 1) if llm_s > 0 else None,
        "reply_ok_rate": round(sum(reply_ok(r.reply) for r in rows) / len(rows), 3),
        "reply_relevance": round(sum(rel) / len(rel), 3),
        "raw_reply_ok_rate": round(sum(reply_ok(r.raw_reply.strip()) for r in rows) / len(rows), 3),
        "time_to_first_audio_max_s": round(max(fa), 3),
        "mean_reply_words": round(sum(len(r.reply.split()) for r in rows) / len(rows), 1),
        "speech_s": round(speech, 1),
        # Working seconds per stage over all turns (stages overlap, so they sum past wall_s;
        # physics includes the tracker and the recording).
        "stage_s": {k: round(sum(r.stage_s.get(k, 0.0) for r in rows), 2)
                    for k in ("llm", "speech", "gestures", "physics")},  # fmt: skip
        "wall_s": round(wall, 2),
        "gestures": sum(len(r.gestures) for r in rows),
        "falls": sum(r.falls for r in rows),
    }


def write_replies(path: Path, bench: TurnBench) -> None:
    """Each message, its reply, the raw LLM text, whether it is well formed, its relevance."""
    with open(path, "w", encoding="utf-8") as f:
        for msg, r, c in zip(bench.messages, bench.turns, bench.relevance):
            f.write(json.dumps({"message": msg, "reply": r.reply, "raw": r.raw_reply,
                                "ok": reply_ok(r.reply), "relevance": round(c, 3)}) + "\n")


@dataclass
class SoakBench:
    metrics: dict
    rss_mb: list[float]  # the process's resident memory after each turn


def run_soak_bench(config: SessionConfig, turns: int, report: Callable[[str], None] = print,
                   every: int = 10, on_turn: Callable[[int], None] | None = None
                   ) -> SoakBench:  # fmt: skip
    """`turns` LLM turns in one session: errors, falls and the process's memory over them.

    `report` gets a turn's error, and a progress line every `every` turns (0: none);
    `on_turn(k)` is called after each turn."""
    if turns < 2:
        raise SessionError("--turns must be at least 2")
    msgs = load_bench_messages()
    proc = psutil.Process()
    errors, rss = 0, []
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="g1talk-bench-soak-") as tmp:
        with Session(config, Path(tmp) / "soak.rrd") as session:
            session.warm(llm=True)
            for k in range(turns):
                try:
                    session.respond(msgs[k % len(msgs)], pause=0.2)
                except UserError as exc:
                    errors += 1
                    report(f"turn {k + 1}: {exc}")
                rss.append(proc.memory_info().rss / 2**20)
                if on_turn is not None:
                    on_turn(k)
                if every and (k + 1) % every == 0:
                    report(f"{k + 1} turns, rss {rss[-1]:.0f} MB, {session.falls} falls")
            falls = session.falls
            session_s = session.time
    return SoakBench({
        "turns": turns,
        "errors": errors,
        "falls": falls,
        "rss_growth_mb": round(rss[-1] - rss[0], 1),  # from after the first turn to the end
        "rss_start_mb": round(rss[0], 1),
        "rss_max_mb": round(max(rss), 1),
        "rss_every_10_turns_mb": [round(x, 1) for x in rss[9::10]],
        "session_s": round(session_s, 1),
        "wall_s": round(time.perf_counter() - t0, 1),
    }, rss)


def plot_soak(rss_mb: list[float], metrics: dict, path: Path) -> Path:
    """Resident memory after each turn of a soak run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(range(1, len(rss_mb) + 1), rss_mb, lw=1.2)
    ax.set_xlabel("turn")
    ax.set_ylabel("resident memory (MB)")
    ax.set_title(f"{metrics['turns']} turns: growth {metrics['rss_growth_mb']} MB, "
                 f"{metrics['errors']} errors, {metrics['falls']} falls")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
