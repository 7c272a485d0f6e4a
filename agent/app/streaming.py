"""Streaming between a turn's stages: the LLM's text as sentences, and stage threads and queues.

`ReplyStreamer` turns the LLM's streamed text into cleaned, speakable sentences as soon as each is
complete. `run_stage` runs one stage of a turn on a session thread, handing its items, its end
and its errors down a queue that `stage_items` reads on the consuming side.
"""

from __future__ import annotations

import queue
import re
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor

from agent.app.llm import FALLBACK_REPLY, MAX_SENTENCES, clean_reply

POLL_S = 0.1  # queue waits wake up this often (Ctrl-C, stop requests)

_BOUNDARY = re.compile(r"(?<=[.!?])\s+")


class ReplyStreamer:
    """Turns streamed LLM text into cleaned, speakable sentences as soon as each is complete.

    The cleaning is `agent.app.llm.clean_reply` (markup, links, lists, letters, at most 3 sentences
    and 40 words), applied to the complete sentences so far; `full` becomes True when the
    budget is used up, so the caller can stop the model early.
    """

    def __init__(self) -> None:
        self.raw = ""
        self.sent: list[str] = []
        self.full = False

    def feed(self, piece: str) -> list[str]:
        self.raw += piece
        parts = _BOUNDARY.split(self.raw.lstrip())
        if len(parts) < 2:
            return []
        return self._emit(" ".join(parts[:-1]), complete=False)

    def finish(self, truncated: bool = False) -> list[str]:
        """The rest of the reply (a sentence cut off by the token limit goes if others exist)."""
        text = self.raw.strip()
        if truncated and not re.search(r"[.!?]\s*$", text):
            parts = _BOUNDARY.split(text)
            if len(parts) > 1 or self.sent:
                text = " ".join(parts[:-1])
        new = self._emit(text, complete=True)
        if not self.sent:
            self.sent.append(FALLBACK_REPLY)
            return [FALLBACK_REPLY]
        if self.sent == [FALLBACK_REPLY] and not new and clean_reply(text) != FALLBACK_REPLY:
            return []
        return new

    def _emit(self, text: str, complete: bool) -> list[str]:
        if self.full or not text.strip():
            return []
        cleaned = clean_reply(text)
        if cleaned == FALLBACK_REPLY:
            return []
        sentences = [s for s in _BOUNDARY.split(cleaned) if s.strip()]
        new = sentences[len(self.sent):]
        self.sent += new
        n_raw = len([s for s in _BOUNDARY.split(text.strip()) if s.strip()])
        if len(self.sent) >= MAX_SENTENCES or (not complete and len(sentences) < n_raw):
            self.full = True  # the sentence or word budget is spent
        return new

    @property
    def reply(self) -> str:
        return " ".join(self.sent)


class _Failed:
    """A stage's exception on its way to the consuming thread."""

    def __init__(self, exc: BaseException):
        self.exc = exc


_DONE = object()


def run_stage(pool: ThreadPoolExecutor, work: Callable[[Callable[[object], None]], None],
              out: queue.Queue) -> Future:  # fmt: skip
    """Run `work(put)` on one of the session's stage threads; its end (or error) goes down `out`.

    The threads live as long as the session: a new thread per stage and turn made the C
    allocator hand out fresh arenas and the memory grew turn after turn.
    """

    def run() -> None:
        try:
            work(out.put)
            out.put(_DONE)
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread, re-raised there
            out.put(_Failed(exc))

    return pool.submit(run)


def timed(items: Iterator, busy: dict, key: str) -> Iterator:
    """The items of an iterator, adding the time spent producing each to busy[key]."""
    while True:
        t0 = time.perf_counter()
        item = next(items, _END)
        busy[key] += time.perf_counter() - t0
        if item is _END:
            return
        yield item


_END = object()


def stage_items(q: queue.Queue, stop: threading.Event,
                on_wait: Callable[[], None] | None = None,
                poll_s: float = POLL_S) -> Iterator[object]:  # fmt: skip
    """Items of a stage queue until its end; re-raises a stage's exception. `on_wait` runs
    whenever nothing came for `poll_s`."""
    while True:
        try:
            item = q.get(timeout=poll_s)
        except queue.Empty:
            if stop.is_set():
                return
            if on_wait is not None:
                on_wait()
            continue
        if item is _DONE:
            return
        if isinstance(item, _Failed):
            raise item.exc
        yield item
