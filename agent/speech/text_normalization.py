"""Rewrite text into what piper says well: numbers, money, times and symbols as words, no emoji.

`normalize_text` expands abbreviations ("Dr." -> "Doctor"), acronyms, currency, percentages,
clock times, ordinals, years, decimals and plain numbers into words (space separated, so each
maps to one spoken word), drops emoji and other symbols, and ends the text with sentence
punctuation. It raises NothingToSayError when nothing speakable is left. `CLAUSE_PUNCT` and
`SENTENCE_PUNCT` are the punctuation it keeps, which the phrasing splits on.
"""

from __future__ import annotations

import re
import unicodedata

from agent.speech.errors import NothingToSayError

_ONES = (
    "zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen "
    "fifteen sixteen seventeen eighteen nineteen"
).split()
_TENS = "_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()
_SCALES = ("", "thousand", "million", "billion", "trillion")
_ORDINAL_IRREGULAR = {
    "one": "first",
    "two": "second",
    "three": "third",
    "five": "fifth",
    "eight": "eighth",
    "nine": "ninth",
    "twelve": "twelfth",
}


def _below_thousand(n: int) -> list[str]:
    words: list[str] = []
    hundreds, rest = divmod(n, 100)
    if hundreds:
        words += [_ONES[hundreds], "hundred"]
    if rest >= 20:
        tens, ones = divmod(rest, 10)
        words.append(_TENS[tens])
        if ones:
            words.append(_ONES[ones])
    elif rest or not words:
        words.append(_ONES[rest])
    return words


def number_to_words(n: int) -> str:
    """Cardinal number in words, space separated so each word maps to one spoken word."""
    if n < 0:
        return "minus " + number_to_words(-n)
    if n == 0:
        return "zero"
    if n >= 1000 ** len(_SCALES):
        return " ".join(_ONES[int(d)] for d in str(n))
    words: list[str] = []
    for power in range(len(_SCALES) - 1, -1, -1):
        part, n = divmod(n, 1000**power)
        if part:
            words += _below_thousand(part)
            if _SCALES[power]:
                words.append(_SCALES[power])
    return " ".join(words)


def year_to_words(n: int) -> str:
    """1100-2099 the way years are said ("nineteen ninety nine", "two thousand five")."""
    if 2000 <= n <= 2009 or n % 1000 == 0:
        return number_to_words(n)
    high, low = divmod(n, 100)
    if low == 0:
        return number_to_words(high) + " hundred"
    return number_to_words(high) + (" oh " if low < 10 else " ") + number_to_words(low)


def ordinal_to_words(n: int) -> str:
    words = number_to_words(n).split()
    last = words[-1]
    if last in _ORDINAL_IRREGULAR:
        words[-1] = _ORDINAL_IRREGULAR[last]
    elif last.endswith("y"):
        words[-1] = last[:-1] + "ieth"
    else:
        words[-1] = last + "th"
    return " ".join(words)


def _decimal_to_words(integer: str, fraction: str) -> str:
    head = number_to_words(int(integer)) if integer else "zero"
    return head + " point " + " ".join(_ONES[int(d)] for d in fraction)


def _plain_number(token: str) -> str:
    if "." in token:
        integer, fraction = token.split(".", 1)
        return _decimal_to_words(integer, fraction)
    n = int(token)
    if len(token) == 4 and 1100 <= n <= 2099:
        return year_to_words(n)
    if len(token) > 1 and token.startswith("0"):
        # Codes and zero-padded numbers ("007") are read digit by digit.
        return " ".join(_ONES[int(d)] for d in token)
    return number_to_words(n)


_CURRENCY = {
    "$": ("dollar", "dollars", "cent", "cents"),
    "€": ("euro", "euros", "cent", "cents"),
    "£": ("pound", "pounds", "penny", "pence"),
}
_SCALE_WORD = r"(?:\s+(thousand|million|billion|trillion))?"


def _money(match: re.Match) -> str:
    one, many, sub_one, sub_many = _CURRENCY[match.group(1)]
    integer, fraction, scale = match.group(2), match.group(3), match.group(4)
    if scale:
        amount = _decimal_to_words(integer, fraction) if fraction else number_to_words(int(integer))
        return f" {amount} {scale} {many} "
    units = int(integer)
    parts: list[str] = []
    if fraction and len(fraction) <= 2:
        cents = int(fraction.ljust(2, "0"))
        if units:
            parts.append(f"{number_to_words(units)} {one if units == 1 else many}")
        if cents:
            parts.append(f"{number_to_words(cents)} {sub_one if cents == 1 else sub_many}")
        return " " + " and ".join(parts or [f"zero {many}"]) + " "
    if fraction:
        return f" {_decimal_to_words(integer, fraction)} {many} "
    return f" {number_to_words(units)} {one if units == 1 else many} "


def _acronym(match: re.Match) -> str:
    """ "U.S." -> "U S"; keep one final dot when a new sentence follows."""
    letters = " ".join(ch for ch in match.group(0) if ch.isalpha())
    rest = match.string[match.end() :]
    return letters + ("." if re.match(r"\s+[A-Z]|\s*$", rest) else "")


def _clock(match: re.Match) -> str:
    hour, minute = int(match.group(1)), int(match.group(2))
    if minute == 0:
        return f" {number_to_words(hour)} o'clock "
    sep = " oh " if minute < 10 else " "
    return f" {number_to_words(hour)}{sep}{number_to_words(minute)} "


