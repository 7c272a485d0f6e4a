"""Meaning cues: which spoken words call for which gesture of the library.

Owns the matching of a take's words to library labels. Cues come from the library's own
metadata: each label's meaning phrases (weight 3), its tags and label words (2), and a small
lexicon of everyday words for those keywords, written for g1talk (one weight below the keyword
it stands for); form tags ("two-handed", "palm") and body-part label words are never cues.
Words and cue phrases are compared after `_cue_key`, a light suffix rule of this module.
`match_cues` returns non-overlapping matches, longer phrases first, with the labels of the
highest weight for each span.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gesture.library import GestureLibrary

# Tags that describe a gesture's form, not what it means: never a cue.
FORM_TAGS = frozenset({
    "social", "one-handed", "two-handed", "whole-body", "self-touch", "deictic", "open",
    "closed", "space", "palm", "stance", "beat", "energy", "time", "self", "size", "emphasis",
})  # fmt: skip
# Label words that name body parts or shapes ("PALMS UP-HIGH"), or are too common to mean the
# gesture ("waves" on a beach is no greeting).
LABEL_STOP = frozenset({
    "hand", "hands", "arm", "arms", "palm", "palms", "chest", "point", "listener", "forefinger",
    "shoulders", "fold", "lower", "up", "high", "raise", "shape", "level", "self", "clasp",
    "temple", "touch", "head", "chin", "support", "wrist", "check", "time", "measure", "down",
    "fingers", "fist", "scratch", "akimbo", "wave", "high-level",
})  # fmt: skip
DEICTIC = frozenset({"you", "your", "yourself", "me", "myself", "mine", "i"})
# Everyday words for the library's own keywords (its meanings and tags), written for g1talk;
# a gesture is still chosen by its metadata: these only widen what counts as saying it.
LEXICON: dict[str, tuple[str, ...]] = {
    "greeting": ("hello", "hi", "hey there", "good morning", "greetings", "nice to meet you"),
    "farewell": ("goodbye", "bye", "see you", "take care"),
    "thanks": ("thank", "thanks", "appreciate"),
    "gratitude": ("grateful",),
    "respect": ("honour", "honor", "respect"),
    "me": ("me", "mine"),
    "direction": ("that way", "turn left", "turn right", "over there"),
    "whatever": ("whatever", "does not matter", "do not mind"),
    "i don't know": ("do not know", "don't know", "not sure", "no idea", "who knows"),
    "skeptical": ("doubt", "not convinced", "suspicious"),
    "annoyed": ("angry", "annoyed", "frustrating"),
    "stop": ("stop", "wait", "halt", "not allowed"),
    "calm down": ("calm down", "relax", "slow down", "do not worry", "easy"),
    "calm": ("calm",),
    "here you go": ("here you go", "take this"),
    "offer": ("offer", "give"),
    "please": ("please", "begging"),
    "vast": ("vast", "huge", "enormous", "massive", "giant"),
    "growth": ("grow", "grew", "growing", "growth"),
    "everything": ("everything", "everyone", "everybody", "whole"),
    "separate": ("separate", "apart", "split", "different", "divide"),
    "together": ("together", "join", "joined", "unite", "both"),
    "fair": ("fair", "balance", "weigh", "compare", "on one hand", "other hand"),
    "enough": ("enough", "final", "out of the question", "absolutely not"),
    "determination": ("determined", "must", "promise", "never give up", "strong"),
    "victory": ("won", "win", "winning", "victory", "we did it", "hooray"),
    "over here": ("over here", "hey you", "pay attention", "attention"),
    "well done": ("well done", "bravo", "congratulations", "great job"),
    "cold": ("cold", "freezing", "hug", "shaking"),
    "love": ("love", "sincerely", "heart", "with all my heart"),
    "idea": ("idea", "realized", "realize", "i get it", "aha"),
    "confused": ("confused", "strange", "puzzled", "weird", "wonder"),
    "thinking": ("think", "thinking", "hmm", "consider", "ponder", "let me think"),
    "hurry": ("hurry", "late", "quick", "running late", "no time", "look at the time"),
    "tall": ("tall", "taller", "tower", "high"),
    "small": ("small", "tiny", "little", "low"),
    "this big": ("this big", "big", "wide", "large"),
    "boom": ("boom", "exploded", "explode", "wow", "suddenly"),
    "surprise": ("surprise", "surprised", "surprisingly"),
    "falling": ("falling", "fell", "dropped", "drop", "decline", "went down"),
    "increase": ("increase", "rising", "rose", "rise", "went up", "higher", "doubled"),
    "let me explain": ("explain", "basically", "the reason", "in other words"),
    "present": ("here it is", "ta da", "present", "introduce", "new design"),
    "come here": ("come here", "come closer", "follow me", "join us"),
}
_TOKEN = re.compile(r"[a-z0-9]+(?:'[a-z]+)?")
_SUFFIXES = ("ings", "ing", "edly", "ed", "es", "s")


def _cue_key(token: str) -> str:
    """The form a word takes for cue matching: thanks/thank, stopped/stop, explodes/explode
    share one. This rule, not gesture.retrieval's stemmer, decides which words call for which
    library gesture in the bootstrap corpus; another rule would change the corpus."""
    for suffix in _SUFFIXES:
        if token.endswith(suffix) and len(token) - len(suffix) >= 3 and not (
                suffix == "s" and token.endswith("ss")):  # fmt: skip
            token = token[: -len(suffix)]
            if suffix in ("ing", "ings", "ed") and len(token) >= 4 and token[-1] == token[-2] \
                    and token[-1] not in "lsz":  # fmt: skip
                token = token[:-1]  # stopp -> stop
            break
    if token.endswith("e") and len(token) >= 5:
        token = token[:-1]  # welcome/welcoming, explode/exploding
    return token


def _cue_tokens(text: str) -> list[str]:
    """The cue keys of a text's words, in order (hyphenated words count as two)."""
    return [_cue_key(t) for t in _TOKEN.findall(text.lower().replace("-", " "))]


