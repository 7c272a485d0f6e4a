"""The words of a reply as retrieval sees them: tokens, clauses, stems, timings, anchor words.

Contract:
- `clean_input` turns any input (None, control characters, odd Unicode) into plain text;
  every other function here expects text that went through it.
- `words_of` gives the words (letters and digits, with inner ' and -) with character spans in
  the turn's text; `split_clauses` gives the clauses as spans of the same text, so a token
  belongs to the clause whose span holds its start.
- `stem` is the project's one English stemmer (no NLP package): rising/rises/rise and
  taller/tall meet. Lexical matching compares `content_stems`, the stems of the words that
  are not in `STOPWORDS`.
- `align` maps the text's tokens onto the spoken words of the voice (which rewrites some, such
  as numbers), and `word_times` gives each token a time: its spoken word's stress time, or a
  speech-rate estimate when there are no timings.
- `anchor_index` picks the word of a clause that carries a label's meaning.
"""

from __future__ import annotations

import difflib
import math
import re
import unicodedata
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

_WORD = re.compile(r"[^\W_]+(?:['’\-][^\W_]+)*")
_SENTENCE_END = re.compile(r"[.!?;:…]+|\n+|\s[-–—]+\s|[–—]")
_COMMA = re.compile(r",")
STOPWORDS = frozenset("""
a an the and or but if then so than that this these those there here is are was were be been
being am do does did doing have has had having i me my mine myself we us our ours you your
yours he him his she her hers it its they them their what which who whom whose when where why
how all any both each few more most other some such no nor not only own same too very can will
just should would could may might must shall of at by for with about against between into
through during before after above below to from up down in out on off over under again further
once s t don't i'm it's that's let's can't won't isn't aren't wasn't weren't i've i'll i'd
you're you've you'll we're we've they're oh well yes yeah okay ok really also even still now
get got go going one
""".split())  # noqa: SIM905 - a word list reads better as text


@dataclass(frozen=True)
class Token:
    text: str
    start: int  # character offsets in the turn's text
    end: int


@dataclass(frozen=True)
class Span:
    """A clause (or a part of one) of the turn's text."""

    text: str
    start: int
    end: int


class TimedWord(Protocol):
    """A spoken word with times (the voice's word timings have these fields)."""

    text: str
    start: float
    end: float
    stress_time: float


def clean_input(text: str | None) -> str:
    """Any input becomes plain text: NFKC, no control characters (a None is empty)."""
    if text is None:
        return ""
    text = unicodedata.normalize("NFKC", str(text))
    return "".join(ch if ch == "\n" or unicodedata.category(ch)[0] != "C" else " " for ch in text)


def words_of(text: str) -> list[Token]:
    """The words of a text with their character spans (letters, digits, inner ' and -)."""
    return [Token(m.group(0), m.start(), m.end()) for m in _WORD.finditer(text)]


def stem(word: str) -> str:
    """A crude English stem so that rising/rises/rise and taller/tall meet (no NLP package)."""
    w = word.lower().replace("’", "'")
    w = w.split("'")[0] if w.endswith(("'s", "'re", "'ve", "'ll", "'d", "'m")) else w
    for suffix, keep in (("iest", 4), ("ies", 4), ("ness", 5), ("ment", 5), ("ingly", 6),
                         ("edly", 5), ("ing", 4), ("est", 5), ("ers", 5), ("ed", 4), ("er", 4),
                         ("ly", 4), ("es", 4), ("s", 4)):  # fmt: skip
        if w.endswith(suffix) and len(w) >= keep + len(suffix) - 1:
            w = w[: -len(suffix)]
            if suffix in ("ies", "iest"):
                w += "y"
            break
    if len(w) > 3 and w[-1] == w[-2] and w[-1] not in "aeiouls":  # running -> runn -> run
        w = w[:-1]
    return w.rstrip("e") if len(w) > 4 else w


def content_stems(tokens: Sequence[Token]) -> list[str]:
    """Stems of the words that are not function words (what lexical matching compares)."""
    return [stem(t.text) for t in tokens if t.text.lower() not in STOPWORDS]


