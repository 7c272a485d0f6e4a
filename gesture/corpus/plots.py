"""Pictures of a corpus: one training window of a take, as `g1talk data stats --plot` draws it.

`plot_window` writes a PNG of three panels over one window: the audio (loudness and onset
strength), the words (prominence at their peak times, accents, semantic gestures as spans) and
the arms (shoulder and elbow angles with the arm speed and its stroke peaks). Without a start
time it picks the window with the most gesture events (or accents). matplotlib is imported
only when a picture is drawn.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.joints import JOINT_INDEX
from gesture.audio_features import FEATURE_SLICES
from gesture.corpus.dataset import Corpus, CorpusError, arm_speed, stroke_peaks


class PlotError(CorpusError):
    """A window that cannot be drawn (no such folder, a start past the take's end)."""


def plot_window(corpus: Corpus, out: str | Path, take_id: str | None = None,
                start: float | None = None) -> Path:  # fmt: skip
    """One training window: audio envelope, word prominence and gestures, arm joint curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    if not out.parent.expanduser().resolve().is_dir():
        raise PlotError(f"plot {out}: folder {out.parent} does not exist")
    ids = corpus.take_ids("test") or corpus.take_ids()
    take_id = take_id or ids[0]
    take = corpus.take(take_id)
    fps, n = corpus.fps, take.motion.num_frames
    length = min(corpus.window.length, n)
    info = take.info
    if start is None:
        # The window with the most gestures (or accents) in it shows the most.
        marks = [e["time"] for e in info.events] or info.accents
        best, start_f = -1, 0
        for s in range(0, max(1, n - length + 1), max(1, length // 4)):
            count = sum(s / fps <= t < (s + length) / fps for t in marks)
            if count > best:
                best, start_f = count, s
    else:
        start_f = int(round(start * fps))
        if not 0 <= start_f <= n - 2:
            raise PlotError(f"window start {start} s: take {take_id} is {info.duration:.1f} s long")
    stop = min(n, start_f + length)
    t = np.arange(start_f, stop) / fps
    t0, t1 = t[0], t[-1]
    fig, axes = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True, constrained_layout=True)
    # Audio: loudness and onset strength.
    rms = take.audio[start_f:stop, FEATURE_SLICES["rms_db"]][:, 0]
    onset = take.audio[start_f:stop, FEATURE_SLICES["onset_strength"]][:, 0]
    ax = axes[0]
    ax.plot(t, rms, color="tab:blue", label="loudness (dB)")
    ax.set_ylabel("dB")
    ax2 = ax.twinx()
    ax2.fill_between(t, onset, color="tab:gray", alpha=0.3, label="onset strength")
    ax2.set_yticks([])
    ax.set_title(f"{take_id} ({info.split}), {t0:.2f}-{t1:.2f} s")
    ax.legend(loc="upper left", fontsize=8)
    # Words: prominence at their peak times; accents; gestures as spans.
    ax = axes[1]
    for w in info.words:
        if t0 <= w.get("peak_time", w["start"]) <= t1 and "score" in w:
            colour = "tab:red" if w.get("prominent") else "tab:gray"
            ax.vlines(w["peak_time"], 0, w["score"], color=colour, lw=2)
            ax.text(w["peak_time"], w["score"] + 0.03, w["text"], rotation=60, fontsize=7,
                    ha="left", va="bottom")  # fmt: skip
    for a in info.accents:
        if t0 <= a <= t1:
            ax.axvline(a, color="tab:red", alpha=0.25, lw=0.8)
    for e in info.events:
        if e.get("kind") == "semantic" and e["end"] >= t0 and e["start"] <= t1:
            ax.axvspan(max(e["start"], t0), min(e["end"], t1), color="tab:green", alpha=0.15)
            ax.text(max(e["start"], t0), 1.35, e["label"], fontsize=8, color="darkgreen")
    ax.set_ylim(0, 1.5)
    ax.set_ylabel("prominence")
    # Arms: shoulder pitch and elbow of both arms, with the arm speed and its peaks.
    ax = axes[2]
    q = take.motion.joint_pos[start_f:stop]
    for name, style in (("left_shoulder_pitch", "-"), ("left_elbow", "-"),
                        ("right_shoulder_pitch", "--"), ("right_elbow", "--"),
                        ("left_shoulder_roll", ":"), ("right_shoulder_roll", ":")):  # fmt: skip
        ax.plot(t, q[:, JOINT_INDEX[name]], style, lw=1.2, label=name)
    ax.set_ylabel("rad")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper left", fontsize=7, ncol=3)
    ax3 = ax.twinx()
    speed = arm_speed(take.motion.joint_pos, fps)[start_f:stop]
    ax3.plot(t, speed, color="black", alpha=0.35, lw=1, label="arm speed")
    peaks = [p for p in stroke_peaks(take.motion.joint_pos, fps) if t0 <= p <= t1]
    ax3.plot(peaks, np.interp(peaks, t, speed), "v", color="black", alpha=0.6, ms=5)
    ax3.set_ylabel("arm speed (rad/s)")
    for a in info.accents:
        if t0 <= a <= t1:
            ax.axvline(a, color="tab:red", alpha=0.25, lw=0.8)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
