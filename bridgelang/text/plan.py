"""The three-part plan: typed model, canonical text, strict and lenient parsing.

    <objects> black_bowl:black:1 plate:gray:1 </objects>
    <relations> black_bowl:near:plate </relations>
    <subgoals> 1:grasp black_bowl 2:place black_bowl on plate </subgoals>

``parse_strict`` is the dataset's regex QC: it raises ``PlanError`` on any deviation.
``parse_lenient`` recovers what real VLM output looks like, reports every deviation as a
``Finding`` with a stable code, classifies degenerate output (the paper's "beans" loop), and
never raises. ``PlanError`` is the only exception bad text ever produces.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass, field

SECTIONS = ("objects", "relations", "subgoals")
ACTIONS = (
    "grasp", "pick", "pick up", "place", "put", "move", "open", "close", "turn on", "turn off", "push",
    "pull", "lift", "lower", "take", "release", "drop", "insert", "stack", "rotate", "turn", "slide",
    "pour", "wipe", "flip", "fold", "unfold", "press", "approach", "reach", "hold", "carry", "grab",
    "switch on", "switch off", "set", "bring", "transfer", "position", "lay",
)
NAME = r"[a-z0-9_]+(?:-[a-z0-9_]+)*"
COUNT = r"(?:\d+|many|some|several|few)"
OBJECT_RE = re.compile(rf"^({NAME}):({NAME}):({COUNT})$")
RELATION_RE = re.compile(rf"^({NAME}):({NAME}):({NAME})$")
SUBGOAL_SPLIT = re.compile(r"(?:^|\s)(\d{1,6}):")
MAX_TEXT = 20_000  # characters parsed; longer output is truncated first (and reported)
# Characters that render as nothing (zero-width space, ZWNJ, ZWJ, word joiner, BOM, soft hyphen,
# Mongolian vowel separator): copied into an object name they split it without showing.
INVISIBLE = "\u200b\u200c\u200d\u2060\ufeff\u00ad\u180e"


class PlanError(ValueError):
    """Bad plan text: ``code`` is stable, the message says what was wrong and where."""

    def __init__(self, code: str, message: str, position: int | None = None):
        where = f" at character {position}" if position is not None else ""
        super().__init__(f"{code}: {message}{where}")
        self.code, self.position = code, position


@dataclass(frozen=True)
class PlanObject:
    name: str
    attribute: str
    count: str

    def render(self) -> str:
        return f"{self.name}:{self.attribute}:{self.count}"


@dataclass(frozen=True)
class Relation:
    subject: str
    relation: str
    target: str

    def render(self) -> str:
        return f"{self.subject}:{self.relation}:{self.target}"


@dataclass(frozen=True)
class Subgoal:
    text: str  # "grasp black_bowl": verb phrase then arguments, without its number

    @property
    def verb(self) -> str | None:
        return subgoal_verb(self.text)


@dataclass(frozen=True)
class Plan:
    objects: tuple[PlanObject, ...] = ()
    relations: tuple[Relation, ...] = ()
    subgoals: tuple[Subgoal, ...] = ()

    def subgoal_text(self) -> str:
        """The numbered subgoals as written: ``1:grasp black_bowl 2:place black_bowl on plate``."""
        return " ".join(f"{i}:{s.text}" for i, s in enumerate(self.subgoals, 1))


@dataclass(frozen=True)
class Finding:
    code: str
    message: str
    position: int | None = None


@dataclass(frozen=True)
class ParseResult:
    """What lenient parsing recovered. ``plan`` is None when the text is degenerate."""

    plan: Plan | None
    findings: tuple[Finding, ...] = field(default_factory=tuple)
    degenerate: str | None = None  # "repetition", "truncation", "empty_subgoals", "no_plan"
    # On "truncation" inside the subgoals: the complete steps before the cut, for a reader of the
    # record. Never a plan to act on: the steps after the cut are missing.
    partial: Plan | None = None

    @property
    def codes(self) -> tuple[str, ...]:
        return tuple(f.code for f in self.findings)


def plain_words(text: str) -> str:
    """Lower-case words of any script, ``_`` and ``-`` kept, all other punctuation a space:
    ``"Place the bowl on l'assiette."`` -> ``"place the bowl on l assiette"``. Marks (category M)
    stay, so Devanagari or Arabic words are not cut apart."""
    chars = ("" if c in INVISIBLE else c if c in "_- " or unicodedata.category(c)[0] in "LMN" else " "
             for c in text.lower())
    words = [w.strip("-") for w in "".join(chars).split()]
    return " ".join(w for w in words if w and w.strip("_-"))


def subgoal_verb(text: str) -> str | None:
    words = text.split()
    for n in (2, 1):
        if len(words) >= n and " ".join(words[:n]) in ACTIONS:
            return " ".join(words[:n])
    return None


def render(plan: Plan) -> str:
    objects = " ".join(o.render() for o in plan.objects)
    relations = " ".join(r.render() for r in plan.relations)
    return (f"<objects> {objects} </objects> <relations> {relations} </relations> "
            f"<subgoals> {plan.subgoal_text()} </subgoals>").replace("  ", " ")


# -- strict ----------------------------------------------------------------------------------
_STRICT = re.compile(
    r"^\s*<objects>(?P<objects>.*?)</objects>\s*<relations>(?P<relations>.*?)</relations>\s*"
    r"<subgoals>(?P<subgoals>.*?)</subgoals>\s*$",
    re.S,
)


def parse_strict(text: str) -> Plan:
    if not isinstance(text, str):
        raise PlanError("NOT_TEXT", f"expected a string, got {type(text).__name__}")
    for name in SECTIONS:
        for tag in (f"<{name}>", f"</{name}>"):
            n = text.count(tag)
            if n != 1:
                raise PlanError("TAG_COUNT", f"{tag} appears {n} times, expected exactly once",
                                text.find(tag) if n else None)
    m = _STRICT.match(text)
    if not m:
        raise PlanError("TAG_ORDER", "expected <objects>, <relations>, <subgoals> in that order, nothing around them")
    for name in SECTIONS:
        if "<" in m.group(name) or ">" in m.group(name):
            raise PlanError("NESTED_TAG", f"a tag inside <{name}>", m.start(name) + m.group(name).find("<"))
    objects = tuple(_strict_items(m, "objects", OBJECT_RE, PlanObject))
    relations = tuple(_strict_items(m, "relations", RELATION_RE, Relation))
    subgoals = tuple(_strict_subgoals(m.group("subgoals"), m.start("subgoals")))
    return Plan(objects, relations, subgoals)


def parses_strictly(raw: str | None) -> bool:
    """The paper's format consistency: the strict parser accepts the output as written."""
    try:
        parse_strict((raw or "").strip())
    except PlanError:
        return False
    return True


