"""Play speech through the sound card when there is one; stay silent (and say so once) if not.

`sounddevice` needs the PortAudio library; without it the import itself raises OSError, and
machines without a sound card (servers, CI) have no output device. Both cases are
detected once per process, reported once through `report` (stderr by default) and turn
playback into a no-op: speaking never crashes for lack of speakers.

`Player` plays chunks as they are queued, on a background thread, so synthesis of the next
phrase overlaps playback of the current one.
"""

from __future__ import annotations

import functools
import queue
import sys
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class OutputDevice:
    available: bool
    name: str  # device name, or why there is none


def _default_report(message: str) -> None:
    print(message, file=sys.stderr)


@functools.lru_cache(maxsize=1)
def output_device() -> OutputDevice:
    """Probe the default output device once per process."""
    try:
        import sounddevice as sd
    except (OSError, ImportError) as exc:  # no PortAudio library, or no package
        return OutputDevice(False, f"sounddevice unavailable ({exc})")
    try:
        info = sd.query_devices(kind="output")
    except Exception as exc:  # PortAudioError / ValueError: no default output device
        return OutputDevice(False, f"no audio output device ({exc})")
    if not info or int(info.get("max_output_channels", 0)) < 1:
        return OutputDevice(False, "no audio output device")
    return OutputDevice(True, str(info.get("name", "default output")))


_reported = False
_report_lock = threading.Lock()


def _report_once(report: Callable[[str], None], message: str) -> None:
    global _reported
    with _report_lock:
        if _reported:
            return
        _reported = True
    report(message)


class Player:
    """Queue audio chunks for playback; `wait()` blocks until everything queued has played.

    With `mute=True`, or when no device exists, every call returns at once and nothing plays;
    `playing` tells which.
    """

    def __init__(self, mute: bool = False, report: Callable[[str], None] = _default_report) -> None:
        self.mute = mute
        self._report = report
        self._queue: queue.Queue[tuple[np.ndarray, int] | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self._error: str | None = None
        self.chunks_played = 0
        self.underruns = 0  # writes after which PortAudio reported an output underflow
        self.device = OutputDevice(False, "muted") if mute else output_device()
        if not mute and not self.device.available:
            _report_once(report, f"audio: {self.device.name}; speech is not played")

    @property
    def playing(self) -> bool:
        return not self.mute and self.device.available and self._error is None

    def play(self, audio: np.ndarray, sample_rate: int) -> bool:
        """Queue one mono chunk; returns False when it will not be heard."""
        if not self.playing:
            return False
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="g1talk-playback", daemon=True)
            self._thread.start()
        self._queue.put((np.asarray(audio, dtype=np.float32).reshape(-1), int(sample_rate)))
        return True

    def play_all(self, chunks: Iterable[tuple[np.ndarray, int]]) -> None:
        for audio, sr in chunks:
            self.play(audio, sr)
        self.wait()

    def wait(self) -> None:
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def _run(self) -> None:
        import sounddevice as sd

        stream = None
        rate = None
        try:
            while True:
                item = self._queue.get()
                if item is None:
                    break
                audio, sr = item
                if stream is None or sr != rate:
                    if stream is not None:
                        stream.stop()
                        stream.close()
                    stream = sd.OutputStream(samplerate=sr, channels=1, dtype="float32")
                    stream.start()
                    rate = sr
                if stream.write(audio[:, None]):
                    self.underruns += 1
                self.chunks_played += 1
        except Exception as exc:  # the device vanished mid-play: report, keep the agent going
            self._error = f"audio playback stopped ({exc})"
            _report_once(self._report, f"audio: {self._error}")
            while self._queue.get() is not None:
                pass
        finally:
            if stream is not None:
                try:
                    stream.stop()
                    stream.close()
                except Exception:  # closing a device that already failed: nothing left to do
                    pass
