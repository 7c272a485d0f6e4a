"""Stopping a long training at a clean point when the user presses Ctrl-C (or sends SIGTERM).

Inside `StopOnSignal`, the first signal only sets `requested`: the training loop finishes the
step it is in, writes its checkpoint and raises `KeyboardInterrupt` itself, so nothing is lost
and a resume starts exactly there. A second signal interrupts at once.
"""

from __future__ import annotations

import signal
import threading


class StopOnSignal:
    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> StopOnSignal:
        # Handlers can only be installed from the main thread; elsewhere this is a no-op.
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    def raise_if_requested(self) -> None:
        """After the caller has saved: turn the request into the interrupt the CLI reports."""
        if self.requested:
            raise KeyboardInterrupt
