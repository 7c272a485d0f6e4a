"""The bootstrap corpus: speech and G1 gestures the project makes from what it owns.

Real paired mocap (ZEGGS, BEAT) is non-commercial, so the shipped gesture models learn from a
corpus generated here, written in the same shard format as `data prepare`
(gesture/corpus/dataset.py). The stages, one module each:

- text (gesture/corpus/sentences.py): sentences from gesture/corpus/data/bootstrap_sentences.txt
  (written for g1talk), in per-split pools so no sentence is spoken in two splits;
- plan (gesture/corpus/plan.py): the seeded sequence of takes, each a short monologue with its
  split, sentences, speaking rates, pauses and an "expressiveness" that sets how often and how
  big the speaker gestures;
- speech (gesture/corpus/speech.py): the take spoken by a `TakeSpeaker` the caller passes in,
  seeded per take, with word timings and stress;
- motion (gesture/corpus/composer.py with rest.py, semantic.py, beats.py): the rest stance plus
  library gestures on the words that mean them and beat strokes on the accents, checked against
  the G1's joint ranges and self-collision;
- one take (gesture/corpus/take.py): features, prominence, motion and the record written.

This module owns the run: `bootstrap(out, minutes, seed, speaker=...)` generates takes in plan
order on a process pool (one worker per core, each loading its own `Resources` and building its
speaker with the picklable `speaker` factory) and keeps the shortest prefix of the plan whose
total length reaches `minutes`. Takes already on disk are skipped, so an interrupted run resumes
where it stopped. Every random choice comes from generators seeded by (seed, take index), so a
seed reproduces the corpus: the same bytes and data hash.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gesture.audio_features import warm_numba_cache
from gesture.corpus.dataset import WindowSpec, finish_corpus, start_corpus, take_done, write_take
from gesture.corpus.plan import BootstrapConfig, TakePlan, plan_takes
from gesture.corpus.resources import Resources
from gesture.corpus.sentences import SENTENCE_FILE, BootstrapError, load_sentences
from gesture.corpus.speech import SpeakerFactory
from gesture.corpus.take import generate_take

DEFAULT_VOICE_LABEL = "joe (packaged)"  # the manifest's name for the speaker's default voice


@dataclass
class BootstrapProgress:
    """Reported after each take: seconds of corpus done out of the target."""

    take_id: str
    done_s: float
    target_s: float
    made: int
    skipped: int
    take_s: float = 0.0  # the take's length
    compute_s: float = 0.0


@dataclass
class BootstrapResult:
    root: Path
    take_ids: list[str]
    minutes: float
    made: int
    skipped: int
    seconds: float
    manifest: Path
    splits: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- worker processes

_WORKER: Resources | None = None


def _init_worker(speaker: SpeakerFactory, voice: str | None, library: str | None) -> None:
    global _WORKER
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _WORKER = Resources.load(speaker(voice), library)


def _work(plan: TakePlan, root: str, window: tuple[int, int]) -> tuple[int, str, float, int, float]:
    """Generate and write one take in a worker: (index, id, duration s, events, seconds)."""
    start = time.perf_counter()
    record = generate_take(plan, _WORKER)
    write_take(root, record, WindowSpec(*window))
    return (plan.index, plan.take_id, record.motion.duration, len(record.events),
            time.perf_counter() - start)  # fmt: skip


# ----------------------------------------------------------------------------- one run


class _Run:
    """One bootstrap run: the plans drawn so far, the takes done and their lengths."""

    def __init__(self, root: Path, plans: Iterator[TakePlan], target: float,
                 progress: Callable[[BootstrapProgress], None] | None):  # fmt: skip
        self.root = root
        self.plans = plans
        self.target = target
        self.progress = progress
        self.by_index: dict[int, TakePlan] = {}
        self.done: dict[int, float] = {}
        self.made = 0
        self.skipped = 0

    def prefix(self) -> int | None:
        """Last index of the shortest complete prefix reaching the target, if there is one."""
        total, k = 0.0, 0
        while k in self.done:
            total += self.done[k]
            if total >= self.target:
                return k
            k += 1
        return None

    def report(self, plan: TakePlan, take_s: float, compute_s: float) -> None:
        if self.progress is not None:
            total = min(sum(self.done.values()), self.target)
            self.progress(BootstrapProgress(plan.take_id, total, self.target, self.made,
                                            self.skipped, take_s, compute_s))  # fmt: skip

    def next_plan(self) -> TakePlan | None:
        """The next plan that still needs work (takes on disk are counted and skipped)."""
        while True:
            plan = next(self.plans)
            self.by_index[plan.index] = plan
            meta = take_done(self.root, plan.take_id)
            if meta is None:
                return plan
            self.done[plan.index] = float(meta["duration_s"])
            self.skipped += 1
            self.report(plan, self.done[plan.index], 0.0)
            if self.prefix() is not None:
                return None

    def in_process(self, resources: Resources, window: WindowSpec) -> None:
        """Generate the takes one after the other in this process."""
        while self.prefix() is None:
            plan = self.next_plan()
            if plan is None:
                break
            t0 = time.perf_counter()
            record = generate_take(plan, resources)
            write_take(self.root, record, window)
            self.done[plan.index] = record.motion.duration
            self.made += 1
            self.report(plan, self.done[plan.index], time.perf_counter() - t0)

    def on_pool(self, workers: int, speaker: SpeakerFactory, config: BootstrapConfig,
                window: WindowSpec) -> None:  # fmt: skip
        """Generate takes on `workers` processes, keeping about two takes per worker queued."""
        warm_numba_cache()  # the workers then load librosa's kernels, none writes them
        ctx = multiprocessing.get_context("spawn")  # no forked copies of threads or sessions
        initargs = (speaker, config.voice, config.library)
        with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=initargs) as pool:  # fmt: skip
            running: dict[Future, TakePlan] = {}
            exhausted = False
            while self.prefix() is None:
                estimate = sum(self.done.values()) + sum(p.estimate_s for p in running.values())
                while not exhausted and len(running) < 2 * workers and (
                        estimate < self.target or not running):  # fmt: skip
                    plan = self.next_plan()
                    if plan is None:
                        exhausted = True
                        break
                    job = pool.submit(_work, plan, str(self.root), (window.length, window.hop))
                    running[job] = plan
                    estimate += plan.estimate_s
                if self.prefix() is not None or not running:
                    break
                finished, _ = wait(list(running), return_when=FIRST_COMPLETED)
                for fut in finished:
                    plan = running.pop(fut)
                    index, _, duration, _, compute = fut.result()
                    self.done[index] = duration
                    self.made += 1
                    self.report(plan, duration, compute)
            for fut in running:
                fut.cancel()


# ----------------------------------------------------------------------------- the corpus


def _sha256_text(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _resolved(path: str | Path | None) -> str | None:
    return str(Path(path).expanduser().resolve()) if path else None


def _corpus_config(config: BootstrapConfig) -> dict:
    """The config the corpus records (a rerun with another one is refused)."""
    sentence_file = Path(config.sentences) if config.sentences else SENTENCE_FILE
    return {**asdict(config), "take_seconds": list(config.take_seconds),
            "sentences_sha256": _sha256_text(sentence_file)}  # fmt: skip


def _finish(run: _Run, config: BootstrapConfig, cfg: dict, window: WindowSpec,
            sentences: int, t_start: float) -> BootstrapResult:  # fmt: skip
    """Write the manifest of the plan's shortest prefix that reaches the target."""
    last = run.prefix()
    if last is None:
        raise BootstrapError("the take plan ended before the corpus reached its length")
    ids = [run.by_index[k].take_id for k in range(last + 1)]
    manifest = finish_corpus(
        run.root, "bootstrap", cfg, window, ids,
        extra={"bootstrap": {"sentences": sentences, "voice": Path(
            config.voice).name if config.voice else DEFAULT_VOICE_LABEL,
            "library": config.library or "built-in"}},
    )  # fmt: skip
    m = json.loads(manifest.read_text())
    return BootstrapResult(run.root, ids, sum(run.done[k] for k in range(last + 1)) / 60.0,
                           run.made, run.skipped, time.perf_counter() - t_start, manifest,
                           m["splits"])  # fmt: skip