def _strict_items(m, section, pattern, kind):
    for item in m.group(section).split():
        hit = pattern.match(item)
        if not hit:
            raise PlanError("BAD_ITEM", f"{section} item {item!r} does not match its signature "
                            f"({'name:attribute:count' if kind is PlanObject else 'a:relation:b'})",
                            m.start(section) + m.group(section).find(item))
        yield kind(*hit.groups())


def _strict_subgoals(body: str, offset: int):
    numbered = split_numbered(body)
    if body.strip() and not numbered:
        raise PlanError("BAD_NUMBERING", "subgoals must be numbered 1:..., 2:...", offset)
    for expected, (number, text, pos) in enumerate(numbered, 1):
        if number != expected:
            raise PlanError("BAD_NUMBERING", f"subgoal {number} where {expected} was expected", offset + pos)
        if not text or re.search(r"[^a-z0-9_ \-]", text) or "  " in text:
            raise PlanError("BAD_ITEM", f"subgoal {number} {text!r} is not lower-case words", offset + pos)
        if subgoal_verb(text) is None:
            raise PlanError("UNKNOWN_VERB", f"subgoal {number} {text!r} starts with no known action "
                            f"(expected one of: {', '.join(ACTIONS)})", offset + pos)
        yield Subgoal(text)


def split_numbered(body: str) -> list[tuple[int, str, int]]:
    """``"1:grasp x 2:place x on y"`` -> [(1, "grasp x", 0), (2, "place x on y", 10)]."""
    marks = list(SUBGOAL_SPLIT.finditer(body))
    if not marks or body[: marks[0].start()].strip():
        return []
    out = []
    for i, mk in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(body)
        out.append((int(mk.group(1)), body[mk.end():end].strip(), mk.start()))
    return out
