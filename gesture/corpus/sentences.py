"""The bootstrap corpus's text: the sentence file and its per-split sentence pools.

Owns the packaged sentence file (gesture/corpus/data/bootstrap_sentences.txt, written for
g1talk) and the rules for reading one: one sentence a line, `#` comments and blank lines
skipped, whitespace collapsed, no sentence twice (case-insensitive). `sentence_pools` splits the
sentences into disjoint train/validation/test pools fixed by the seed, so no sentence is spoken
in two splits. `BootstrapError` is the bootstrap generator's error for bad input.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from control.errors import UserError

SENTENCE_FILE = Path(__file__).parent / "data" / "bootstrap_sentences.txt"
MIN_SENTENCES = 400  # the packaged file holds at least this many


class BootstrapError(UserError):
    """Bad input to the bootstrap generator (sentence file, settings)."""


def load_sentences(path: str | Path | None = None) -> list[str]:
    """Sentences of a text file, one per line (`#` comments and blank lines skipped)."""
    path = Path(path).expanduser() if path is not None else SENTENCE_FILE
    if not path.is_file():
        raise BootstrapError(f"sentence file not found: {path}")
    seen: dict[str, int] = {}
    out = []
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        text = " ".join(line.split())
        if not text or text.startswith("#"):
            continue
        key = text.lower()
        if key in seen:
            raise BootstrapError(f"{path}:{number}: repeats the sentence of line {seen[key]}")
        seen[key] = number
        out.append(text)
    if not out:
        raise BootstrapError(f"{path} has no sentences")
    return out


def sentence_pools(sentences: Sequence[str], seed: int) -> dict[str, list[str]]:
    """Disjoint train/validation/test pools (80/10/10, at least one each from three on)."""
    n = len(sentences)
    order = np.random.default_rng([seed, 7]).permutation(n)
    n_val = max(1, round(0.1 * n)) if n >= 3 else 0
    n_test = max(1, round(0.1 * n)) if n >= 3 else 0
    pools = {
        "validation": [sentences[k] for k in order[:n_val]],
        "test": [sentences[k] for k in order[n_val : n_val + n_test]],
        "train": [sentences[k] for k in order[n_val + n_test :]],
    }
    for split in ("validation", "test"):
        if not pools[split]:
            pools[split] = pools["train"]  # fewer than 3 sentences: nothing to hold out
    return pools