def bootstrap(
    out: str | Path,
    minutes: float = 60.0,
    seed: int = 0,
    *,
    speaker: SpeakerFactory | None = None,
    workers: int | None = None,
    take_seconds: tuple[float, float] = (30.0, 70.0),
    window: WindowSpec | None = None,
    voice: str | Path | None = None,
    library: str | Path | None = None,
    sentences: str | Path | None = None,
    progress: Callable[[BootstrapProgress], None] | None = None,
    resources: Resources | None = None,
) -> BootstrapResult:
    """Generate (or resume) the bootstrap corpus in `out`; see the module docstring.

    `speaker(voice)` builds the speech of the takes (`voice`: a voice file, None: the speaker's
    default) in each worker. `resources` (loaded with a speaker for the same voice and the same
    library) saves loading them again when `workers` is 1, e.g. in tests, and then `speaker` may
    be left out; worker processes always load their own.
    """
    t_start = time.perf_counter()
    window = window or WindowSpec()
    config = BootstrapConfig(
        minutes=float(minutes), seed=int(seed), take_seconds=tuple(map(float, take_seconds)),
        window=window.length, hop=window.hop, voice=_resolved(voice), library=_resolved(library),
        sentences=_resolved(sentences),
    )  # fmt: skip
    workers = max(1, int(workers if workers is not None else min(2, os.cpu_count() or 1)))
    if speaker is None and (workers > 1 or resources is None):
        raise BootstrapError("bootstrap needs a speaker factory (or, with one worker, resources)")
    text = load_sentences(config.sentences)
    cfg = _corpus_config(config)
    root = start_corpus(out, "bootstrap", cfg)
    run = _Run(root, plan_takes(config, text), config.minutes * 60.0, progress)
    if workers == 1:
        run.in_process(resources or Resources.load(speaker(config.voice), config.library), window)
    else:
        run.on_pool(workers, speaker, config, window)
    return _finish(run, config, cfg, window, len(text), t_start)
