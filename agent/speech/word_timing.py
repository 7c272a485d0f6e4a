"""Word timings from piper's phonemes: when each word starts, ends and carries its stress.

Piper's phoneme alignments (samples per phoneme) become `Segment`s in time
(`aligned_segments`). The phonemes of a phrase are grouped into words at the `' '` phoneme;
espeak's stress marks (`ˈ` primary, `ˌ` secondary) stand just before the stressed vowel and give
each word a `stress_time`, the centre of its stressed vowel: the moment a gesture stroke should
hit. espeak sometimes fuses words ("of the" is one group) or splits one ("G" "one"); groups are
then matched to the words by a small dynamic programme over phoneme counts of each word said
alone (`match_words_to_groups`).

Fallback without alignments (a voice whose model has no duration output, `fallback_segments`):
every phoneme of the chunk gets an equal share of the chunk's non-silent span (pauses for inner
punctuation get a larger share, stress marks none), and the same grouping turns that into word
times. These times are approximate (typically within a syllable); `Word.aligned` says which
method produced them.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agent.speech.utterance import Word

STRESS_PRIMARY = "ˈ"
STRESS_SECONDARY = "ˌ"
_BOUNDARY = {" ", "^", "$", "_"}
_PAUSE_PUNCT = set(',;:.!?¡¿—…"()«»“”')
_VOWELS = set("aeiouyæɑɒɐɔəɘɚɛɜɝɞɤɨɪʉʊʌʏøœɶɵɯᵻ")


@dataclass
class Segment:
    """One phoneme (or boundary / pause / stress mark) and its span in seconds."""

    phoneme: str
    start: float
    end: float


def is_sound(p: str) -> bool:
    """True for a phoneme of a word: not a word boundary, not a pause for punctuation."""
    return p not in _BOUNDARY and p not in _PAUSE_PUNCT


def aligned_segments(alignments: Sequence, sample_rate: int) -> list[Segment]:
    """Piper's phoneme alignments (samples per phoneme) as consecutive segments in seconds."""
    segs = []
    pos = 0
    for a in alignments:
        n = int(a.num_samples)
        segs.append(Segment(a.phoneme, pos / sample_rate, (pos + n) / sample_rate))
        pos += n
    return segs


