"""Audio features for the gesture models, one row per motion frame.

Frame k describes the audio around time k / FPS (FPS = 50, the G1Motion reference rate): STFT
frames are centred, so row k of a feature matrix lines up with frame k of a 50 fps motion. A
clip of `d` seconds has `num_frames(d) = floor(d * 50) + 1` rows, the frame count a G1Motion of
the same duration has (`G1Motion.duration = (T - 1) / fps`).

Any audio is first mixed to mono and resampled to SAMPLE_RATE (22050 Hz, piper's rate), where
one motion frame is exactly HOP = 441 samples.

Feature layout (FEATURE_LAYOUT, FEATURE_DIM = 440 columns, in this order):
  mfcc 20, mfcc_delta 20, chroma 12, onset_strength 1, tempogram 384 — the 437-dim set of the
  Semantic Gesticulator paper — then rms_db 1, log_f0 1, voiced 1 for prosody.

Pitch: librosa.yin at 50 fps gives F0 (about 4 ms per second of audio here, numba warm). yin
names a period for every frame, so a frame counts as voiced when the signal correlates with
itself one period later (r > 0.7) and is within 45 dB of the loudest frame. Measured on piper
speech, pyin costs 100 ms per second of audio at 50 fps (60 at 25 fps) and a coarser pitch grid
(resolution 0.5-1 semitone) loses its voicing altogether; the correlation test agrees with
pyin's voicing on about 80 % of frames at a fraction of the cost.
Frames more than OCTAVE_FOLD (1.8x) off the clip's median F0 are folded back by an octave
(yin's typical error). `log_f0` is log2(F0 / 100 Hz), interpolated through unvoiced frames;
`f0` keeps NaN there.

Onset times come from a finer onset envelope (150 fps, 3 per motion frame), so they are good to
a few milliseconds; the 50 fps `onset_strength` column is that envelope max-pooled per frame.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from control.errors import UserError

SAMPLE_RATE = 22050
FPS = 50.0
HOP = 441  # SAMPLE_RATE / FPS samples per motion frame
N_FFT = 1024  # 46 ms window: speech-scale spectra
N_MELS = 64
FMAX = 8000.0
N_MFCC = 20
N_CHROMA = 12
TEMPOGRAM_BINS = 384  # autocorrelation lags of the onset envelope, 7.68 s at 50 fps
FINE_HOP = HOP // 3  # 147 samples, 150 fps onset envelope
FINE_N_FFT = 512
ONSET_WAIT_FRAMES = 7  # fine frames (about 50 ms)
F0_MIN = 60.0
F0_MAX = 500.0
F0_REF = 100.0
VOICING_CORR = 0.7
OCTAVE_FOLD = 1.8
SILENCE_DB = -60.0

FEATURE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("mfcc", N_MFCC),
    ("mfcc_delta", N_MFCC),
    ("chroma", N_CHROMA),
    ("onset_strength", 1),
    ("tempogram", TEMPOGRAM_BINS),
    ("rms_db", 1),
    ("log_f0", 1),
    ("voiced", 1),
)
FEATURE_DIM = sum(dim for _, dim in FEATURE_LAYOUT)


def _slices() -> dict[str, slice]:
    out, start = {}, 0
    for name, dim in FEATURE_LAYOUT:
        out[name] = slice(start, start + dim)
        start += dim
    return out


FEATURE_SLICES: dict[str, slice] = _slices()


class AudioFeatureError(UserError):
    """An audio or feature file that cannot be used; the message names it."""


def num_frames(duration: float) -> int:
    """Motion-aligned frame count for `duration` seconds: floor(duration * FPS) + 1."""
    if duration < 0:
        raise ValueError(f"duration must be >= 0, got {duration}")
    return int(np.floor(duration * FPS + 1e-6)) + 1


def frame_times(n: int) -> np.ndarray:
    return np.arange(n) / FPS


def time_to_frame(t: float, n: int | None = None) -> int:
    k = round(t * FPS)
    return max(0, k if n is None else min(n - 1, k))


# ----------------------------------------------------------------------------- loading


def load_wav(path: str | Path) -> np.ndarray:
    """Mono float32 audio at SAMPLE_RATE from any file soundfile reads (WAV, FLAC, OGG, MP3)."""
    import soundfile

    path = Path(path)
    if not path.is_file():
        raise AudioFeatureError(f"audio file not found: {path}")
    try:
        audio, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except Exception as exc:  # soundfile.LibsndfileError and friends: not an audio file
        raise AudioFeatureError(f"cannot read audio file {path}: {exc}") from exc
    if audio.size == 0:
        raise AudioFeatureError(f"audio file {path} has no samples")
    return to_feature_rate(audio.T, rate)


def to_feature_rate(audio: np.ndarray, sample_rate: int) -> np.ndarray:
    """Mono float32 at SAMPLE_RATE; channels may be on either axis of a 2-D array."""
    import librosa

    y = np.asarray(audio, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=0 if y.shape[0] < y.shape[1] else 1)
    if y.ndim != 1:
        raise AudioFeatureError(f"audio must be 1-D or 2-D, got shape {y.shape}")
    if int(sample_rate) != SAMPLE_RATE:
        y = librosa.resample(y, orig_sr=int(sample_rate), target_sr=SAMPLE_RATE)
    return y.astype(np.float32)


# ----------------------------------------------------------------------------- features


@dataclass
class AudioFeatures:
    """Raw (unnormalized) features of one clip plus the signals they were built from."""

    features: np.ndarray  # (T, FEATURE_DIM) float32
    f0: np.ndarray  # (T,) Hz, NaN where unvoiced
    voiced: np.ndarray  # (T,) bool
    rms: np.ndarray  # (T,) linear RMS amplitude
    onset_env: np.ndarray  # (T,) onset strength
    onset_times: np.ndarray  # seconds
    beat_times: np.ndarray  # seconds
    tempo: float  # beats per minute from the beat tracker
    duration: float
    fps: float = FPS
    sample_rate: int = SAMPLE_RATE

    @property
    def num_frames(self) -> int:
        return int(self.features.shape[0])

    @property
    def times(self) -> np.ndarray:
        return frame_times(self.num_frames)

    @property
    def rms_db(self) -> np.ndarray:
        return self.features[:, FEATURE_SLICES["rms_db"]][:, 0]

    def column(self, name: str) -> np.ndarray:
        if name not in FEATURE_SLICES:
            raise KeyError(f"unknown feature {name!r}; layout: {[n for n, _ in FEATURE_LAYOUT]}")
        return self.features[:, FEATURE_SLICES[name]]

    def save(self, path: str | Path, words: Sequence[WordProminence] = ()) -> Path:
        """Write .npz; with `words`, their spans, scores and peak times are stored as word_*."""
        path = Path(path)
        extra = {}
        if words:
            extra = {
                "word_text": np.array([w.text for w in words]),
                "word_start": np.array([w.start for w in words]),
                "word_end": np.array([w.end for w in words]),
                "word_score": np.array([w.score for w in words]),
                "word_peak_time": np.array([w.peak_time for w in words]),
            }
        np.savez_compressed(
            path,
            **extra,
            features=self.features.astype(np.float32),
            f0=self.f0.astype(np.float32),
            voiced=self.voiced,
            rms=self.rms.astype(np.float32),
            onset_env=self.onset_env.astype(np.float32),
            onset_times=self.onset_times,
            beat_times=self.beat_times,
            tempo=np.float64(self.tempo),
            duration=np.float64(self.duration),
            fps=np.float64(self.fps),
            sample_rate=np.int64(self.sample_rate),
            layout_names=np.array([n for n, _ in FEATURE_LAYOUT]),
            layout_dims=np.array([d for _, d in FEATURE_LAYOUT]),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> AudioFeatures:
        path = Path(path)
        if not path.is_file():
            raise AudioFeatureError(f"feature file not found: {path}")
        try:
            with np.load(path) as z:
                _check_layout(z, path)
                return cls(
                    features=z["features"],
                    f0=z["f0"],
                    voiced=z["voiced"].astype(bool),
                    rms=z["rms"],
                    onset_env=z["onset_env"],
                    onset_times=z["onset_times"],
                    beat_times=z["beat_times"],
                    tempo=float(z["tempo"]),
                    duration=float(z["duration"]),
                    fps=float(z["fps"]),
                    sample_rate=int(z["sample_rate"]),
                )
        except (KeyError, ValueError, OSError) as exc:
            raise AudioFeatureError(f"{path} is not an audio feature file: {exc}") from exc


def _check_layout(z, path: Path) -> None:
    names = tuple(str(n) for n in z["layout_names"])
    dims = tuple(int(d) for d in z["layout_dims"])
    if tuple(zip(names, dims)) != FEATURE_LAYOUT:
        raise AudioFeatureError(
            f"{path} was made with another feature layout {list(zip(names, dims))}; recompute it"
        )


def _fit_frames(x: np.ndarray, n: int) -> np.ndarray:
    """Trim or edge-pad the last axis to n frames."""
    if x.shape[-1] >= n:
        return x[..., :n]
    pad = [(0, 0)] * (x.ndim - 1) + [(0, n - x.shape[-1])]
    return np.pad(x, pad, mode="edge" if x.shape[-1] else "constant")


def _pitch(y: np.ndarray, rms_db: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """F0 from yin; a frame is voiced when it repeats itself at that period (and is not quiet)."""
    import librosa

    f0 = librosa.yin(
        y, fmin=F0_MIN, fmax=F0_MAX, sr=SAMPLE_RATE, frame_length=N_FFT, hop_length=HOP
    )
    f0 = _fit_frames(f0, n)
    # Normalized correlation of a 512-sample window centred on the frame with itself one period
    # later. yin always returns some period; this says whether the signal really is periodic.
    win = N_FFT // 2
    period = np.round(SAMPLE_RATE / f0).astype(int)
    padded = np.pad(y, (win, win + int(period.max()) + N_FFT))
    first = np.arange(n)[:, None] * HOP + np.arange(win)[None, :] + win // 2
    a = padded[first]
    b = padded[first + period[:, None]]
    corr = (a * b).sum(axis=1) / np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1) + 1e-12)
    voiced = corr > VOICING_CORR
    voiced &= rms_db > (rms_db.max() - 45.0)
    voiced &= (f0 > F0_MIN * 1.01) & (f0 < F0_MAX * 0.99)
    f0 = np.where(voiced, f0, np.nan)
    if voiced.any():
        # yin's octave errors: fold frames far from the clip's median back by octaves.
        median = np.nanmedian(f0)
        for _ in range(2):
            f0 = np.where(f0 > OCTAVE_FOLD * median, f0 / 2.0, f0)
            f0 = np.where(f0 < median / OCTAVE_FOLD, f0 * 2.0, f0)
    return f0.astype(np.float32), voiced


def _interp_log_f0(f0: np.ndarray, voiced: np.ndarray) -> np.ndarray:
    if not voiced.any():
        return np.zeros(len(f0), dtype=np.float32)
    idx = np.flatnonzero(voiced)
    logf = np.log2(f0[idx] / F0_REF)
    return np.interp(np.arange(len(f0)), idx, logf).astype(np.float32)


BEAT_TIGHTNESS = 100.0


def track_beats(onset_env: np.ndarray, fps: float = FPS) -> tuple[float, np.ndarray]:
    """Tempo (bpm) and beat times by dynamic programming over the onset envelope (Ellis 2007).

    Written here rather than calling librosa.beat.beat_track: that one compiles numba code
    without a cache, about 13 s at the start of every process on a two-core CPU.
    """
    import librosa

    env = np.asarray(onset_env, dtype=np.float64)
    if env.size < 4 or env.max() <= 0:
        return 0.0, np.zeros(0)
    tempo = float(
        np.atleast_1d(
            librosa.feature.tempo(
                onset_envelope=env, sr=SAMPLE_RATE, hop_length=int(SAMPLE_RATE / fps)
            )
        )[0]
    )
    if not np.isfinite(tempo) or tempo <= 0:
        return 0.0, np.zeros(0)
    period = 60.0 * fps / tempo
    # Smooth the envelope with a Gaussian narrow against the beat period, then normalize.
    half = max(1, round(period))
    k = np.arange(-half, half + 1)
    window = np.exp(-0.5 * (k * 32.0 / period) ** 2)
    local = np.convolve(env / (env.std() + 1e-12), window, mode="same")
    lags = np.arange(max(1, round(period / 2)), round(2 * period) + 1)
    penalty = -BEAT_TIGHTNESS * np.log(lags / period) ** 2
    n = len(local)
    score = local.copy()
    back = np.full(n, -1)
    for t in range(n):
        prev = t - lags
        ok = prev >= 0
        if not ok.any():
            continue
        cand = score[prev[ok]] + penalty[ok]
        best = int(np.argmax(cand))
        if cand[best] > 0:
            score[t] = local[t] + cand[best]
            back[t] = prev[ok][best]
    # End on the best-scoring frame of the last period, then follow the links back.
    tail = max(0, n - int(np.ceil(period)))
    t = tail + int(np.argmax(score[tail:]))
    beats = []
    while t >= 0:
        beats.append(t)
        t = back[t]
    beats = np.array(beats[::-1])
    # Drop weak beats at the edges (silence before and after the speech).
    strong = local[beats] > 0.5 * np.sqrt(np.mean(local[beats] ** 2))
    if strong.any():
        first, last = np.flatnonzero(strong)[[0, -1]]
        beats = beats[first : last + 1]
    return tempo, beats / fps


def extract(audio: np.ndarray, sample_rate: int = SAMPLE_RATE) -> AudioFeatures:
    """Compute the feature matrix and prosody signals of one clip (any sample rate)."""
    import librosa

    y = to_feature_rate(audio, sample_rate)
    if y.size == 0:
        raise AudioFeatureError("audio has no samples")
    if not np.all(np.isfinite(y)):
        raise AudioFeatureError("audio contains NaN or infinite samples")
    duration = len(y) / SAMPLE_RATE
    n = num_frames(duration)
    # Very short clips: pad so every analysis window fits, then cut back to n frames.
    y_an = np.pad(y, (0, max(0, 2 * N_FFT * 2 - len(y))))

    spec = np.abs(librosa.stft(y_an, n_fft=N_FFT, hop_length=HOP, center=True)) ** 2
    mel = librosa.feature.melspectrogram(S=spec, sr=SAMPLE_RATE, n_mels=N_MELS, fmax=FMAX)
    mel_db = librosa.power_to_db(mel, ref=1.0, amin=1e-10, top_db=None)
    mfcc = librosa.feature.mfcc(S=mel_db, n_mfcc=N_MFCC)
    mfcc_delta = librosa.feature.delta(mfcc, width=9, mode="nearest")
    chroma = librosa.feature.chroma_stft(
        S=spec,
        sr=SAMPLE_RATE,
        n_chroma=N_CHROMA,
        tuning=0.0,  # speech: no tuning estimate
    )
    rms = librosa.feature.rms(S=np.sqrt(spec), frame_length=N_FFT)[0]

    fine_spec = librosa.feature.melspectrogram(
        y=y_an, sr=SAMPLE_RATE, n_fft=FINE_N_FFT, hop_length=FINE_HOP, n_mels=N_MELS, fmax=FMAX
    )
    fine_env = librosa.onset.onset_strength(
        # Relative to the loudest bin with a 50 dB floor: background hiss makes no onsets.
        S=librosa.power_to_db(fine_spec, ref=np.max, amin=1e-10, top_db=50.0),
        sr=SAMPLE_RATE,
        n_fft=FINE_N_FFT,
        hop_length=FINE_HOP,
        center=True,
    )
    n_fine = len(y) // FINE_HOP + 1
    fine_env = _fit_frames(fine_env, n_fine)
    # Motion frame k is centred on fine frame 3k; pool fine frames 3k-1 .. 3k+1.
    padded = np.pad(fine_env, (1, 3 * n + 2 - len(fine_env)))
    onset_env = padded[: 3 * n].reshape(n, 3).max(axis=1)
    onset_times = librosa.onset.onset_detect(
        onset_envelope=fine_env,
        sr=SAMPLE_RATE,
        hop_length=FINE_HOP,
        units="time",
        wait=ONSET_WAIT_FRAMES,  # one onset per 50 ms at most: syllables, not ripples
    )

    tempogram = librosa.feature.tempogram(
        onset_envelope=onset_env, sr=SAMPLE_RATE, hop_length=HOP, win_length=TEMPOGRAM_BINS
    )
    tempo, beats = track_beats(onset_env)

    mats = [_fit_frames(m, n) for m in (mfcc, mfcc_delta, chroma)]
    rms = _fit_frames(rms, n)
    rms_db = 20.0 * np.log10(np.maximum(rms, 10 ** (SILENCE_DB / 20.0)))
    f0, voiced = _pitch(y_an, rms_db, n)
    columns = mats + [
        onset_env[None, :],
        _fit_frames(tempogram, n),
        rms_db[None, :],
        _interp_log_f0(f0, voiced)[None, :],
        voiced[None, :].astype(np.float32),
    ]
    features = np.concatenate(columns, axis=0).T.astype(np.float32)
    assert features.shape == (n, FEATURE_DIM)
    return AudioFeatures(
        features=features,
        f0=f0,
        voiced=voiced,
        rms=rms.astype(np.float32),
        onset_env=onset_env.astype(np.float32),
        onset_times=np.asarray(onset_times, dtype=np.float64),
        beat_times=np.asarray(beats, dtype=np.float64),
        tempo=float(np.atleast_1d(tempo)[0]),
        duration=duration,
    )


def extract_file(path: str | Path) -> AudioFeatures:
    return extract(load_wav(path), SAMPLE_RATE)


def warm_numba_cache() -> None:
    """Compile librosa's cached numba kernels (onset peak picking, tempo) in this process.

    Call it before starting worker processes that extract features: then they all load the
    kernels from librosa's on-disk cache. Two fresh workers compiling them at the same moment
    left a corrupted cache here that made every later process segfault in onset_detect.
    """
    t = np.arange(2 * SAMPLE_RATE) / SAMPLE_RATE
    clicks = (np.sin(2 * np.pi * 220 * t) * (np.sin(2 * np.pi * 3 * t) > 0.9)).astype(np.float32)
    extract(clicks, SAMPLE_RATE)


# ----------------------------------------------------------------------------- normalizer


@dataclass
class FeatureNormalizer:
    """Per-column mean/std fitted on a training set; saved as .npz with the layout it fits."""

    mean: np.ndarray
    std: np.ndarray
    count: int

    MIN_STD = 1e-4  # constant columns (e.g. voiced in a silent set) pass through, not blow up

    @classmethod
    def fit(cls, matrices: Iterable[np.ndarray]) -> FeatureNormalizer:
        total = np.zeros(FEATURE_DIM)
        total_sq = np.zeros(FEATURE_DIM)
        count = 0
        for m in matrices:
            m = np.asarray(m, dtype=np.float64)
            if m.ndim != 2 or m.shape[1] != FEATURE_DIM:
                raise AudioFeatureError(
                    f"feature matrix must be (frames, {FEATURE_DIM}), got {m.shape}"
                )
            total += m.sum(axis=0)
            total_sq += (m**2).sum(axis=0)
            count += m.shape[0]
        if count == 0:
            raise AudioFeatureError("cannot fit a normalizer on no frames")
        mean = total / count
        var = np.maximum(total_sq / count - mean**2, 0.0)
        std = np.maximum(np.sqrt(var), cls.MIN_STD)
        return cls(mean.astype(np.float32), std.astype(np.float32), count)

    def transform(self, features: np.ndarray) -> np.ndarray:
        return ((np.asarray(features) - self.mean) / self.std).astype(np.float32)

    def inverse(self, features: np.ndarray) -> np.ndarray:
        return (np.asarray(features) * self.std + self.mean).astype(np.float32)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        np.savez(
            path,
            mean=self.mean,
            std=self.std,
            count=np.int64(self.count),
            layout_names=np.array([n for n, _ in FEATURE_LAYOUT]),
            layout_dims=np.array([d for _, d in FEATURE_LAYOUT]),
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> FeatureNormalizer:
        path = Path(path)
        if not path.is_file():
            raise AudioFeatureError(f"normalizer file not found: {path}")
        try:
            with np.load(path) as z:
                _check_layout(z, path)
                return cls(z["mean"], z["std"], int(z["count"]))
        except (KeyError, ValueError, OSError) as exc:
            raise AudioFeatureError(f"{path} is not a feature normalizer: {exc}") from exc


# ----------------------------------------------------------------------------- prominence


class TimedWord(Protocol):
    text: str
    start: float
    end: float


@dataclass(frozen=True)
class WordProminence:
    """How much a word stands out (0..1) and the time of its energy/pitch peak.

    `peak_time` is where a gesture stroke should land; it is the word's `stress_time` (stressed
    vowel from the TTS) when the word has one, moved to the strongest frame within 60 ms of it.
    """

    text: str
    start: float
    end: float
    score: float
    peak_time: float
    energy_db: float
    pitch_st: float  # semitones above the clip's median F0; NaN when the word is unvoiced
    prominent: bool


PROMINENT_SCORE = 0.6
# Weights of the per-word z-scores (energy peak, pitch peak, duration) and of lexical stress;
# hand-set so stressed content words with a pitch accent come out on top.
W_ENERGY = 0.4
W_PITCH = 0.4
W_DURATION = 0.2
LEXICAL_BONUS = {2: 0.3, 1: 0.0, 0: -0.6}


def _zscore(x: np.ndarray) -> np.ndarray:
    ok = np.isfinite(x)
    if ok.sum() < 2:
        return np.where(ok, 0.0, np.nan)
    sd = np.nanstd(x[ok])
    return (x - np.nanmean(x[ok])) / (sd if sd > 1e-9 else 1.0)


def prominence_contour(feats: AudioFeatures) -> np.ndarray:
    """Frame-level prominence: z-scored loudness plus z-scored pitch (pitch 0 where unvoiced)."""
    rms_db = feats.rms_db.astype(np.float64)
    loud = rms_db > rms_db.max() - 40.0
    energy = np.where(loud, rms_db, np.nan)
    ze = np.nan_to_num(_zscore(energy), nan=-2.0)
    semis = 12.0 * np.log2(feats.f0.astype(np.float64) / F0_REF)
    zp = np.nan_to_num(_zscore(semis), nan=0.0)
    return 0.5 * ze + 0.5 * zp


def word_prominence(feats: AudioFeatures, words: Sequence[TimedWord]) -> list[WordProminence]:
    """Score words against the other words of the clip: energy peak, pitch peak, duration.

    The weighted z-scores (plus a lexical-stress term for words with a `stress` level) pass a
    logistic, so 0.5 is an average word; `prominent` marks scores >= PROMINENT_SCORE.
    """
    if not words:
        return []
    n = feats.num_frames
    rms_db = feats.rms_db.astype(np.float64)
    f0 = feats.f0.astype(np.float64)
    voiced_f0 = f0[np.isfinite(f0)]
    median = float(np.median(voiced_f0)) if voiced_f0.size else float("nan")
    contour = prominence_contour(feats)
    energies, pitches, peaks = [], [], []
    for w in words:
        a = time_to_frame(w.start, n)
        b = max(a + 1, min(n, int(np.ceil(w.end * feats.fps)) + 1))
        energies.append(float(rms_db[a:b].max()))
        seg = f0[a:b]
        seg = seg[np.isfinite(seg)]
        pitches.append(
            float(12.0 * np.log2(seg.max() / median)) if seg.size and median > 0 else np.nan
        )
        stress = getattr(w, "stress_time", None)
        if stress is not None and np.isfinite(stress):
            c = time_to_frame(float(stress), n)
            lo, hi = max(a, c - 3), min(b, c + 4)
            if hi <= lo:
                lo, hi = a, b
        else:
            lo, hi = a, b
        peaks.append((lo + int(np.argmax(contour[lo:hi]))) / feats.fps)
    ze = np.nan_to_num(_zscore(np.array(energies)), nan=0.0)
    pitch_arr = np.array(pitches)
    zp = _zscore(pitch_arr)
    zp = np.where(np.isfinite(zp), zp, np.nanmin(zp) if np.isfinite(zp).any() else 0.0)
    zd = np.nan_to_num(_zscore(np.array([w.end - w.start for w in words], dtype=float)), nan=0.0)
    raw = W_ENERGY * ze + W_PITCH * zp + W_DURATION * zd
    # Lexical stress from the TTS, when the words carry it: function words rarely take a stroke.
    levels = [getattr(w, "stress", None) for w in words]
    if all(level is not None for level in levels):
        raw = raw + np.array([LEXICAL_BONUS.get(int(level), 0.0) for level in levels])
    scores = 1.0 / (1.0 + np.exp(-1.5 * raw)) if len(words) > 1 else np.full(1, 0.5)
    return [
        WordProminence(
            text=w.text,
            start=float(w.start),
            end=float(w.end),
            score=float(s),
            peak_time=float(min(max(p, w.start), max(w.start, w.end))),
            energy_db=e,
            pitch_st=p_st,
            prominent=bool(s >= PROMINENT_SCORE),
        )
        for w, s, p, e, p_st in zip(words, scores, peaks, energies, pitches)
    ]
