"""Audio features: motion-aligned shapes, onsets, beats, pitch, normalizer and word prominence."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from control.errors import UserError
from gesture import audio_features as A

SR = A.SAMPLE_RATE


def click_track(
    times: np.ndarray, duration: float, sr: int = SR, noise: float = 1e-3
) -> np.ndarray:
    y = np.random.default_rng(1).normal(0.0, noise, int(duration * sr)).astype(np.float32)
    width = int(0.004 * sr)
    for t in times:
        i = round(t * sr)
        y[i : i + width] += 0.8 * np.hanning(width).astype(np.float32)
    return y


def tone(freq: float, duration: float, amp: float, sr: int = SR) -> np.ndarray:
    t = np.arange(int(duration * sr)) / sr
    harmonics = sum(np.sin(2 * np.pi * freq * k * t) / k for k in range(1, 6))
    return (amp * harmonics / 2.3).astype(np.float32)


def test_layout_is_documented_and_contiguous() -> None:
    assert A.FEATURE_DIM == sum(d for _, d in A.FEATURE_LAYOUT) == 440
    # The first 437 columns are the paper's set (MFCC, deltas, chroma, onset, tempogram).
    assert A.FEATURE_SLICES["tempogram"].stop == 437
    stops = [0] + [A.FEATURE_SLICES[n].stop for n, _ in A.FEATURE_LAYOUT]
    assert [A.FEATURE_SLICES[n].start for n, _ in A.FEATURE_LAYOUT] == stops[:-1]
    assert A.HOP * A.FPS == A.SAMPLE_RATE


@pytest.mark.parametrize("frames", [1, 2, 51, 137, 500])
def test_frame_count_matches_motion_frames(frames: int) -> None:
    from control.motion import REFERENCE_FPS

    assert A.FPS == REFERENCE_FPS
    duration = (frames - 1) / REFERENCE_FPS  # G1Motion.duration of a T-frame motion
    assert A.num_frames(duration) == frames
    assert A.num_frames(duration + 0.5 / A.FPS) == frames  # frame k covers [k/50, (k+1)/50)


@pytest.mark.slow
@pytest.mark.parametrize("seconds", [0.01, 0.5, 1.37, 3.0])
def test_feature_matrix_shape(seconds: float) -> None:
    y = tone(140.0, seconds, 0.3)
    f = A.extract(y, SR)
    n = A.num_frames(len(y) / SR)
    assert f.features.shape == (n, A.FEATURE_DIM) and f.features.dtype == np.float32
    assert np.isfinite(f.features).all()
    for arr in (f.f0, f.voiced, f.rms, f.onset_env):
        assert arr.shape == (n,)
    assert f.column("mfcc").shape == (n, A.N_MFCC)
    assert np.allclose(f.times[:3], [0.0, 0.02, 0.04][:n])


@pytest.mark.slow
def test_any_rate_and_channels_give_the_same_frames() -> None:
    y = click_track(np.array([0.4, 1.1]), 1.6)
    base = A.extract(y, SR)
    import librosa

    y44 = librosa.resample(y, orig_sr=SR, target_sr=44100)
    stereo = A.extract(np.stack([y44, y44]), 44100)
    y16 = librosa.resample(y, orig_sr=SR, target_sr=16000)
    mono16 = A.extract(y16, 16000)
    assert stereo.num_frames == mono16.num_frames == base.num_frames
    for other in (stereo, mono16):
        assert np.abs(other.onset_times[:, None] - np.array([0.4, 1.1])).min(axis=0).max() < 0.02


@pytest.mark.slow
def test_click_onsets_within_20_ms() -> None:
    clicks = np.array([0.3, 0.71, 1.05, 1.5, 1.93, 2.4, 2.77])
    f = A.extract(click_track(clicks, 3.2), SR)
    dist = np.abs(f.onset_times[:, None] - clicks[None, :])
    assert dist.min(axis=0).max() < 0.020  # every click found
    assert dist.min(axis=1).max() < 0.020  # and nothing else
    # The 50 fps onset envelope peaks on the frame of each click.
    for c in clicks:
        k = A.time_to_frame(c)
        assert f.onset_env[max(0, k - 1) : k + 2].max() == pytest.approx(
            f.onset_env[max(0, k - 3) : k + 4].max()
        )


@pytest.mark.slow
def test_beats_of_a_steady_click_track() -> None:
    clicks = np.arange(0.5, 6.0, 0.5)  # 120 bpm
    f = A.extract(click_track(clicks, 6.5, noise=0.0), SR)
    assert f.tempo == pytest.approx(120.0, rel=0.05)
    assert len(f.beat_times) >= len(clicks) - 2
    assert np.abs(f.beat_times[:, None] - clicks[None, :]).min(axis=1).max() < 0.03


@pytest.mark.slow  # several seconds: the full suite runs it
def test_pitch_of_a_tone_and_silence() -> None:
    y = np.concatenate([np.zeros(SR // 2, np.float32), tone(150.0, 1.0, 0.4)])
    f = A.extract(y, SR)
    t = f.times
    voiced_part = (t > 0.6) & (t < 1.4)
    assert f.voiced[voiced_part].mean() > 0.9
    assert np.nanmedian(f.f0[voiced_part]) == pytest.approx(150.0, rel=0.03)
    assert not f.voiced[t < 0.4].any()
    assert np.isnan(f.f0[t < 0.4]).all()
    log_f0 = f.column("log_f0")[:, 0]
    assert np.isfinite(log_f0).all()
    assert log_f0[voiced_part].mean() == pytest.approx(np.log2(150.0 / A.F0_REF), abs=0.05)


def test_normalizer_fit_save_load(tmp_path: Path) -> None:
    mats = [A.extract(tone(f, 0.8, 0.3), SR).features for f in (110.0, 180.0)]
    norm = A.FeatureNormalizer.fit(mats)
    z = norm.transform(np.concatenate(mats))
    assert np.abs(z.mean(axis=0)).max() < 1e-3
    varying = norm.std > 1e-3
    assert np.allclose(z[:, varying].std(axis=0), 1.0, atol=1e-2)
    path = norm.save(tmp_path / "norm.npz")
    again = A.FeatureNormalizer.load(path)
    assert np.array_equal(again.mean, norm.mean) and again.count == norm.count
    assert np.allclose(again.inverse(again.transform(mats[0])), mats[0], atol=1e-3)
    bad = tmp_path / "bad.npz"
    np.savez(bad, mean=norm.mean, std=norm.std, count=1,
             layout_names=np.array(["mfcc"]), layout_dims=np.array([20]))  # fmt: skip
    with pytest.raises(A.AudioFeatureError, match="another feature layout"):
        A.FeatureNormalizer.load(bad)
    with pytest.raises(A.AudioFeatureError, match="must be"):
        A.FeatureNormalizer.fit([np.zeros((5, 3))])


def test_features_save_load(tmp_path: Path) -> None:
    f = A.extract(click_track(np.array([0.2, 0.6]), 1.0), SR)
    again = A.AudioFeatures.load(f.save(tmp_path / "f.npz"))
    assert np.array_equal(again.features, f.features)
    assert np.array_equal(again.onset_times, f.onset_times)
    assert again.duration == f.duration and again.fps == A.FPS


def test_audio_file_errors(tmp_path: Path) -> None:
    with pytest.raises(A.AudioFeatureError, match="not found") as info:
        A.load_wav(tmp_path / "missing.wav")
    assert isinstance(info.value, UserError)
    junk = tmp_path / "junk.wav"
    junk.write_text("this is not audio")
    with pytest.raises(A.AudioFeatureError, match="cannot read"):
        A.load_wav(junk)
    with pytest.raises(A.AudioFeatureError, match="no samples"):
        A.extract(np.zeros(0, np.float32), SR)


def test_wav_file_round_trip(tmp_path: Path) -> None:
    import soundfile

    y = tone(200.0, 0.7, 0.3)
    path = tmp_path / "t.wav"
    soundfile.write(path, np.repeat(y, 2), 44100)  # another rate: resampled on load
    f = A.extract_file(path)
    assert f.num_frames == A.num_frames(len(y) / SR)


@dataclass
class _W:
    text: str
    start: float
    end: float


def test_prominence_picks_the_loud_high_word() -> None:
    quiet = [tone(110.0, 0.3, 0.15) for _ in range(4)]
    gap = np.zeros(int(0.1 * SR), np.float32)
    loud = tone(170.0, 0.3, 0.6)
    parts = [quiet[0], gap, quiet[1], gap, loud, gap, quiet[2], gap, quiet[3]]
    y = np.concatenate(parts)
    words = [_W(f"w{k}", 0.4 * k, 0.4 * k + 0.3) for k in range(5)]
    f = A.extract(y, SR)
    scores = A.word_prominence(f, words)
    best = max(scores, key=lambda p: p.score)
    assert best.text == "w2" and best.prominent
    assert 0.8 <= best.peak_time <= 1.1
    assert best.pitch_st == pytest.approx(12 * np.log2(170 / 110), abs=1.0)
    assert sum(p.prominent for p in scores) == 1
    assert all(0.0 <= p.score <= 1.0 for p in scores)
    assert A.word_prominence(f, []) == []