# (pattern, words, ignore case): expanded before sentence splitting so their dots end nothing.
_ABBREVIATIONS = (
    (r"\bMr\.", "Mister", False),
    (r"\bMrs\.", "Missus", False),
    (r"\bMs\.", "Miz", False),
    (r"\bDr\.", "Doctor", False),
    (r"\bProf\.", "Professor", False),
    (r"\bJr\.", "Junior", False),
    (r"\bSr\.", "Senior", False),
    (r"\be\.g\.", "for example", True),
    (r"\bi\.e\.", "that is", True),
    (r"\betc\.", "et cetera", True),
    (r"\bvs\.", "versus", True),
    (r"\bapprox\.", "approximately", True),
    (r"\bNo\.(?=\s*\d)", "number", False),
)

_SYMBOL_WORDS = {
    "&": " and ",
    "@": " at ",
    "+": " plus ",
    "=": " equals ",
    "%": " percent ",
    "×": " times ",
    "€": " euros ",
    "£": " pounds ",
    "$": " dollars ",
}
CLAUSE_PUNCT = ",;:"
SENTENCE_PUNCT = ".!?"
_KEEP_PUNCT = set(CLAUSE_PUNCT + SENTENCE_PUNCT + "'")
# Zero-width joiners, variation selectors and keycap marks glue emoji together; drop them too.
_INVISIBLE = {"\u200d", "\u200c", "\ufe0e", "\ufe0f", "\u20e3"}


def _is_pictograph(ch: str) -> bool:
    cat = unicodedata.category(ch)
    return cat in ("So", "Sk", "Cs", "Co", "Cn", "Cf") or ch in _INVISIBLE


def normalize_text(text: str) -> str:
    """Rewrite text into what piper says well: numbers and symbols as words, no emoji.

    Raises NothingToSayError when nothing speakable is left.
    """
    if text is None or not text.strip():
        raise NothingToSayError("nothing to say: the text is empty")
    original = text
    s = unicodedata.normalize("NFKC", text)
    s = s.replace("\u2019", "'").replace("\u2018", "'").replace("`", "'")
    s = s.replace("°", " degrees ")  # a symbol category, so say it before emoji are dropped
    s = "".join(" " if _is_pictograph(ch) else ch for ch in s)
    s = re.sub(r"(?:\.[ \t]*){2,}", ", ", s)  # ellipsis: a pause, not a sentence end
    # Line breaks and list bullets in an LLM reply are sentence breaks.
    s = re.sub(r"\s*\n\s*[-*•]?\s*", ". ", s.strip())
    for pattern, words, ignore_case in _ABBREVIATIONS:
        s = re.sub(pattern, words, s, flags=re.IGNORECASE if ignore_case else 0)
    s = re.sub(r"\b(?:[A-Za-z]\.){2,}", _acronym, s)
    s = re.sub(r"\s+[-–—]+\s+|—|–", ", ", s)  # dashes between clauses
    s = re.sub(r"(\d),(?=\d{3}\b)", r"\1", s)  # 1,000,000 -> 1000000
    s = re.sub(r"([$€£])\s?(\d+)(?:\.(\d+))?" + _SCALE_WORD, _money, s)
    s = re.sub(r"(\d+(?:\.\d+)?)\s?%", r"\1 percent", s)
    s = re.sub(r"(\d)\s*([AaPp])\.?[Mm]\.?(?=\W|$)", lambda m: f"{m.group(1)} {m.group(2)} m", s)
    s = re.sub(r"\b(\d{1,2}):(\d{2})\b", _clock, s)
    s = re.sub(
        r"\b(\d+)(st|nd|rd|th)\b", lambda m: " " + ordinal_to_words(int(m.group(1))) + " ", s
    )
    s = re.sub(r"(\d)\s*-\s*(?=\d)", r"\1 to ", s)  # ranges: 3-5
    s = re.sub(r"(?:(?<=\s)|^)-(?=\d)", "minus ", s)
    s = re.sub(r"#(?=\d)", " number ", s)
    # Split letter-digit runs so "G1" is said "G one" and each piece is its own word.
    s = re.sub(r"(?<=[^\W\d_])(?=\d)|(?<=\d)(?=[^\W\d_])", " ", s)
    s = re.sub(r"\d+(?:\.\d+)?", lambda m: " " + _plain_number(m.group(0)) + " ", s)
    for symbol, words in _SYMBOL_WORDS.items():
        s = s.replace(symbol, words)
    # Hyphens and slashes join words; piper reads the parts alone just as well.
    s = re.sub(r"(?<=\w)[-/_](?=\w)", " ", s)
    out = []
    for ch in s:
        cat = unicodedata.category(ch)
        if ch.isalnum() or ch.isspace() or ch in _KEEP_PUNCT or cat.startswith("M"):
            out.append(ch)
        else:
            out.append(" ")  # brackets, quotes, markdown and other symbols
    s = "".join(out)
    s = re.sub(r"\s+([,;:.!?])", r"\1", s)
    s = re.sub(r"([,;:])[,;:.!?\s]*(?=[.!?])", "", s)  # "word,." -> "word."
    s = re.sub(r"([.!?])[.!?]+", lambda m: "?" if "?" in m.group(0) else m.group(1), s)
    s = re.sub(r"([,;:])[,;:]+", r"\1", s)
    s = re.sub(r"(^|\s)'+|'+(?=\s|$|[,;:.!?])", r"\1", s)  # quote marks, not apostrophes
    s = re.sub(r"\s+", " ", s).strip(" ,;:")
    s = re.sub(r"^[.!?,;:\s]+", "", s)
    if not any(ch.isalnum() for ch in s):
        shown = original.strip()
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        raise NothingToSayError(
            f"nothing to say: {shown!r} has no speakable words (emoji and symbols are skipped)"
        )
    if s[-1] not in SENTENCE_PUNCT:
        s += "."
    return s

