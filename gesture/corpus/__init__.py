"""Training data of the gesture models: paired speech-motion corpora.

- dataset: the on-disk corpus format (shards, take metadata, manifest) and `Corpus`, the reader
  every training command uses; corpus statistics (arm-speed strokes against accents);
- bootstrap: the project's own corpus, generated from text (sentences, plan, speech, take,
  composer with rest, semantic and beats); the caller passes the speech in as a `TakeSpeaker`;
- from_mocap: a corpus from a user's paired BVH + WAV takes (`data prepare`);
- plots: a picture of one training window.

Other packages import from here; modules of this package import each other directly.
"""

from gesture.corpus.bootstrap import BootstrapProgress, BootstrapResult, bootstrap
from gesture.corpus.composer import ComposedMotion, Composer
from gesture.corpus.cues import Cue, CueMatch, library_cues, match_cues
from gesture.corpus.dataset import (
    BEAT_SIGMA,
    ON_BEAT,
    SPLITS,
    WINDOW_HOP,
    WINDOW_LENGTH,
    Corpus,
    CorpusError,
    SplitStats,
    Take,
    TakeInfo,
    TakeRecord,
    Windows,
    WindowSpec,
    arm_speed,
    assign_splits,
    corpus_stats,
    finish_corpus,
    start_corpus,
    stroke_peaks,
    write_take,
)
from gesture.corpus.from_mocap import (
    Pair,
    PrepareConfig,
    PrepareError,
    PrepareProgress,
    PrepareResult,
    find_pairs,
    prepare_corpus,
    read_textgrid,
)
from gesture.corpus.plan import BootstrapConfig, TakePlan, plan_takes
from gesture.corpus.plots import PlotError, plot_window
from gesture.corpus.resources import Resources
from gesture.corpus.sentences import MIN_SENTENCES, SENTENCE_FILE, BootstrapError, load_sentences
from gesture.corpus.speech import (
    SentenceVoice,
    SpeakerFactory,
    SpokenSentence,
    SpokenWord,
    StressedWord,
    TakeSpeaker,
)
from gesture.corpus.take import generate_take, recompose_take

__all__ = [
    "BEAT_SIGMA",
    "MIN_SENTENCES",
    "ON_BEAT",
    "SENTENCE_FILE",
    "SPLITS",
    "WINDOW_HOP",
    "WINDOW_LENGTH",
    "BootstrapConfig",
    "BootstrapError",
    "BootstrapProgress",
    "BootstrapResult",
    "ComposedMotion",
    "Composer",
    "Corpus",
    "CorpusError",
    "Cue",
    "CueMatch",
    "Pair",
    "PlotError",
    "PrepareConfig",
    "PrepareError",
    "PrepareProgress",
    "PrepareResult",
    "Resources",
    "SentenceVoice",
    "SpeakerFactory",
    "SplitStats",
    "SpokenSentence",
    "SpokenWord",
    "StressedWord",
    "Take",
    "TakeInfo",
    "TakePlan",
    "TakeRecord",
    "TakeSpeaker",
    "WindowSpec",
    "Windows",
    "arm_speed",
    "assign_splits",
    "bootstrap",
    "corpus_stats",
    "find_pairs",
    "finish_corpus",
    "generate_take",
    "library_cues",
    "load_sentences",
    "match_cues",
    "plan_takes",
    "plot_window",
    "prepare_corpus",
    "read_textgrid",
    "recompose_take",
    "start_corpus",
    "stroke_peaks",
    "write_take",
]
