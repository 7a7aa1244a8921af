"""Compile an instruction into skills: pure text, no simulator.

``"pick up the black bowl next to the ramekin and place it on the plate"`` becomes
``[Skill("pick", "black bowl", qualifier=("next to", "ramekin")), Skill("place", "it", "on", "plate")]``.
Plans appended after ``?`` ("grasp black_bowl; place black_bowl on plate") use the same grammar.

Paraphrases mean what they say: verb synonyms ("grab", "set", "switch on", "slide open", "drop
into"), possessives ("the cabinet's middle drawer" is "the middle drawer of the cabinet", "the
stove's front" its front), "beside", an elided verb ("place the white mug on the left plate and
the yellow mug on the right plate"), a side with no "of" ("to the right": of the place before),
and clauses put after the one they follow ("close the door after putting the mug inside"). None
of this reads the BDDL goal or a table of LIBERO-PRO's sentences; "A and B" is left whole here,
and split by what the scene holds (``grounding.split_conjunction``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

PICK_VERBS = ("pick", "grasp", "take", "lift", "grab")
PLACE_VERBS = ("place", "put", "move", "set", "drop")
VERBS = (*PICK_VERBS, *PLACE_VERBS, "open", "close", "turn", "switch", "push", "slide")
# Spatial phrases that qualify which object is meant; longest first so "next to" wins over "to".
QUALIFIERS = ("between", "next to", "beside", "on top of", "in the", "on the", "from", "near", "at", "inside", "on", "in")
SAME_QUALIFIER = {"beside": "next to"}
SIDES = ("front_of", "behind")  # moving something to a side of a fixture slides it there: a push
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
    """``"task? plan."`` -> ("task", "plan"); no ``?`` -> (text, None). The plan is what follows
    the last ``?``: the fusion template appends it there, and a task worded as a question ("Would
    you mind ...? Thanks.") keeps its own."""
    task, sep, plan = text.rpartition("?")
    if not sep:
        return text.strip(), None
    plan = plan.strip().rstrip(".").strip()
    return task.strip(), (plan if sep and plan else None)


def normalise(text: str) -> str:
    text = text.lower().replace("_", " ").replace("\u2019", "'")
    text = _possessives(text)
    text = re.sub(r"[^a-z0-9 ;,]", " ", text)
    return re.sub(r"\s+", " ", text).strip()


_NOUN_END = {"and", "then", "on", "in", "into", "onto", "to", "of", "from", "with", "at", "inside", "near", "beside"}
_ARTICLE_WORDS = ("the", "a", "an")
_NOT_OWNER = {*_NOUN_END, *VERBS, "up", "it", "both"}


def _possessives(text: str) -> str:
    """``the cabinet's middle drawer`` -> ``the middle drawer of the cabinet``: the owner is the
    noun phrase before ``'s`` (back to its article), the owned part the one or two words after it,
    up to a preposition or conjunction."""
    words = text.split(" ")
    for i, w in enumerate(words):
        if not re.fullmatch(r"[a-z0-9]+'s", w):
            continue
        start = i
        while start > 0 and i - start < 3 and words[start - 1] not in _NOT_OWNER:
            start -= 1
            if words[start] in _ARTICLE_WORDS:
                break
        owner = words[start:i] + [w[:-2]]
        if owner[0] not in _ARTICLE_WORDS:
            owner = ["the", *owner]
        part = []
        for nxt in words[i + 1:i + 3]:
            if not re.fullmatch(r"[a-z0-9]+", nxt) or nxt in _NOUN_END:
                break
            part.append(nxt)
        if not part:
            return _possessives(" ".join(words[:i] + [w[:-2]] + words[i + 1:]))
        rewritten = words[:start] + ["the", *part, "of", *owner] + words[i + 1 + len(part):]
        return _possessives(" ".join(rewritten))
    return text


def clauses(text: str) -> list[str]:
    """Split on ``;``, ``then`` and on ``and`` when a new verb follows it; a clause that says it
    comes after another ("close it after placing the mug") is put after it."""
    verb_alt = "|".join(VERBS)
    parts = re.split(rf"\s*;\s*|,?\s+then\s+|,?\s+and\s+(?=(?:{verb_alt})\b)|,\s+(?=(?:{verb_alt})\b)", normalise(text))
    out = []
    for part in (p.strip(" ,") for p in parts if p.strip(" ,")):
        out.extend(_in_order(part))
    return out


def _in_order(clause: str) -> list[str]:
    m = re.match(r"^(.*?)\s+(after|before)\s+(\w+ing)\b\s*(.*)$", clause)
    if m is None or _imperative(m.group(3)) == m.group(3):
        return [clause]
    first, other = m.group(1), f"{_imperative(m.group(3))} {m.group(4)}".strip()
    return [other, first] if m.group(2) == "after" else [first, other]


def _imperative(word: str) -> str:
    """``putting`` -> ``put``, ``placing`` -> ``place``, ``turning`` -> ``turn``."""
    for verb in VERBS:
        if word in (verb + "ing", verb[:-1] + "ing", verb + verb[-1] + "ing"):
            return verb
    return word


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
    if head == "slide" and words[1:2] and words[1] in ("open", "close", "shut"):
        head, rest = ("close" if words[1] == "shut" else words[1]), " ".join(words[2:])
    if head in PICK_VERBS:
        return _pick(re.sub(r"^up\s+", "", rest))
    if head in PLACE_VERBS:
        return [_as_push(s) if head == "move" else s for part in _gapped(rest) for s in _put(part)]
    if head in ("open", "close"):
        return [Skill(head, obj=noun_phrase(rest) or "it")]
    if head in ("turn", "switch"):
        m = re.match(r"(on|off)\s+(.*)$", rest) or re.match(r"(.*?)\s+(on|off)$", rest)
        if not m:
            raise LanguageError(f"cannot tell on or off in {clause!r}")
        state, obj = (m.group(1), m.group(2)) if m.group(1) in ("on", "off") else (m.group(2), m.group(1))
        return [Skill(f"turn_{state}", obj=noun_phrase(obj))]
    if head in ("push", "slide"):
        obj, rel, target = _split_relation(rest, clause)
        return [Skill("push", obj=noun_phrase(obj), relation=rel, target=noun_phrase(target))]
    raise LanguageError(f"no known verb in clause {clause!r}; expected one of {', '.join(VERBS)}")


def _pick(phrase: str) -> list[Skill]:
    phrase = re.sub(r"\s+up$", "", phrase)
    noun, qualifier = split_qualifier(phrase)
    if not noun:
        raise LanguageError(f"nothing to pick in {phrase!r}")
    return [Skill("pick", obj=noun, qualifier=qualifier)]


def _gapped(rest: str) -> list[str]:
    """``white mug on left plate and yellow mug on right plate``: one verb for two placements.
    Split only when every part names its own place; "soup and sauce into basket" is one."""
    parts = re.split(r"\s+and\s+", rest)
    if len(parts) < 2 or rest.startswith("both "):
        return [rest]
    try:
        placed = [_split_relation(p, rest) for p in parts]
    except LanguageError:
        return [rest]
    return parts if all(obj for obj, _, _ in placed) else [rest]


def _as_push(skill: Skill) -> Skill:
    """"move the plate to the front of the stove": slid along the table, as a push."""
    if skill.relation in SIDES and skill.qualifier is None and not (skill.obj or "").startswith("each "):
        return Skill("push", obj=skill.obj, relation=skill.relation, target=skill.target)
    return skill


def _put(rest: str) -> list[Skill]:
    both = re.match(r"both\s+(.*)$", rest)
    obj, rel, target = _split_relation(both.group(1) if both else rest, rest)
    target = noun_phrase(target)
    if both:
        items = [noun_phrase(x) for x in re.split(r"\s+and\s+", obj)]
        if len(items) == 1:  # "both moka pots": every instance of that kind
            return [Skill("place", obj=f"each {items[0]}", relation=rel, target=target)]
        return [Skill("place", obj=i, relation=rel, target=target) for i in items]
    noun, qualifier = split_qualifier(obj)
    return [Skill("place", obj=noun or "it", relation=rel, target=target, qualifier=qualifier)]


def _split_relation(rest: str, clause: str) -> tuple[str, str, str]:
    """``"the bowl on top of the cabinet"`` -> ("the bowl", "on", "the cabinet")."""
    rest = re.sub(r"\bto (?:the )?(right|left)$", r"to the \1 of it", rest)  # "... to the right": of the place before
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
            relation = SAME_QUALIFIER.get(q, q.replace(" the", ""))
            return noun_phrase(noun), (relation, noun_phrase(f" {phrase} "[m.end():]))
    return noun_phrase(phrase), None


def noun_phrase(phrase: str) -> str:
    return re.sub(r"\s+", " ", _ARTICLES.sub(" ", phrase or "")).strip()
