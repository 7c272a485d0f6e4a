"""`g1talk data prepare`: a user's paired mocap + speech (ZEGGS, BEAT layout) into a corpus.

Input: a directory (searched recursively) of takes `stem.bvh` + `stem.wav` side by side, as
ZEGGS and BEAT ship them. Optional word timings beside a pair are used for prominence: a Praat
`stem.TextGrid` (BEAT's word alignments; the tier named words/word, else the first interval
tier) or a `stem.words.json` as `g1talk speak -o` writes it.

Each take (one worker process per core):
1. the BVH is retargeted onto the G1 (gesture/mocap/retarget.py; `upper_body=True` keeps the legs at
   the home stance and solves waist and arms only) and resampled to 50 fps;
2. the WAV gets the 50 fps audio features (gesture/audio_features.py);
3. both start at t = 0 (the data sets record them in sync); the longer one is cut to the
   shorter, and a take whose lengths differ by more than MAX_MISMATCH (10 % and 1 s) is refused
   as not a pair;
4. accents: the prominent words' peak times when there are word timings, else the peaks of the
   prosodic prominence contour (loudness + pitch);
5. the shard and metadata are written (gesture/corpus/dataset.py) with the split of the take.

Splits are by take, from a seeded shuffle of the sorted take ids; the config records the list of
takes, so adding files to the directory later is refused instead of silently moving takes
between splits. Takes already written are skipped (resume). These data sets are
non-commercial: a corpus made from them stays on the user's disk (never inside the g1talk
source tree) and models trained on it may not be shipped.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

from control.errors import UserError
from gesture.corpus.dataset import (
    TakeRecord,
    WindowSpec,
    assign_splits,
    finish_corpus,
    sha256_file,
    start_corpus,
    take_done,
    write_take,
)

MAX_MISMATCH = (0.10, 1.0)  # fraction of the take and seconds: both exceeded -> not a pair
CONTOUR_PEAK = 1.0  # z-score a prosody peak must reach to count as an accent
ACCENT_SPACING = 0.2  # s between contour accents
_SILENCE_LABELS = {"", "sil", "sp", "spn", "<sil>", "<sp>", "#", "<unk>"}


class PrepareError(UserError):
    """A pairs directory, pair or word file that cannot be prepared; the message names it."""


# ----------------------------------------------------------------------------- pairs


@dataclass(frozen=True)
class Pair:
    take_id: str
    bvh: Path
    wav: Path
    words: Path | None = None  # a .TextGrid or .words.json beside the pair


def _take_id(rel: Path) -> str:
    parts = list(rel.parent.parts) + [rel.stem]
    return "__".join(re.sub(r"[^A-Za-z0-9_.\-]", "_", p) for p in parts if p not in ("", "."))


def find_pairs(directory: str | Path) -> tuple[list[Pair], list[Path]]:
    """Pairs under `directory` (sorted) and the .bvh/.wav files that have no partner."""
    root = Path(directory).expanduser()
    if not root.is_dir():
        raise PrepareError(f"--pairs {root}: directory not found")
    files = {}
    for path in sorted(root.rglob("*")):
        if path.is_file() and path.suffix.lower() in (".bvh", ".wav"):
            files.setdefault((path.parent, path.stem), {})[path.suffix.lower()] = path
    pairs, lonely, ids = [], [], {}
    for (folder, stem), kinds in sorted(files.items()):
        if ".bvh" not in kinds or ".wav" not in kinds:
            lonely += list(kinds.values())
            continue
        take_id = _take_id(kinds[".bvh"].relative_to(root))
        if take_id in ids:
            raise PrepareError(f"{kinds['.bvh']} and {ids[take_id]} map to the same take id "
                               f"{take_id}; rename one")  # fmt: skip
        ids[take_id] = kinds[".bvh"]
        words = None
        for name in (f"{stem}.TextGrid", f"{stem}.textgrid", f"{stem}.words.json"):
            if (folder / name).is_file():
                words = folder / name
                break
        pairs.append(Pair(take_id, kinds[".bvh"], kinds[".wav"], words))
    return pairs, lonely


# ----------------------------------------------------------------------------- word timings


@dataclass(frozen=True)
class TimedWord:
    text: str
    start: float
    end: float


_PRAAT_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<exists>|<absent>)|([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)')


def read_textgrid(path: str | Path) -> list[TimedWord]:
    """Words of a Praat TextGrid (long or short text format): the tier named `words` or
    `word`, else the first interval tier; empty and silence intervals are left out."""
    path = Path(path)
    try:
        raw = path.read_bytes()
        text = raw.decode("utf-16") if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else raw.decode(
            "utf-8-sig")  # fmt: skip
    except (OSError, UnicodeDecodeError) as exc:
        raise PrepareError(f"cannot read TextGrid {path}: {exc}") from None
    # Keys (xmin =, intervals [3]:) carry no values; what is left is Praat's value sequence.
    body = re.sub(r"\[\s*\d+\s*\]", "", text)
    values: list[str | float] = []
    for m in _PRAAT_TOKEN.finditer(body):
        if m.group(1) is not None:
            values.append(m.group(1).replace('""', '"'))
        elif m.group(2) is not None:
            values.append(m.group(2))
        else:
            values.append(float(m.group(3)))
    try:
        if values[:2] != ["ooTextFile", "TextGrid"]:
            raise ValueError("not a TextGrid (no ooTextFile/TextGrid header)")
        k = 4  # after xmin, xmax
        if values[k] == "<exists>":
            k += 1
        n_tiers = int(values[k])
        k += 1
        tiers: list[tuple[str, list[TimedWord]]] = []
        for _ in range(n_tiers):
            kind, name = str(values[k]), str(values[k + 1])
            count = int(values[k + 4])
            k += 5
            if kind == "IntervalTier":
                items = []
                for _ in range(count):
                    a, b, label = float(values[k]), float(values[k + 1]), str(values[k + 2])
                    k += 3
                    if label.strip().lower() not in _SILENCE_LABELS:
                        items.append(TimedWord(label.strip(), a, b))
                tiers.append((name, items))
            else:
                k += 2 * count  # a point tier: time and mark
    except (IndexError, ValueError, TypeError) as exc:
        raise PrepareError(f"{path}: not a readable Praat TextGrid ({exc})") from None
    if not tiers:
        raise PrepareError(f"{path}: no interval tier with word timings")
    for name, items in tiers:
        if name.strip().lower() in ("words", "word"):
            return items
    return tiers[0][1]


def read_words_json(path: str | Path) -> list[TimedWord]:
    """Words of a `g1talk speak -o` word file ({"words": [{text, start, end, ...}]})."""
    path = Path(path)
    try:
        rows = json.loads(path.read_text(encoding="utf-8"))
        rows = rows["words"] if isinstance(rows, dict) else rows
        return [TimedWord(str(r["text"]), float(r["start"]), float(r["end"])) for r in rows]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise PrepareError(f"{path}: not a word timing file ({exc}); expected "
                           '{"words": [{"text", "start", "end"}]}') from None  # fmt: skip


def read_words(path: Path) -> list[TimedWord]:
    words = read_words_json(path) if path.name.endswith(".json") else read_textgrid(path)
    return sorted((w for w in words if w.end > w.start), key=lambda w: w.start)


# ----------------------------------------------------------------------------- accents


def contour_accents(feats) -> list[float]:
    """Times of prosodic peaks (loudness + pitch) when no word timings exist."""
    from scipy.signal import find_peaks

    from gesture.audio_features import prominence_contour

    contour = prominence_contour(feats)
    peaks, _ = find_peaks(contour, height=CONTOUR_PEAK,
                          distance=max(1, int(ACCENT_SPACING * feats.fps)))  # fmt: skip
    return [float(p / feats.fps) for p in peaks]


# ----------------------------------------------------------------------------- one take


@dataclass(frozen=True)
class PrepareConfig:
    upper_body: bool = False
    preset: str | None = None  # a retarget skeleton preset name or TOML path; None: detect
    seed: int = 0  # split shuffle
    window: int = 128
    hop: int = 64


def prepare_pair(pair: Pair, split: str, config: PrepareConfig, root: Path | None = None) -> TakeRecord:
    """Retarget, featurize and align one pair into a TakeRecord."""
    from gesture.audio_features import extract, load_wav, word_prominence
    from gesture.mocap import RetargetConfig, retarget_bvh

    result = retarget_bvh(pair.bvh, RetargetConfig(preset=config.preset,
                                                   upper_body=config.upper_body))  # fmt: skip
    motion = result.motion
    feats = extract(load_wav(pair.wav))
    n_motion, n_audio = motion.num_frames, feats.num_frames
    mismatch = (n_motion - n_audio) / feats.fps
    longest = max(n_motion, n_audio) / feats.fps
    if abs(mismatch) > max(MAX_MISMATCH[0] * longest, MAX_MISMATCH[1]):
        raise PrepareError(
            f"{pair.bvh} is {n_motion / feats.fps:.1f} s long but {pair.wav} is "
            f"{n_audio / feats.fps:.1f} s: they do not look like one take"
        )
    n = min(n_motion, n_audio)
    motion = motion.slice(0, n)
    duration = (n - 1) / feats.fps
    words_rows: list[dict] = []
    if pair.words is not None:
        words = [w for w in read_words(pair.words) if w.start < duration]
        prominence = word_prominence(feats, words)
        words_rows = [{
            "text": w.text, "start": round(w.start, 4), "end": round(w.end, 4),
            "score": round(p.score, 4), "peak_time": round(p.peak_time, 4),
            "prominent": bool(p.prominent),
        } for w, p in zip(words, prominence)]  # fmt: skip
        accents = [p.peak_time for p in prominence if p.prominent]
        accent_source = "words"
    else:
        accents = [t for t in contour_accents(feats) if t <= duration]
        accent_source = "contour"

    def rel(path: Path | None) -> str | None:
        if path is None:
            return None
        return str(path.relative_to(root)) if root is not None and root in path.parents else str(path)

    return TakeRecord(
        take_id=pair.take_id,
        split=split,
        motion=motion,
        audio=feats.features[:n],
        words=words_rows,
        accents=accents,
        accent_source=accent_source,
        events=[],
        text=" ".join(w["text"] for w in words_rows),
        source={
            "kind": "prepared", "bvh": rel(pair.bvh), "wav": rel(pair.wav),
            "words": rel(pair.words), "bvh_sha256": sha256_file(pair.bvh),
            "wav_sha256": sha256_file(pair.wav), "preset": result.preset,
            "source_fps": result.source_fps, "upper_body": config.upper_body,
            "length_mismatch_s": round(mismatch, 3),
            "retarget": {k: round(float(v), 4) for k, v in result.metrics.as_dict().items()},
        },
    )


# ----------------------------------------------------------------------------- the corpus


def _init_worker(upper_body: bool) -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from gesture.mocap import warm_up_ik

    warm_up_ik(upper_body)  # once per worker, not once per take


def _job(pair: Pair, split: str, config: PrepareConfig, root: str,
         pairs_root: str) -> tuple[str, float, str]:  # fmt: skip
    """Prepare and write one take: (take id, duration s, error message or '')."""
    try:
        record = prepare_pair(pair, split, config, Path(pairs_root))
        write_take(root, record, WindowSpec(config.window, config.hop))
        return pair.take_id, record.motion.duration, ""
    except UserError as exc:
        return pair.take_id, 0.0, str(exc)


@dataclass
class PrepareProgress:
    take_id: str
    done: int
    total: int
    skipped: int
    error: str = ""


@dataclass
class PrepareResult:
    root: Path
    take_ids: list[str]
    minutes: float
    made: int
    skipped: int
    failed: dict[str, str]
    unpaired: list[Path]
    seconds: float
    manifest: Path | None
    splits: dict = field(default_factory=dict)


def prepare_corpus(
    pairs: str | Path,
    out: str | Path,
    *,
    upper_body: bool = False,
    preset: str | None = None,
    workers: int | None = None,
    window: WindowSpec | None = None,
    seed: int = 0,
    progress: Callable[[PrepareProgress], None] | None = None,
) -> PrepareResult:
    """Prepare (or resume) a corpus from the pairs under `pairs`; see the module docstring."""
    from gesture.library import refuse_inside_source_tree

    t_start = time.perf_counter()
    window = window or WindowSpec()
    pairs_root = Path(pairs).expanduser().resolve()
    found, unpaired = find_pairs(pairs_root)
    if not found:
        raise PrepareError(f"--pairs {pairs_root}: no stem.bvh + stem.wav pairs found "
                           f"({len(unpaired)} unpaired .bvh/.wav files)")  # fmt: skip
    refuse_inside_source_tree(Path(out).expanduser(), "a corpus prepared from user data")
    config = PrepareConfig(upper_body, preset, int(seed), window.length, window.hop)
    ids = [p.take_id for p in found]
    cfg = {
        "pairs": str(pairs_root), "upper_body": upper_body, "preset": preset, "seed": config.seed,
        "window": window.length, "hop": window.hop,
        "takes_sha256": hashlib.sha256("\n".join(ids).encode()).hexdigest(),
    }  # fmt: skip
    root = start_corpus(out, "prepared", cfg)
    splits = assign_splits(ids, seed=config.seed)
    todo, durations, failed = [], {}, {}
    skipped = made = 0
    for pair in found:
        meta = take_done(root, pair.take_id)
        if meta is not None:
            durations[pair.take_id] = float(meta["duration_s"])
            skipped += 1
        else:
            todo.append(pair)

    def report(take_id: str, error: str = "") -> None:
        if progress is not None:
            progress(PrepareProgress(take_id, len(durations) + len(failed), len(found), skipped,
                                     error))  # fmt: skip

    if skipped:
        report(found[0].take_id)
    workers = max(1, int(workers if workers is not None else min(2, os.cpu_count() or 1)))
    workers = min(workers, max(1, len(todo)))
    if workers == 1:
        for pair in todo:
            take_id, duration, error = _job(pair, splits[pair.take_id], config, str(root),
                                            str(pairs_root))  # fmt: skip
            if error:
                failed[take_id] = error
            else:
                durations[take_id] = duration
                made += 1
            report(take_id, error)
    elif todo:
        import multiprocessing

        from gesture.audio_features import warm_numba_cache

        warm_numba_cache()  # the workers then load librosa's kernels, none writes them
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(upper_body,)) as pool:  # fmt: skip
            running: dict[Future, Pair] = {}
            queue = list(todo)
            while queue or running:
                while queue and len(running) < 2 * workers:
                    pair = queue.pop(0)
                    running[pool.submit(_job, pair, splits[pair.take_id], config, str(root),
                                        str(pairs_root))] = pair  # fmt: skip
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in finished:
                    running.pop(fut)
                    take_id, duration, error = fut.result()
                    if error:
                        failed[take_id] = error
                    else:
                        durations[take_id] = duration
                        made += 1
                    report(take_id, error)
    good = [t for t in ids if t in durations]
    manifest = None
    splits_summary: dict = {}
    if good:
        manifest = finish_corpus(root, "prepared", cfg, window, good,
                                 extra={"prepare": {"failed": failed}})  # fmt: skip
        splits_summary = json.loads(manifest.read_text())["splits"]
    return PrepareResult(root, good, sum(durations.values()) / 60.0, made, skipped, failed,
                         unpaired, time.perf_counter() - t_start, manifest,
                         splits_summary)  # fmt: skip