def voiced_span(
    audio: np.ndarray, sample_rate: int, threshold_db: float = -35.0
) -> tuple[float, float]:
    """First and last time the 10 ms RMS is within `threshold_db` of the loudest frame."""
    hop = max(1, sample_rate // 100)
    n = len(audio) // hop
    if n == 0:
        return 0.0, len(audio) / sample_rate
    frames = np.asarray(audio[: n * hop], dtype=np.float64).reshape(n, hop)
    rms = np.sqrt(np.mean(frames**2, axis=1)) + 1e-10
    loud = np.flatnonzero(20 * np.log10(rms / rms.max()) > threshold_db)
    if len(loud) == 0:
        return 0.0, len(audio) / sample_rate
    return loud[0] * hop / sample_rate, min(len(audio), (loud[-1] + 1) * hop) / sample_rate


def fallback_segments(
    phonemes: Sequence[str], audio: np.ndarray, sample_rate: int
) -> list[Segment]:
    """Spread the phonemes over the non-silent span: sounds 1 share, inner pauses 2, marks 0."""
    phonemes = list(phonemes)
    while phonemes and not is_sound(phonemes[-1]):
        phonemes.pop()  # the final pause lies after the voiced span
    start, end = voiced_span(audio, sample_rate)
    weights = []
    for p in phonemes:
        if p in (STRESS_PRIMARY, STRESS_SECONDARY):
            weights.append(0.0)
        elif p in _PAUSE_PUNCT:
            weights.append(2.0)
        elif p in _BOUNDARY:
            weights.append(0.3)
        else:
            weights.append(1.0)
    total = sum(weights) or 1.0
    segs = []
    t = start
    for p, w in zip(phonemes, weights):
        dt = (end - start) * w / total
        segs.append(Segment(p, t, t + dt))
        t += dt
    return segs


def _group_segments(segs: Sequence[Segment]) -> list[list[Segment]]:
    groups: list[list[Segment]] = []
    current: list[Segment] = []
    for s in segs:
        if is_sound(s.phoneme):
            current.append(s)
        elif current:
            groups.append(current)
            current = []
    if current:
        groups.append(current)
    return [
        g for g in groups if any(s.phoneme not in (STRESS_PRIMARY, STRESS_SECONDARY) for s in g)
    ]


def _count(group: Sequence[Segment]) -> int:
    return sum(1 for s in group if s.phoneme not in (STRESS_PRIMARY, STRESS_SECONDARY))


def match_words_to_groups(
    word_counts: Sequence[int], group_counts: Sequence[int]
) -> list[tuple[int, int, int, int]]:
    """Monotonic blocks (w0, w1, g0, g1): words [w0,w1) were said as phoneme groups [g0,g1).

    A block is one word to one group, several words fused into one group, one word split over
    several groups, or (at a high cost) a word with no group / a group with no word. The cost is
    the phoneme-count mismatch plus a penalty for each fusion or split.
    """
    n, m = len(word_counts), len(group_counts)
    wc = np.concatenate([[0], np.cumsum(word_counts)])
    gc = np.concatenate([[0], np.cumsum(group_counts)])
    inf = float("inf")
    cost = np.full((n + 1, m + 1), inf)
    back: dict[tuple[int, int], tuple[int, int]] = {}
    cost[0, 0] = 0.0
    max_run = 4
    for i in range(n + 1):
        for j in range(m + 1):
            if cost[i, j] == inf:
                continue
            moves = (
                [(1, 0), (0, 1)]
                + [(a, 1) for a in range(1, max_run + 1)]
                + [(1, b) for b in range(2, max_run + 1)]
            )
            for a, b in moves:
                ii, jj = i + a, j + b
                if ii > n or jj > m:
                    continue
                words = wc[ii] - wc[i]
                sounds = gc[jj] - gc[j]
                if a == 0 or b == 0:
                    step = 6.0 + words + sounds
                else:
                    step = abs(words - sounds) + 1.5 * (a + b - 2)
                if cost[i, j] + step < cost[ii, jj]:
                    cost[ii, jj] = cost[i, j] + step
                    back[(ii, jj)] = (i, j)
    blocks = []
    i, j = n, m
    while (i, j) != (0, 0):
        pi, pj = back[(i, j)]
        blocks.append((pi, i, pj, j))
        i, j = pi, pj
    return blocks[::-1]


def _stress_of(segs: Sequence[Segment], start: float, end: float) -> tuple[float, int]:
    """Centre of the stressed vowel (primary, else secondary, else first vowel) and its level."""
    for mark, level in ((STRESS_PRIMARY, 2), (STRESS_SECONDARY, 1)):
        for k, s in enumerate(segs):
            if s.phoneme == mark:
                nucleus_end = segs[k + 1].end if k + 1 < len(segs) else s.end
                return 0.5 * (s.start + nucleus_end), level
    for s in segs:
        if s.phoneme in _VOWELS:
            return 0.5 * (s.start + s.end), 0
    return 0.5 * (start + end), 0


def words_from_segments(
    words: Sequence[str],
    segs: Sequence[Segment],
    count_phonemes: Callable[[str], int],
    span: tuple[float, float],
    aligned: bool,
) -> list[Word]:
    """Give each text word a time span from the phoneme segments of its phrase."""
    groups = _group_segments(segs)
    if not words:
        return []
    if not groups:
        # No phonemes at all: share the span evenly; better than no timing.
        edges = np.linspace(span[0], span[1], len(words) + 1)
        return [
            Word(w, float(a), float(b), float(0.5 * (a + b)), 0, False)
            for w, a, b in zip(words, edges[:-1], edges[1:])
        ]
    if len(groups) == len(words):
        blocks = [(k, k + 1, k, k + 1) for k in range(len(words))]
    else:
        counts = [max(1, count_phonemes(w)) for w in words]
        blocks = match_words_to_groups(counts, [_count(g) for g in groups])
    out: list[Word] = []
    cursor = span[0]
    for w0, w1, g0, g1 in blocks:
        if w1 == w0:
            continue  # a group no word claims (espeak added a sound)
        if g1 == g0:
            for w in words[w0:w1]:  # a word espeak did not say: zero length where it would be
                out.append(Word(w, cursor, cursor, cursor, 0, aligned))
            continue
        block_segs = [s for g in groups[g0:g1] for s in g]
        if w1 - w0 == 1:
            pieces = [block_segs]
        else:
            # Words fused into one group: cut its phonemes in proportion to each word alone.
            counts = np.array([max(1, count_phonemes(w)) for w in words[w0:w1]], dtype=float)
            sounds = [
                k
                for k, s in enumerate(block_segs)
                if s.phoneme not in (STRESS_PRIMARY, STRESS_SECONDARY)
            ]
            cuts = np.round(np.cumsum(counts)[:-1] / counts.sum() * len(sounds)).astype(int)
            bounds = [0]
            for c in cuts:
                b = sounds[min(c, len(sounds) - 1)]
                if b > 0 and block_segs[b - 1].phoneme in (STRESS_PRIMARY, STRESS_SECONDARY):
                    b -= 1  # a stress mark belongs to the vowel after it
                bounds.append(max(b, bounds[-1]))
            bounds.append(len(block_segs))
            pieces = []
            for a, b in itertools.pairwise(bounds):
                pieces.append(block_segs[a:b] if b > a else [])
        for w, piece in zip(words[w0:w1], pieces):
            if not piece:
                out.append(Word(w, cursor, cursor, cursor, 0, aligned))
                continue
            start, end = piece[0].start, piece[-1].end
            stress_time, level = _stress_of(piece, start, end)
            out.append(Word(w, start, end, stress_time, level, aligned))
            cursor = end
    return out

