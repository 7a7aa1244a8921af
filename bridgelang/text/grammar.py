"""Compile an instruction into skills: pure text, no simulator.

``"pick up the black bowl next to the ramekin and place it on the plate"`` becomes
``[Skill("pick", "black bowl", qualifier=("next to", "ramekin")), Skill("place", "it", "on", "plate")]``.
Plans appended after ``?`` ("grasp black_bowl; place black_bowl on plate") use the same grammar.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

VERBS = ("pick", "grasp", "take", "lift", "place", "put", "open", "close", "turn", "push", "move")
# Spatial phrases that qualify which object is meant; longest first so "next to" wins over "to".
QUALIFIERS = ("between", "next to", "on top of", "in the", "on the", "from", "near", "at", "inside", "on", "in")
PLACE_RELATIONS = {
    "on top of": "on", "onto": "on", "on": "on", "into": "in", "in": "in", "inside": "in",
    "to the right of": "right_of", "to the left of": "left_of", "to the front of": "front_of",
    "in front of": "front_of", "behind": "behind", "to": "to", "at": "on",
}
_ARTICLES = re.compile(r"\b(the|a|an)\b")


class LanguageError(ValueError):
    """The instruction does not compile into skills; the message names the clause."""


@dataclass(frozen=True)
class Skill:
    verb: str  # pick, place, open, close, turn_on, turn_off, push
    obj: str | None = None  # noun phrase of the object acted on ("it" = the previous one)
    relation: str | None = None  # for place/push: on, in, right_of, ...
    target: str | None = None  # noun phrase of the place/push target
    qualifier: tuple[str, str] | None = None  # ("next to", "ramekin") selects among look-alikes


def split_instruction(text: str) -> tuple[str, str | None]:
    """``"task? plan."`` -> ("task", "plan"); no ``?`` -> (text, None)."""
    task, sep, plan = text.partition("?")
    plan = plan.strip().rstrip(".").strip()
    return task.strip(), (plan if sep and plan else None)


def normalise(text: str) -> str:
    text = text.lower().replace("_", " ")
    text = re.sub(r"[^a-z0-9 ;,]", " ", text)
    return re.sub(r"\s+", " ", text).strip()


def clauses(text: str) -> list[str]:
    """Split on ``;``, ``then`` and on ``and`` when a new verb follows it."""
    verb_alt = "|".join(VERBS)
    parts = re.split(rf"\s*;\s*|,?\s+then\s+|,?\s+and\s+(?=(?:{verb_alt})\b)|,\s+(?=(?:{verb_alt})\b)", normalise(text))
    return [p.strip(" ,") for p in parts if p.strip(" ,")]


def compile_instruction(text: str) -> list[Skill]:
    skills: list[Skill] = []
    for clause in clauses(text):
        skills.extend(compile_clause(clause))
    if not skills:
        raise LanguageError(f"no skill found in {text!r}")
    return skills


def compile_clause(clause: str) -> list[Skill]:
    words = clause.split()
    head = words[0] if words else ""
    rest = " ".join(words[1:])
    if head in ("pick", "grasp", "take", "lift"):
        return _pick(re.sub(r"^up\s+", "", rest))
    if head in ("place", "put", "move"):
        return _put(rest)
    if head in ("open", "close"):
        return [Skill(head, obj=_noun(rest) or "it")]
    if head == "turn":
        m = re.match(r"(on|off)\s+(.*)$", rest) or re.match(r"(.*?)\s+(on|off)$", rest)
        if not m:
            raise LanguageError(f"cannot tell on or off in {clause!r}")
        state, obj = (m.group(1), m.group(2)) if m.group(1) in ("on", "off") else (m.group(2), m.group(1))
        return [Skill(f"turn_{state}", obj=_noun(obj))]
    if head == "push":
        obj, rel, target = _split_relation(rest, clause)
        return [Skill("push", obj=_noun(obj), relation=rel, target=_noun(target))]
    raise LanguageError(f"no known verb in clause {clause!r}; expected one of {', '.join(VERBS)}")


def _pick(phrase: str) -> list[Skill]:
    phrase = re.sub(r"\s+up$", "", phrase)
    noun, qualifier = split_qualifier(phrase)
    if not noun:
        raise LanguageError(f"nothing to pick in {phrase!r}")
    return [Skill("pick", obj=noun, qualifier=qualifier)]


def _put(rest: str) -> list[Skill]:
    both = re.match(r"both\s+(.*)$", rest)
    obj, rel, target = _split_relation(both.group(1) if both else rest, rest)
    target = _noun(target)
    if both:
        items = [_noun(x) for x in re.split(r"\s+and\s+", obj)]
        if len(items) == 1:  # "both moka pots": every instance of that kind
            return [Skill("place", obj=f"each {items[0]}", relation=rel, target=target)]
        return [Skill("place", obj=i, relation=rel, target=target) for i in items]
    noun, qualifier = split_qualifier(obj)
    return [Skill("place", obj=noun or "it", relation=rel, target=target, qualifier=qualifier)]


def _split_relation(rest: str, clause: str) -> tuple[str, str, str]:
    """``"the bowl on top of the cabinet"`` -> ("the bowl", "on", "the cabinet")."""
    rels = sorted(PLACE_RELATIONS, key=len, reverse=True)
    pattern = r"\s(" + "|".join(re.escape(r) for r in rels) + r")(?:\s+(.*))?$"
    # The object's own qualifier ("bowl on the ramekin") could also match: take the last
    # relation whose remainder still names a target.
    best = None
    for m in re.finditer(pattern, " " + rest):
        best = m
        break
    if best is None:
        if rest.endswith(" inside") or rest.endswith(" in"):
            return rest.rsplit(" ", 1)[0], "in", "it"
        raise LanguageError(f"no target place in {clause!r}")
    obj = (" " + rest)[: best.start()].strip()
    target = (best.group(2) or "it").strip()
    return obj, PLACE_RELATIONS[best.group(1)], target


def split_qualifier(phrase: str) -> tuple[str, tuple[str, str] | None]:
    """``"the black bowl next to the ramekin"`` -> ("black bowl", ("next to", "ramekin"))."""
    for q in QUALIFIERS:
        m = re.search(rf"\s{re.escape(q)}\s", f" {phrase} ")
        if m and m.start() > 0:
            noun = f" {phrase} "[: m.start()]
            return _noun(noun), (q.replace(" the", ""), _noun(f" {phrase} "[m.end():]))
    return _noun(phrase), None


def _noun(phrase: str) -> str:
    return re.sub(r"\s+", " ", _ARTICLES.sub(" ", phrase or "")).strip()
