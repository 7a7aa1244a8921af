"""A subgoals section as models write it, split into one step per clause.

Numbering comes as ``1:``, ``1.``, ``1)``, ``1 -``, ``1、``, ``Step 1:`` or ``Step one:``;
unnumbered steps come one per line, separated by ``;``, ``、`` or ``。``, or as prose: sentences
and sequence words ("First, grasp the soup. Then place it in the basket."). Each step loses its
sequence words, a leading "the robot should" / "I will", and parenthetical remarks, and "start by
grasping" becomes "grasp". Nothing here drops a step for its script: Chinese steps stay text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from bridgelang.text.plan import ACTIONS, plain_words, split_numbered

NUMBER_WORDS = ("one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")
HEADS = tuple(sorted({a.split()[0] for a in ACTIONS}))  # the first word of every known action
_HEAD = "|".join(HEADS)
_SUBJECTS = r"(?:the\s+robot|the\s+arm|robot|i|we|you|it)"

_STEP_WORD = re.compile(rf"(?i)\bstep\s+({'|'.join(NUMBER_WORDS)})\b\s*[:.)\-]?\s*")
_STEP = re.compile(r"(?i)\bstep\s*(\d{1,6})\s*[:.)\-]?\s*")
_LINE_NUM = re.compile(r"(?m)^\s*(\d{1,6})\s*[.)\-]\s+")
_INLINE_NUM = re.compile(r"(?:(?<=\s)|^)(\d{1,6})[.)]\s+")
_CJK_NUM = re.compile(r"(?:(?<=[\s;,。])|^)(\d{1,6})\s*(?:[、)]|\.(?=[^\W\d]))\s*")  # 1、 1)x 1.x
_SPACED = re.compile(r"(?:(?<=[\s;,。.])|^)(\d{1,3})\s+(?::\s*|-\s+)")
_GLUED = re.compile(r"(?<=[;,。.、!?])(?=\d{1,6}:)")
_CJK_SEP = re.compile(r"[;、。\n]+")
_SENTENCE_END = re.compile(r"(?<=[^\s.])[.!?]+(?=\s|$)")
_SEQUENCE_SPLIT = re.compile(
    rf"(?i),?\s+(?:and\s+)?then\b,?\s*|,\s*(?:after\s+that|afterwards?|next|finally|lastly)\b,?\s*"
    rf"|,?\s+and\s+(?=(?:{_HEAD})\b)|,\s+(?=(?:{_HEAD})\b)")
_LEAD_SEQUENCE = re.compile(
    r"(?i)^(?:first(?:ly)?|second(?:ly)?|third(?:ly)?|fourth(?:ly)?|fifth|next(?!\s+to\b)|then|finally|lastly"
    r"|last|after\s+that|afterwards?|subsequently|to\s+begin|to\s+start|now|and\s+then|and|please)\b(\s*[,:])?\s*")
_LEAD_SUBJECT = re.compile(
    rf"(?i)^{_SUBJECTS}\s+(?:will|should|must|needs?\s+to|has\s+to|have\s+to|can|would|shall)\s+")
_START_BY = re.compile(r"(?i)^(?:start|begin)\s+by\s+(\w+)")
_PARENS = re.compile(r"\([^()]*\)")
_FOLLOWS = re.compile(rf"(?i)^(?:{_HEAD}|{_SUBJECTS}\b|first|then|next|finally|start|begin)\b")
AMBIGUOUS = {"next", "last", "second", "now", "and"}  # sequence words only before a comma or a step
FUNCTION_WORDS = {"on", "in", "into", "onto", "to", "of", "the", "a", "an", "and", "at", "from", "with",
                  "inside", "near", "next", "top", "front", "then", "by", "over", "under"}


@dataclass(frozen=True)
class Steps:
    pieces: tuple[str, ...]  # one per step, as written (tidied), before word normalisation
    numbered: bool
    numbers: tuple[int, ...]  # as written, when numbered
    restyled: bool  # numbering other than "1:" was read as "1:"
    prose: bool  # sentences or sequence words were split into steps
    tidied: bool  # sequence words, subjects or remarks were removed from a step


def split_steps(body: str) -> Steps:
    text = body.strip()
    restyled_text = _restyle_numbers(text)
    numbered = split_numbered(restyled_text)
    if numbered:
        raw = [t for _, t, _ in numbered]
        prose = False
    else:
        raw, prose = _unnumbered(restyled_text)
    pieces = [tidy(p) for p in raw]
    return Steps(tuple(pieces), bool(numbered), tuple(n for n, _, _ in numbered), restyled_text != text, prose,
                 any(plain_words(a) != plain_words(b) for a, b in zip(raw, pieces)))


def _restyle_numbers(text: str) -> str:
    text = _STEP_WORD.sub(lambda m: f"{NUMBER_WORDS.index(m.group(1).lower()) + 1}:", text)
    text = _STEP.sub(r"\1:", text)
    text = _LINE_NUM.sub(r"\1:", text)
    text = _INLINE_NUM.sub(r"\1:", text)
    text = _CJK_NUM.sub(r"\1:", text)
    text = _SPACED.sub(r"\1:", text)
    return _GLUED.sub(" ", text)


def _unnumbered(text: str) -> tuple[list[str], bool]:
    pieces, parts = [], 0
    for part in _CJK_SEP.split(text):
        parts += bool(part.strip(" ,."))
        for sentence in _SENTENCE_END.split(part):
            pieces.extend(s for s in _SEQUENCE_SPLIT.split(sentence)
                          if s.strip(" ,.") and not _LEAD_SEQUENCE.fullmatch(s.strip(" ,.")))
    return pieces, len(pieces) > parts


def tidy(piece: str) -> str:
    """One step without its remarks and sequence words: "Then, the robot should grasp it (left)."
    -> "grasp it."."""
    text = _PARENS.sub(" ", piece).strip()
    while True:
        before = text
        seq = _LEAD_SEQUENCE.match(text)
        if seq and (seq.group(1) or seq.group().split()[0].lower() not in AMBIGUOUS
                    or _FOLLOWS.match(text[seq.end():])):
            text = text[seq.end():]
        text = _LEAD_SUBJECT.sub("", text)
        start = _START_BY.match(text)
        if start:
            text = imperative(start.group(1)) + text[start.end():]
        text = text.strip(" ,:")
        if text == before:
            return text


def imperative(word: str) -> str:
    """``grasping`` -> ``grasp``, ``placing`` -> ``place``, ``putting`` -> ``put``."""
    low = word.lower()
    for verb in HEADS:
        if low in (verb + "ing", verb[:-1] + "ing", verb + verb[-1] + "ing"):
            return verb
    return word


def looks_cut_off(piece: str) -> bool:
    """A last step that stops mid-clause: empty, a bare or half-written verb, or a trailing
    preposition or article ("place the bowl on")."""
    words = plain_words(piece).split()
    if not words:
        return True
    if words[-1] in FUNCTION_WORDS:
        return True
    return len(words) == 1 and any(a.startswith(words[0]) for a in HEADS)