@dataclass(frozen=True)
class Cue:
    """Words that call for a library label.

    weight: 3 a phrase of the label's meaning, 2 a tag or label word (or a lexicon word for a
    meaning phrase), 1 a lexicon word for a tag.
    """

    tokens: tuple[str, ...]
    label: str
    weight: int
    deictic: bool


def library_cues(library: GestureLibrary) -> list[Cue]:
    """Cues from every label's metadata (the first clip of a label speaks for all of them)."""
    best: dict[tuple[tuple[str, ...], str], int] = {}
    for label in library.labels:
        entry = library.lookup(label)[0]
        keys: list[tuple[str, int]] = []
        keys += [(p.strip(" !?.").lower(), 3) for p in entry.meaning.split(",")
                 if p.strip(" !?.") and p.strip(" !?.").lower() not in FORM_TAGS]  # fmt: skip
        keys += [(t.lower(), 2) for t in entry.tags if t.lower() not in FORM_TAGS]
        keys += [(w, 2) for w in re.split(r"\s+", label.lower())
                 if w not in LABEL_STOP and len(w) >= 3]  # fmt: skip
        for key, weight in keys:
            # A lexicon word ranks just below the metadata keyword it stands for.
            phrases = [(key, weight)] + [(x, weight - 1) for x in LEXICON.get(key, ())]
            for phrase, w in phrases:
                toks = tuple(_cue_tokens(phrase))
                if toks:
                    best[(toks, label)] = max(w, best.get((toks, label), 0))
    return [Cue(toks, label, w, len(toks) == 1 and toks[0] in DEICTIC)
            for (toks, label), w in sorted(best.items())]  # fmt: skip


@dataclass(frozen=True)
class CueMatch:
    first_word: int
    last_word: int  # inclusive
    labels: tuple[str, ...]  # the labels of the highest weight for this span
    weight: int
    deictic: bool
    phrase: str


def match_cues(words: Sequence[str], cues: Sequence[Cue]) -> list[CueMatch]:
    """Non-overlapping cue matches in a word sequence, longer phrases first."""
    flat: list[tuple[str, int]] = []
    for i, w in enumerate(words):
        flat += [(t, i) for t in _cue_tokens(w)]
    toks = [t for t, _ in flat]
    found: dict[tuple[int, int], list[Cue]] = {}
    for cue in cues:
        n = len(cue.tokens)
        for k in range(len(toks) - n + 1):
            if tuple(toks[k : k + n]) == cue.tokens:
                found.setdefault((k, k + n), []).append(cue)
    taken = np.zeros(len(toks), dtype=bool)
    out = []
    for (a, b), group in sorted(found.items(), key=lambda kv: (-(kv[0][1] - kv[0][0]), kv[0][0])):
        if taken[a:b].any():
            continue
        taken[a:b] = True
        top = max(c.weight for c in group)
        labels = tuple(sorted({c.label for c in group if c.weight == top}))
        out.append(CueMatch(flat[a][1], flat[b - 1][1], labels, top,
                            all(c.deictic for c in group), " ".join(toks[a:b])))  # fmt: skip
    return sorted(out, key=lambda m: m.first_word)
