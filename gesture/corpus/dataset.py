"""Paired speech–motion corpora: one on-disk format for `data prepare` and `data bootstrap`.

Training code (RVQ-VAE, Motion-GPT) reads every corpus through `Corpus`, whichever command made
it. A corpus is a directory:

    manifest.json        format, fps, joint order, feature layout, window length/hop, the
                         producer's config, and one row per take: split, frames, shard and
                         metadata file with their sha256; `data_hash` sums it all up
    config.json          the producer's config, written first (a rerun with another config is
                         refused instead of mixing two corpora; the same config resumes)
    shards/<take>.npz    one take, frame-aligned at 50 fps:
                           joint_pos (T,29) float32 rad, G1_JOINTS order
                           root_pos (T,3) float32 m, root_quat (T,4) float32 wxyz
                           audio (T,F) float32 raw (unnormalized) features, FEATURE_LAYOUT
                           window_start (N,) int32 first frame of each training window
                           take_id, fps, window_length
    takes/<take>.json    the take's words (start, end, stress time, prominence score, peak
                         time, prominent), accent times (where strokes belong), gesture events
                         (bootstrap: beat strokes and semantic gestures) and source details

Row k of `audio` describes the audio around time k/50 s, the moment of motion frame k
(gesture/audio_features.py), so a window is the same frame range of every array. A take keeps
its full length in the shard; windows are cut when read, so `windows(split, length=..., hop=...)`
can use another window than the one the corpus was written with. The default window is
`manifest["window"]`: `length` frames (128 = 2.56 s) every `hop` frames (64); the last window of a
take ends on its last frame when the regular grid leaves at least half a hop uncovered. Takes
shorter than one window give no windows (they are still listed and readable with `take`).

Splits are by take (`train`, `validation`, `test`): no window of a take is in two splits, and
the bootstrap also draws its sentences from per-split pools, so no sentence is spoken in two
splits either.

Shard files are written with fixed zip timestamps, so the same content gives the same bytes
and the same `data_hash`: a checkpoint can name the data it was trained on.

Reader API:

    corpus = Corpus("/tmp/corpus60")
    corpus.take_ids("train")              # ['boot-00000', ...]
    corpus.takes("test")                  # [TakeInfo(id, split, num_frames, words, events, ...)]
    take = corpus.take("boot-00003")      # Take(info, motion: G1Motion, audio (T,F))
    corpus.motions("train")               # [G1Motion] of the split's takes, full length
    w = corpus.windows("train")           # Windows: joint_pos (N,L,29), root_pos (N,L,3),
                                          #   root_quat (N,L,4), audio (N,L,F), take_index (N,),
                                          #   start (N,) frames, take_ids
    w = corpus.windows("train", fields=("joint_pos",))   # motion only (RVQ-VAE)
    for w in corpus.iter_windows("train"): ...            # one take at a time
    norm = corpus.fit_normalizer("train") # FeatureNormalizer over the train takes' audio
    corpus.verify()                       # [] or the files whose hash or shape is wrong
    corpus.data_hash                      # sha256 over layout, window and every file hash
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control.errors import UserError
from control.joints import G1_JOINTS, NUM_JOINTS
from control.motion import REFERENCE_FPS, G1Motion
from gesture.audio_features import FEATURE_DIM, FEATURE_LAYOUT, FeatureNormalizer

FORMAT = "g1talk-corpus"
VERSION = 1
MANIFEST = "manifest.json"
CONFIG = "config.json"
SHARD_DIR = "shards"
TAKE_DIR = "takes"
SPLITS = ("train", "validation", "test")
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)
WINDOW_LENGTH = 128  # frames: 2.56 s, a multiple of the RVQ-VAE's temporal downsampling
WINDOW_HOP = 64
FIELDS = ("joint_pos", "root_pos", "root_quat", "audio")
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed, so equal arrays give equal files


class CorpusError(UserError):
    """A corpus directory, manifest or shard that cannot be used; the message names the file."""


# ----------------------------------------------------------------------------- windows and splits


@dataclass(frozen=True)
class WindowSpec:
    """Training windows: `length` frames starting every `hop` frames."""

    length: int = WINDOW_LENGTH
    hop: int = WINDOW_HOP

    def __post_init__(self) -> None:
        if self.length < 2 or self.hop < 1:
            raise CorpusError(
                f"window length must be >= 2 and hop >= 1 frames, got {self.length}/{self.hop}"
            )

    def starts(self, num_frames: int) -> np.ndarray:
        """First frames of the windows of a take of `num_frames` frames."""
        last = num_frames - self.length
        if last < 0:
            return np.zeros(0, dtype=np.int32)
        starts = list(range(0, last + 1, self.hop))
        if last - starts[-1] >= max(1, self.hop // 2):
            starts.append(last)  # cover the take's end
        return np.asarray(starts, dtype=np.int32)

    def to_dict(self) -> dict:
        return {"length": self.length, "hop": self.hop}


def assign_splits(
    take_ids: Sequence[str],
    fractions: Sequence[float] = SPLIT_FRACTIONS,
    seed: int = 0,
) -> dict[str, str]:
    """Split takes into train/validation/test by a seeded shuffle of the sorted ids.

    With three takes or more, validation and test get at least one take each.
    """
    ids = sorted(set(take_ids))
    if len(ids) != len(take_ids):
        raise CorpusError("take ids must be unique")
    if len(fractions) != 3 or min(fractions) < 0 or sum(fractions) <= 0:
        raise CorpusError(f"split fractions must be three non-negative numbers, got {fractions}")
    total = float(sum(fractions))
    n = len(ids)
    n_val = int(round(n * fractions[1] / total))
    n_test = int(round(n * fractions[2] / total))
    if n >= 3:
        n_val, n_test = max(1, n_val) if fractions[1] else 0, max(1, n_test) if fractions[2] else 0
    n_val = min(n_val, n)
    n_test = min(n_test, n - n_val)
    order = np.random.default_rng(seed).permutation(n)
    out = {}
    for rank, k in enumerate(order):
        out[ids[k]] = "validation" if rank < n_val else "test" if rank < n_val + n_test else "train"
    return out


# ----------------------------------------------------------------------------- records


@dataclass
class TakeRecord:
    """Everything a producer hands over for one take (arrays frame-aligned at 50 fps)."""

    take_id: str
    split: str
    motion: G1Motion
    audio: np.ndarray  # (T, FEATURE_DIM) raw features
    words: list[dict] = field(default_factory=list)
    accents: list[float] = field(default_factory=list)
    accent_source: str = "words"  # words: prominent words' peaks; contour: prosody peaks
    events: list[dict] = field(default_factory=list)
    source: dict = field(default_factory=dict)
    text: str = ""


@dataclass
class TakeInfo:
    """A take's metadata (takes/<id>.json) without its arrays."""

    take_id: str
    split: str
    num_frames: int
    fps: float
    words: list[dict]
    accents: list[float]
    accent_source: str
    events: list[dict]
    source: dict
    text: str
    shard: str
    num_windows: int

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps


@dataclass
class Take:
    """One take's full arrays: the G1 motion and its frame-aligned audio features."""

    info: TakeInfo
    motion: G1Motion
    audio: np.ndarray  # (T, F) float32


@dataclass
class Windows:
    """Training windows stacked along axis 0; arrays not asked for are None."""

    take_ids: tuple[str, ...]
    take_index: np.ndarray  # (N,) index into take_ids
    start: np.ndarray  # (N,) first frame of each window in its take
    length: int
    fps: float
    joint_pos: np.ndarray | None = None  # (N, L, 29)
    root_pos: np.ndarray | None = None  # (N, L, 3)
    root_quat: np.ndarray | None = None  # (N, L, 4)
    audio: np.ndarray | None = None  # (N, L, F)

    def __len__(self) -> int:
        return int(self.take_index.shape[0])

    @property
    def start_time(self) -> np.ndarray:
        return self.start / self.fps


# ----------------------------------------------------------------------------- files


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _safe_id(take_id: str) -> str:
    ok = take_id and all(ch.isalnum() or ch in "-_." for ch in take_id) and take_id[0] != "."
    if not ok:
        raise CorpusError(f"take id {take_id!r} is not a safe file name (letters, digits, -_.)")
    return take_id


def shard_path(root: Path, take_id: str) -> Path:
    return Path(root) / SHARD_DIR / f"{_safe_id(take_id)}.npz"


