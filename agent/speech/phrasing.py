"""Split normalized text into sentences, sentences into phrases, phrases into words.

Phrases are what synthesis streams: a sentence is cut at , ; : into pieces of at least
`MIN_PHRASE_WORDS` words, so the first audio of a long sentence comes early without the voice
stuttering over short fragments, and a piece longer than `MAX_PHRASE_WORDS` (a long unpunctuated
run) is cut at word boundaries into near-equal parts, so the work of every synthesis, gesture
and recording step stays bounded whatever the punctuation. `text_words` gives the words of a phrase as word timing names
them (punctuation stripped).
"""

from __future__ import annotations

from agent.speech.text_normalization import CLAUSE_PUNCT, SENTENCE_PUNCT


def _word_text(token: str) -> str:
    """A token without its clause and sentence punctuation and quote marks."""
    return token.strip(CLAUSE_PUNCT + SENTENCE_PUNCT + "'")


def split_sentences(text: str) -> list[str]:
    """Split normalized text after . ! ? (a lone initial like "J." does not end a sentence)."""
    sentences: list[str] = []
    current: list[str] = []
    for token in text.split():
        current.append(token)
        core = _word_text(token)
        if token[-1] in SENTENCE_PUNCT and not (len(core) == 1 and core.isupper()):
            sentences.append(" ".join(current))
            current = []
    if current:
        sentences.append(" ".join(current))
    return [s for s in sentences if any(ch.isalnum() for ch in s)]


MIN_PHRASE_WORDS = 3
MAX_PHRASE_WORDS = 18  # about 5 s of speech


def split_phrases(sentence: str, min_words: int = MIN_PHRASE_WORDS,
                  max_words: int = MAX_PHRASE_WORDS) -> list[str]:  # fmt: skip
    """Split a sentence at , ; : into phrases of at least `min_words` words each, and pieces
    over `max_words` at word boundaries.

    Shorter pieces stay with their neighbours so the voice does not stutter; phrase-sized
    chunks are what lets the first audio of a long sentence come early.
    """
    return [part for phrase in _clause_phrases(sentence, min_words)
            for part in _bounded(phrase, max_words)]  # fmt: skip


def _bounded(phrase: str, max_words: int) -> list[str]:
    """`phrase` in near-equal runs of at most `max_words` words (tokens without a word, such as
    a lone dash, stay with the word before them)."""
    tokens = phrase.split()
    n_words = sum(1 for t in tokens if _word_text(t))
    if n_words <= max_words:
        return [phrase]
    parts = -(-n_words // max_words)
    sizes = [n_words // parts + (i < n_words % parts) for i in range(parts)]
    out: list[list[str]] = [[]]
    words = 0
    for token in tokens:
        if _word_text(token):
            if words == sizes[len(out) - 1]:
                out.append([])
                words = 0
            words += 1
        out[-1].append(token)
    return [" ".join(run) for run in out]


def _clause_phrases(sentence: str, min_words: int) -> list[str]:
    """The sentence cut after , ; : into phrases of at least `min_words` words."""
    tokens = sentence.split()
    total = sum(1 for t in tokens if _word_text(t))
    phrases: list[str] = []
    current: list[str] = []
    words_in_current = 0
    words_done = 0
    for token in tokens:
        current.append(token)
        if _word_text(token):
            words_in_current += 1
        rest = total - words_done - words_in_current
        if token[-1] in CLAUSE_PUNCT and words_in_current >= min_words and rest >= min_words:
            phrases.append(" ".join(current))
            words_done += words_in_current
            current, words_in_current = [], 0
    if current:
        phrases.append(" ".join(current))
    return phrases


def text_words(phrase: str) -> list[str]:
    """The words of a phrase, punctuation stripped: the names `Word.text` carries."""
    return [w for w in (_word_text(t) for t in phrase.split()) if w]