def split_clauses(text: str, max_clauses: int, comma_words: int = 0) -> list[Span]:
    """Clauses at . ! ? ; : dashes and line breaks (and at commas between two pieces of at least
    `comma_words` words, if that is > 0); only spans with a word in them."""
    cuts, start = [], 0
    for m in _SENTENCE_END.finditer(text):
        cuts.append((start, m.end()))
        start = m.end()
    cuts.append((start, len(text)))
    if comma_words > 0:
        cuts = [piece for a, b in cuts for piece in _comma_pieces(text, a, b, comma_words)]
    out = []
    for a, b in cuts:
        piece = text[a:b]
        if _WORD.search(piece):
            lead = len(piece) - len(piece.lstrip())
            out.append(Span(piece.strip(), a + lead, a + lead + len(piece.strip())))
        if len(out) >= max_clauses:
            break
    return out


def _comma_pieces(text: str, a: int, b: int, min_words: int) -> list[tuple[int, int]]:
    """Split text[a:b] at commas where both sides keep at least `min_words` words."""
    commas = [a + m.start() for m in _COMMA.finditer(text[a:b])]
    out, start = [], a
    for c in commas:
        rest = text[c + 1 : b]
        if len(words_of(text[start:c])) >= min_words and len(words_of(rest)) >= min_words:
            out.append((start, c + 1))
            start = c + 1
    out.append((start, b))
    return out


# ----------------------------------------------------------------------------- spoken words


def word_times(tokens: list[Token], words: Sequence[TimedWord] | None, spoken: list[int],
               rate: float) -> tuple[list[float], float]:  # fmt: skip
    """A time for each token of the text (its spoken word's stress time, or an estimate from
    the speech rate) and the length of the turn in seconds."""
    if not tokens:
        return [], 0.0
    if not words:
        return [i / rate for i in range(len(tokens))], len(tokens) / rate
    times = [float(words[j].stress_time) for j in spoken]
    duration = float(words[-1].end) - float(words[0].start)
    return times, max(duration, 0.0)


def _norm(word: str) -> str:
    return "".join(ch for ch in word.lower() if ch.isalnum())


def align(tokens: list[Token], words: Sequence[TimedWord]) -> list[int]:
    """For each token of the text, the index of the spoken word it is (TTS rewrites some)."""
    a = [_norm(t.text) for t in tokens]
    b = [_norm(str(w.text)) for w in words]
    mapping: list[int | None] = [None] * len(a)
    matcher = difflib.SequenceMatcher(a=a, b=b, autojunk=False)
    for block in matcher.get_matching_blocks():
        for k in range(block.size):
            mapping[block.a + k] = block.b + k
    # Unmatched tokens (numbers said as words, ...) take the proportional position.
    n = max(len(b) - 1, 0)
    out = []
    for i, j in enumerate(mapping):
        out.append(j if j is not None else min(n, round(i * len(b) / max(len(a), 1))))
    return out


# ----------------------------------------------------------------------------- anchor words


def anchor_index(tokens: Sequence[Token], span_start: int, contrib: np.ndarray,
                 offsets: np.ndarray, keywords: Collection[str]) -> int:  # fmt: skip
    """Index into `tokens` (the words of one clause) of the word that carries a label's meaning.

    `contrib` is each wordpiece's share of the clause's pooled similarity with the label's
    best-matching text (the mean-pooled embedding is a sum over wordpieces, so this is the
    score's own attribution), `offsets` the wordpieces' character spans in the clause (which
    starts at `span_start` of the turn's text). A keyword of the label wins, then any content
    word; attribution breaks ties.
    """
    if not tokens:
        return 0
    best, best_key = 0, None
    for wi, tok in enumerate(tokens):
        a, b = tok.start - span_start, tok.end - span_start
        inside = (offsets[:, 0] >= a) & (offsets[:, 1] <= b) & (
            offsets[:, 1] > offsets[:, 0])  # fmt: skip
        value = float(contrib[inside].max()) if inside.any() else -math.inf
        key = (stem(tok.text) in keywords, tok.text.lower() not in STOPWORDS, value)
        if best_key is None or key > best_key:
            best, best_key = wi, key
    return best