def meta_path(root: Path, take_id: str) -> Path:
    return Path(root) / TAKE_DIR / f"{_safe_id(take_id)}.json"


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez_compressed with fixed zip timestamps, written atomically (tmp + rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name, value in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue())
    os.replace(tmp, path)


def write_json(path: Path, value) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    tmp.write_text(json.dumps(value, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise CorpusError(f"corpus file not found: {path}")
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = getattr(exc, "lineno", "?")
        raise CorpusError(f"{path}:{line}: not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise CorpusError(f"{path}: expected a JSON object")
    return value


# ----------------------------------------------------------------------------- writing


def _round(x: float) -> float:
    return round(float(x), 4)


def write_take(root: str | Path, record: TakeRecord, window: WindowSpec) -> dict:
    """Write one take's shard and metadata (atomically); returns its manifest row."""
    root = Path(root)
    if record.split not in SPLITS:
        raise CorpusError(f"take {record.take_id}: split must be one of {SPLITS}")
    motion = record.motion
    if abs(motion.fps - REFERENCE_FPS) > 1e-9:
        motion = motion.resample(REFERENCE_FPS)
    audio = np.asarray(record.audio, dtype=np.float32)
    if audio.ndim != 2 or audio.shape[1] != FEATURE_DIM:
        raise CorpusError(
            f"take {record.take_id}: audio features must be (T, {FEATURE_DIM}), got {audio.shape}"
        )
    if audio.shape[0] != motion.num_frames:
        raise CorpusError(
            f"take {record.take_id}: {audio.shape[0]} audio frames but {motion.num_frames} "
            "motion frames; cut both to the same length first"
        )
    starts = window.starts(motion.num_frames)
    shard = shard_path(root, record.take_id)
    write_npz(
        shard,
        {
            "joint_pos": motion.joint_pos.astype(np.float32),
            "root_pos": motion.root_pos.astype(np.float32),
            "root_quat": motion.root_quat.astype(np.float32),
            "audio": audio,
            "window_start": starts,
            "window_length": np.int32(window.length),
            "take_id": np.array(record.take_id),
            "fps": np.float64(REFERENCE_FPS),
        },
    )
    meta = {
        "take_id": record.take_id,
        "split": record.split,
        "num_frames": int(motion.num_frames),
        "fps": REFERENCE_FPS,
        "duration_s": _round(motion.duration),
        "num_windows": int(len(starts)),
        "text": record.text,
        "words": record.words,
        "accents": [_round(t) for t in record.accents],
        "accent_source": record.accent_source,
        "events": record.events,
        "source": record.source,
    }
    write_json(meta_path(root, record.take_id), meta)
    return take_row(root, record.take_id)


def take_row(root: str | Path, take_id: str) -> dict:
    """The manifest row of a take already on disk (hashes computed from the files)."""
    root = Path(root)
    meta_file, shard = meta_path(root, take_id), shard_path(root, take_id)
    meta = _read_json(meta_file)
    if not shard.is_file():
        raise CorpusError(f"shard of take {take_id} not found: {shard}")
    return {
        "id": take_id,
        "split": meta["split"],
        "num_frames": int(meta["num_frames"]),
        "duration_s": float(meta["duration_s"]),
        "num_windows": int(meta["num_windows"]),
        "shard": str(shard.relative_to(root)),
        "shard_sha256": sha256_file(shard),
        "meta": str(meta_file.relative_to(root)),
        "meta_sha256": sha256_file(meta_file),
    }


def take_done(root: str | Path, take_id: str) -> dict | None:
    """The metadata of a take whose shard and metadata are both on disk, else None (resume)."""
    meta_file, shard = meta_path(Path(root), take_id), shard_path(Path(root), take_id)
    if not (meta_file.is_file() and shard.is_file()):
        return None
    try:
        return _read_json(meta_file)
    except CorpusError:
        return None  # half-written or damaged: make it again


def start_corpus(root: str | Path, kind: str, config: dict) -> Path:
    """Create the directory and its config.json, or check that a resumed run uses the same."""
    root = Path(root).expanduser()
    if root.exists() and not root.is_dir():
        raise CorpusError(f"-o {root}: exists and is not a directory")
    wanted = {"kind": kind, **config}
    cfg = root / CONFIG
    if cfg.is_file():
        old = _read_json(cfg)
        if old != json.loads(json.dumps(wanted)):
            diff = sorted(k for k in set(old) | set(wanted) if old.get(k) != wanted.get(k))
            raise CorpusError(
                f"{root} holds a corpus made with other settings ({', '.join(diff)}); "
                "use another -o directory or delete it to start over"
            )
    elif root.is_dir() and any(root.iterdir()):
        raise CorpusError(f"-o {root}: directory is not empty and holds no {CONFIG}; "
                          "choose an empty or new directory")  # fmt: skip
    root.mkdir(parents=True, exist_ok=True)
    write_json(cfg, wanted)
    return root


def finish_corpus(
    root: str | Path,
    kind: str,
    config: dict,
    window: WindowSpec,
    take_ids: Iterable[str],
    extra: dict | None = None,
) -> Path:
    """Write manifest.json for the takes (in that order); files of other takes are removed."""
    root = Path(root)
    ids = list(take_ids)
    rows = [take_row(root, t) for t in ids]
    keep = set(ids)
    for folder, suffix in ((SHARD_DIR, ".npz"), (TAKE_DIR, ".json")):
        for path in (root / folder).glob(f"*{suffix}"):
            if path.stem not in keep:
                path.unlink()  # a take planned but not needed (e.g. beyond the minutes asked)
        for path in (root / folder).glob("*.tmp*"):
            path.unlink()  # left by a run that was killed while writing
    layout = [[name, dim] for name, dim in FEATURE_LAYOUT]
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "kind": kind,
        "fps": REFERENCE_FPS,
        "joints": list(G1_JOINTS),
        "feature_layout": layout,
        "feature_dim": FEATURE_DIM,
        "window": window.to_dict(),
        "splits": {
            s: {
                "takes": sum(r["split"] == s for r in rows),
                "minutes": round(sum(r["duration_s"] for r in rows if r["split"] == s) / 60, 3),
                "windows": sum(r["num_windows"] for r in rows if r["split"] == s),
            }
            for s in SPLITS
        },
        "config": config,
        "takes": rows,
        **(extra or {}),
    }
    manifest["data_hash"] = data_hash(manifest)
    write_json(root / MANIFEST, manifest)
    return root / MANIFEST


def data_hash(manifest: dict) -> str:
    """sha256 over what the training data is: layout, fps, window and every file's hash."""
    core = {
        "fps": manifest["fps"],
        "joints": manifest["joints"],
        "feature_layout": manifest["feature_layout"],
        "window": manifest["window"],
        "takes": [
            [r["id"], r["split"], r["shard_sha256"], r["meta_sha256"]] for r in manifest["takes"]
        ],
    }
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()


# ----------------------------------------------------------------------------- reading


class Corpus:
    """Read a corpus directory written by `data prepare` or `data bootstrap`."""

    def __init__(self, path: str | Path):
        self.root = Path(path).expanduser()
        if not self.root.is_dir():
            raise CorpusError(f"corpus directory not found: {self.root}")
        file = self.root / MANIFEST
        if not file.is_file():
            hint = " (an unfinished run: rerun the same command to resume)" if (
                self.root / CONFIG).is_file() else ""  # fmt: skip
            raise CorpusError(f"{self.root} is not a corpus: it has no {MANIFEST}{hint}")
        m = _read_json(file)
        if m.get("format") != FORMAT:
            raise CorpusError(f"{file}: not a g1talk corpus manifest (format {m.get('format')!r})")
        if m.get("version") != VERSION:
            raise CorpusError(f"{file}: corpus version {m.get('version')} is not {VERSION}; "
                              "rebuild it with this g1talk")  # fmt: skip
        if tuple(m.get("joints", ())) != G1_JOINTS:
            raise CorpusError(f"{file}: joints are not in G1_JOINTS order")
        try:
            self.window = WindowSpec(int(m["window"]["length"]), int(m["window"]["hop"]))
            self._rows = {r["id"]: r for r in m["takes"]}
            if len(self._rows) != len(m["takes"]):
                raise CorpusError(f"{file}: a take id is listed twice")
            self.feature_layout = tuple((str(n), int(d)) for n, d in m["feature_layout"])
        except (KeyError, TypeError, ValueError) as exc:
            raise CorpusError(f"{file}: malformed manifest ({exc!r})") from None
        self.manifest = m
        self.fps = float(m["fps"])
        self.kind = str(m.get("kind", ""))
        self.feature_dim = int(m["feature_dim"])
        self._info: dict[str, TakeInfo] = {}

    def __repr__(self) -> str:
        return f"Corpus({str(self.root)!r}, {self.kind}, {len(self._rows)} takes)"

    @property
    def data_hash(self) -> str:
        return str(self.manifest["data_hash"])

    @property
    def compatible_features(self) -> bool:
        """Whether the audio columns follow this g1talk's FEATURE_LAYOUT."""
        return self.feature_layout == FEATURE_LAYOUT

    def _check_split(self, split: str | None) -> None:
        if split is not None and split not in SPLITS:
            raise CorpusError(f"unknown split {split!r}; use one of {', '.join(SPLITS)}")

    def take_ids(self, split: str | None = None) -> list[str]:
        """Take ids in manifest order, of one split or all."""
        self._check_split(split)
        return [t for t, r in self._rows.items() if split is None or r["split"] == split]

    def info(self, take_id: str) -> TakeInfo:
        if take_id not in self._rows:
            raise CorpusError(f"no take {take_id!r} in {self.root}")
        if take_id not in self._info:
            row = self._rows[take_id]
            file = self.root / row["meta"]
            m = _read_json(file)
            try:
                self._info[take_id] = TakeInfo(
                    take_id=take_id, split=row["split"], num_frames=int(m["num_frames"]),
                    fps=float(m["fps"]), words=list(m.get("words", [])),
                    accents=[float(t) for t in m.get("accents", [])],
                    accent_source=str(m.get("accent_source", "")),
                    events=list(m.get("events", [])), source=dict(m.get("source", {})),
                    text=str(m.get("text", "")), shard=row["shard"],
                    num_windows=int(m["num_windows"]),
                )  # fmt: skip
            except (KeyError, TypeError, ValueError) as exc:
                raise CorpusError(f"{file}: malformed take metadata ({exc!r})") from None
        return self._info[take_id]

    def takes(self, split: str | None = None) -> list[TakeInfo]:
        return [self.info(t) for t in self.take_ids(split)]

    def _load(self, take_id: str, fields: Sequence[str]) -> dict[str, np.ndarray]:
        info = self.info(take_id)
        file = self.root / info.shard
        unknown = [f for f in fields if f not in FIELDS]
        if unknown:
            raise CorpusError(f"unknown field(s) {unknown}; a shard has {', '.join(FIELDS)}")
        try:
            with np.load(file, allow_pickle=False) as z:
                out = {f: z[f] for f in fields}
        except FileNotFoundError:
            raise CorpusError(f"shard not found: {file}") from None
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise CorpusError(f"{file}: unreadable shard ({exc})") from None
        for name, arr in out.items():
            if arr.shape[0] != info.num_frames:
                raise CorpusError(f"{file}: {name} has {arr.shape[0]} frames, the metadata says "
                                  f"{info.num_frames}")  # fmt: skip
        return out

    def take(self, take_id: str) -> Take:
        """The full take: G1Motion (float64) and its audio features (T, F)."""
        arrays = self._load(take_id, FIELDS)
        motion = G1Motion(self.fps, arrays["root_pos"], arrays["root_quat"], arrays["joint_pos"],
                          source=f"{self.root}:{take_id}")  # fmt: skip
        return Take(self.info(take_id), motion, arrays["audio"].astype(np.float32))

    def motions(self, split: str | None = None) -> list[G1Motion]:
        """The takes' G1 motions (full length, 50 fps) without their audio."""
        out = []
        for take_id in self.take_ids(split):
            a = self._load(take_id, ("joint_pos", "root_pos", "root_quat"))
            out.append(G1Motion(self.fps, a["root_pos"], a["root_quat"], a["joint_pos"],
                                source=f"{self.root}:{take_id}"))  # fmt: skip
        return out

    def iter_takes(self, split: str | None = None) -> Iterator[Take]:
        for t in self.take_ids(split):
            yield self.take(t)

    def iter_windows(
        self,
        split: str | None = None,
        length: int | None = None,
        hop: int | None = None,
        fields: Sequence[str] = FIELDS,
    ) -> Iterator[Windows]:
        """Windows one take at a time (takes without a full window are skipped)."""
        spec = self._spec(length, hop)
        for take_id in self.take_ids(split):
            info = self.info(take_id)
            starts = spec.starts(info.num_frames)
            if not len(starts):
                continue
            arrays = self._load(take_id, fields)
            idx = starts[:, None] + np.arange(spec.length)[None, :]
            yield Windows(
                take_ids=(take_id,),
                take_index=np.zeros(len(starts), dtype=np.int64),
                start=starts.astype(np.int64),
                length=spec.length,
                fps=self.fps,
                **{f: arrays[f][idx] for f in fields},
            )

    def windows(
        self,
        split: str | None = None,
        length: int | None = None,
        hop: int | None = None,
        fields: Sequence[str] = FIELDS,
    ) -> Windows:
        """All windows of a split stacked: arrays (N, L, ...); `fields` picks the arrays."""
        spec = self._spec(length, hop)
        parts = list(self.iter_windows(split, spec.length, spec.hop, fields))
        ids = tuple(p.take_ids[0] for p in parts)
        if not parts:
            empty = {
                "joint_pos": (NUM_JOINTS,), "root_pos": (3,), "root_quat": (4,),
                "audio": (self.feature_dim,),
            }  # fmt: skip
            return Windows((), np.zeros(0, np.int64), np.zeros(0, np.int64), spec.length,
                           self.fps, **{f: np.zeros((0, spec.length, *empty[f]), np.float32)
                                        for f in fields})  # fmt: skip
        return Windows(
            take_ids=ids,
            take_index=np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)]),
            start=np.concatenate([p.start for p in parts]),
            length=spec.length,
            fps=self.fps,
            **{f: np.concatenate([getattr(p, f) for p in parts]) for f in fields},
        )

    def _spec(self, length: int | None, hop: int | None) -> WindowSpec:
        length = self.window.length if length is None else int(length)
        hop = (self.window.hop if length == self.window.length else max(1, length // 2)) if (
            hop is None) else int(hop)  # fmt: skip
        return WindowSpec(length, hop)

    def fit_normalizer(self, split: str = "train") -> FeatureNormalizer:
        """Per-column mean/std of the raw audio features of one split's takes."""
        if not self.compatible_features:
            raise CorpusError(f"{self.root} has another feature layout than this g1talk; "
                              "rebuild the corpus")  # fmt: skip
        return FeatureNormalizer.fit(self._load(t, ("audio",))["audio"]
                                     for t in self.take_ids(split))  # fmt: skip

    def verify(self, hashes: bool = True) -> list[str]:
        """Problems with the files (missing, changed since the manifest, wrong shapes)."""
        problems = []
        for take_id, row in self._rows.items():
            for key in ("shard", "meta"):
                file = self.root / row[key]
                if not file.is_file():
                    problems.append(f"{file}: missing")
                elif hashes and sha256_file(file) != row[f"{key}_sha256"]:
                    problems.append(f"{file}: sha256 differs from {MANIFEST}")
            if problems and problems[-1].startswith(str(self.root / row["shard"])):
                continue
            try:
                arrays = self._load(take_id, FIELDS)
            except CorpusError as exc:
                problems.append(str(exc))
                continue
            shapes = {"joint_pos": NUM_JOINTS, "root_pos": 3, "root_quat": 4,
                      "audio": self.feature_dim}  # fmt: skip
            for name, dim in shapes.items():
                if arrays[name].ndim != 2 or arrays[name].shape[1] != dim:
                    problems.append(f"{self.root / row['shard']}: {name} has shape "
                                    f"{arrays[name].shape}, expected (T, {dim})")  # fmt: skip
        return problems


# ----------------------------------------------------------------------------- statistics

STROKE_HEIGHT = 0.4  # rad/s of summed arm joint speed a stroke's peak must reach
STROKE_PROMINENCE = 0.25  # rad/s it must rise above its surroundings
STROKE_SPACING = 0.15  # s between stroke peaks
BEAT_SIGMA = 0.1  # s, the width of the BeatAlign kernel
ON_BEAT = 0.1  # s: an accent counts as hit when a stroke peak is this close


def arm_speed(joint_pos: np.ndarray, fps: float = REFERENCE_FPS) -> np.ndarray:
    """Norm of the 14 arm joints' velocities (T,), smoothed over 3 frames against mocap jitter."""
    from control.joints import ARM_JOINTS

    q = np.asarray(joint_pos, dtype=np.float64)[:, list(ARM_JOINTS)]
    if len(q) < 3:
        return np.zeros(len(q))
    speed = np.linalg.norm(np.gradient(q, 1.0 / fps, axis=0), axis=1)
    return np.convolve(np.pad(speed, 1, mode="edge"), np.ones(3) / 3, mode="valid")


def stroke_peaks(joint_pos: np.ndarray, fps: float = REFERENCE_FPS) -> np.ndarray:
    """Times (s) of arm-speed peaks: the velocity peaks of strokes, beats and retractions."""
    from scipy.signal import find_peaks

    peaks, _ = find_peaks(arm_speed(joint_pos, fps), height=STROKE_HEIGHT,
                          prominence=STROKE_PROMINENCE,
                          distance=max(1, int(STROKE_SPACING * fps)))  # fmt: skip
    return peaks / fps


def nearest_offsets(accents: Sequence[float], peaks: np.ndarray) -> np.ndarray:
    """Signed offset (peak - accent, s) from each accent to its nearest stroke peak."""
    accents = np.asarray(accents, dtype=np.float64)
    if not len(peaks):
        return np.full(len(accents), np.inf)
    d = peaks[None, :] - accents[:, None]
    return d[np.arange(len(accents)), np.argmin(np.abs(d), axis=1)]


@dataclass
class SplitStats:
    """What `data stats` shows for one split (or all of them)."""

    takes: int = 0
    minutes: float = 0.0
    windows: int = 0
    accents: int = 0
    strokes: int = 0  # arm-speed peaks
    beat_events: int = 0
    semantic_events: int = 0
    labels: set = field(default_factory=set)
    offsets: list = field(default_factory=list)  # accent -> nearest stroke peak, s
    beat_offsets: list = field(default_factory=list)  # beat events' accents only

    def per_minute(self, count: int) -> float:
        return count / self.minutes if self.minutes > 0 else 0.0

    @property
    def gestures_per_minute(self) -> float:
        return self.per_minute(self.beat_events + self.semantic_events)

    @property
    def on_beat(self) -> float:
        """Fraction of accents with a stroke peak within ON_BEAT s."""
        off = np.abs(np.asarray(self.offsets, dtype=np.float64))
        return float(np.mean(off <= ON_BEAT)) if off.size else float("nan")

    @property
    def beat_align(self) -> float:
        """Mean over accents of exp(-d^2 / 2 sigma^2), d the distance to the nearest peak."""
        off = np.asarray(self.offsets, dtype=np.float64)
        return float(np.mean(np.exp(-(off**2) / (2 * BEAT_SIGMA**2)))) if off.size else float("nan")

    @property
    def median_offset_ms(self) -> float:
        off = np.asarray(self.offsets, dtype=np.float64)
        off = off[np.abs(off) <= 0.5]  # an accent without a gesture near it has no offset
        return float(np.median(off) * 1000) if off.size else float("nan")

    @property
    def beat_on_accent(self) -> float:
        off = np.abs(np.asarray(self.beat_offsets, dtype=np.float64))
        return float(np.mean(off <= ON_BEAT)) if off.size else float("nan")

    def as_dict(self) -> dict:
        def num(x: float, digits: int = 3):
            return None if not np.isfinite(x) else round(float(x), digits)

        return {
            "takes": self.takes, "minutes": round(self.minutes, 3), "windows": self.windows,
            "gestures_per_min": num(self.gestures_per_minute, 2),
            "beats_per_min": num(self.per_minute(self.beat_events), 2),
            "semantic_per_min": num(self.per_minute(self.semantic_events), 2),
            "strokes_per_min": num(self.per_minute(self.strokes), 2),
            "accents_per_min": num(self.per_minute(self.accents), 2),
            "semantic_labels": len(self.labels),
            "accents_on_stroke": num(self.on_beat), "beat_align": num(self.beat_align),
            "median_offset_ms": num(self.median_offset_ms, 1),
            "beats_on_accent": num(self.beat_on_accent),
        }  # fmt: skip


def corpus_stats(corpus: Corpus) -> dict[str, SplitStats]:
    """Per-split statistics plus "all"; reads every take's motion (not its audio)."""
    out = {s: SplitStats() for s in (*SPLITS, "all")}
    for take_id in corpus.take_ids():
        info = corpus.info(take_id)
        joint_pos = corpus._load(take_id, ("joint_pos",))["joint_pos"]
        peaks = stroke_peaks(joint_pos, corpus.fps)
        offsets = nearest_offsets(info.accents, peaks)
        beats = [e for e in info.events if e.get("kind") == "beat"]
        beat_off = nearest_offsets([e["accent"] for e in beats if "accent" in e], peaks)
        for key in (info.split, "all"):
            st = out[key]
            st.takes += 1
            st.minutes += info.duration / 60.0
            st.windows += info.num_windows
            st.accents += len(info.accents)
            st.strokes += len(peaks)
            st.beat_events += len(beats)
            st.semantic_events += sum(e.get("kind") == "semantic" for e in info.events)
            st.labels.update(e["label"] for e in info.events if e.get("kind") == "semantic")
            st.offsets += [float(x) for x in offsets]
            st.beat_offsets += [float(x) for x in beat_off]
    return out
