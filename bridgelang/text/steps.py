"""A subgoals section as models write it, split into one step per clause.

Numbering comes as ``1:``, ``1.``, ``1)``, ``1 -``, ``1、``, ``Step 1:``, ``Step one:``, ordinals
with a colon (``First: ... Second: ... Finally: ...``, ``1st:``) or letters (``(a) ... (b) ...``);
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
ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth", "tenth")
ROMAN = ("i", "ii", "iii", "iv", "v", "vi", "vii", "viii", "ix", "x")
HEADS = tuple(sorted({a.split()[0] for a in ACTIONS}))  # the first word of every known action
_HEAD = "|".join(HEADS)
_SUBJECTS = r"(?:the\s+robot|the\s+arm|robot|i|we|you|it)"

_STEP_WORD = re.compile(rf"(?i)\bstep\s+({'|'.join(NUMBER_WORDS)})\b\s*[:.)\-]?\s*")
_STEP = re.compile(r"(?i)\bstep\s*#?\s*(\d{1,6})\s*[:.)\-]?\s*")
# "First:", "2nd -", "Finally:" -- only with a colon, a bracket or a spaced dash: "First, grasp"
# is prose (split by sentences), and "the 2nd shelf" or "first-aid" is no numbering.
_ORDINAL_MARK = re.compile(
    rf"(?i)(?:^|(?<=[\s.;,]))(?:(?P<word>{'|'.join(ORDINALS)})(?:ly)?|(?P<digit>\d{{1,2}})(?:st|nd|rd|th)"
    r"|(?P<then>then|next|finally|lastly|last|after\s+that))(?:\s+step)?(?:\s*[:)]|\s+[-\u2013\u2014](?=\s))\s*")
_LETTER_MARK = re.compile(r"(?im)(?:(?<=\s)|^)\((?P<paren>[a-j]|[ivx]{1,4})\)\s*|^[ \t]*(?P<line>[a-j])[.)][ \t]+")
_LINE_NUM = re.compile(r"(?m)^\s*(\d{1,6})\s*[.)\-]\s+")
_INLINE_NUM = re.compile(r"(?:(?<=\s)|^)(\d{1,6})[.)]\s+")
_CJK_NUM = re.compile(r"(?:(?<=[\s;,。])|^)(\d{1,6})\s*(?:[、)]|\.(?=[^\W\d]))\s*")  # 1、 1)x 1.x
_SPACED = re.compile(r"(?:(?<=[\s;,。.])|^)(\d{1,3})\s+(?::\s*|-\s+)")
_GLUED = re.compile(r"(?<=[;,。.、!?])(?=\d{1,6}:)")
_CJK_SEP = re.compile(r"[;、。\n]+")
_SENTENCE_END = re.compile(r"(?<=[^\s.])[.!?]+(?=\s|$)")
_SEQUENCE_SPLIT = re.compile(
    rf"(?i),?\s+(?:and\s+)?then\b,?\s*|,\s*(?:after\s+that|afterwards?|next|finally|lastly"
    rf"|(?:second|third|fourth|fifth)(?:ly)?)\b,?\s*|,?\s+(?:and|&)\s+(?=(?:{_HEAD})\b)|,\s+(?=(?:{_HEAD})\b)")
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
    text = _ordinals_as_numbers(_letters_as_numbers(text))
    text = _STEP_WORD.sub(lambda m: f"{NUMBER_WORDS.index(m.group(1).lower()) + 1}:", text)
    text = _STEP.sub(r"\1:", text)
    text = _LINE_NUM.sub(r"\1:", text)
    text = _INLINE_NUM.sub(r"\1:", text)
    text = _CJK_NUM.sub(r"\1:", text)
    text = _SPACED.sub(r"\1:", text)
    return _GLUED.sub(" ", text)


def _ordinals_as_numbers(text: str) -> str:
    """``First: x Second: y Finally: z`` -> ``1:x 2:y 3:z``, when the first mark is the first
    step; a ``then``/``finally`` mark takes the number after the one before it."""
    marks = list(_ORDINAL_MARK.finditer(text))
    if not marks or _ordinal_value(marks[0]) != 1:
        return text
    numbers, last = {}, 0
    for mark in marks:
        last = _ordinal_value(mark) or last + 1
        numbers[mark.start()] = last
    return _ORDINAL_MARK.sub(lambda m: f" {numbers[m.start()]}:", text)


def _ordinal_value(mark) -> int | None:
    if mark.group("word"):
        return ORDINALS.index(mark.group("word").lower()) + 1
    if mark.group("digit"):
        return int(mark.group("digit"))
    return None


def _letters_as_numbers(text: str) -> str:
    """``(a) x (b) y`` or ``(i) x (ii) y`` or lines ``a) x`` -> ``1:x 2:y``, only when the marks
    run a, b, c ... (or i, ii, iii ...) from the first, and there are two or the first opens the
    text: a lone "(a)" inside a step may be a remark."""
    marks = list(_LETTER_MARK.finditer(text))
    letters = [(m.group("paren") or m.group("line")).lower() for m in marks]
    leads = bool(marks) and not text[:marks[0].start()].strip()  # "(a)" before anything else numbers a step
    if not (len(letters) >= 2 or leads) or not any(letters == list(order[:len(letters)]) for order in ("abcdefghij", ROMAN)):
        return text
    numbers = {m.start(): i for i, m in enumerate(marks, 1)}
    return _LETTER_MARK.sub(lambda m: f" {numbers[m.start()]}:", text)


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


def ends_inside_a_name(piece: str, names) -> str | None:
    """The last word of a step when it is a strict beginning of one of ``names`` (the objects
    section's) and not itself a name: the answer stopped inside that name
    ("place black_bowl on pl" with ``plate`` an object). None otherwise, and always None with no
    names to compare: a last word that begins no name ("table") may well be complete."""
    words = plain_words(piece).split()
    if not words or words[-1] in names:
        return None
    last = words[-1]
    return last if any(name.startswith(last) and name != last for name in names) else None
