"""Plan executability: how much of a cleaned plan a reference executor can ground in the scene.

A clause counts when the shared instruction grammar (``bridgelang.text.grammar``) compiles it to
a known action, every object it names is in the episode's first-frame scene, and the place it
names exists there (a region that fits, a drawer that is there). ``it`` refers to the object or
place of the clause before. Every clause that does not ground gets its reason. It is computed
for every planner's plan, from the privileged scene on the harness side: the planner never sees
the scene through it.

A plan a reference executor cannot ground is a plan worth distrusting; the report sets fixes and
breaks against it.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridgelang.grounding.phrases import GroundingError, candidates, ground_object
from bridgelang.grounding.places import resolve_place
from bridgelang.text.clean import SEPARATOR
from bridgelang.text.grammar import LanguageError, compile_clause, normalise

DRAWER_LEVELS = ("top", "middle", "bottom")


@dataclass(frozen=True)
class Executability:
    fraction: float | None  # grounded clauses / clauses; None for a plan with no clauses
    reasons: tuple[str, ...]  # one per clause that does not ground: "2 'place bowl on shelf': ..."


def plan_executability(cleaned: str | None, scene) -> Executability:
    clauses = [c for c in (cleaned or "").split(SEPARATOR) if c.strip()]
    if not clauses:
        return Executability(None, ())
    memory: dict[str, str | None] = {"object": None, "place": None}
    reasons = []
    for number, clause in enumerate(clauses, 1):
        why = why_not_grounded(clause, scene, memory)
        if why is not None:
            reasons.append(f"{number} {clause!r}: {why}")
    return Executability((len(clauses) - len(reasons)) / len(clauses), tuple(reasons))


def why_not_grounded(clause: str, scene, memory: dict) -> str | None:
    """None when the clause grounds in ``scene``; else why not. ``memory`` carries ``it``."""
    try:
        skills = compile_clause(normalise(clause))
    except LanguageError as exc:
        return f"no known action: {exc}"
    try:
        for skill in skills:
            _ground(skill, scene, memory)
    except (GroundingError, LanguageError) as exc:
        return str(exc)
    return None


def _ground(skill, scene, memory: dict) -> None:
    if skill.verb in ("pick", "place", "push"):
        memory["object"] = _thing(scene, skill.obj, memory["object"], "object")
    if skill.verb == "place":
        target = _thing(scene, skill.target, memory["place"], "place")
        resolve_place(scene, skill.relation, target)
        memory["place"] = target
    elif skill.verb == "push":
        _thing(scene, skill.target, memory["place"], "place")
    elif skill.verb in ("open", "close"):
        phrase = _thing(scene, skill.obj, memory["place"], "place")
        fixture = ground_object(scene, phrase)
        has_levels = any(scene.has_joint(f"{fixture}_{lv}_level") for lv in DRAWER_LEVELS)
        if has_levels and not any(lv in phrase.split() for lv in DRAWER_LEVELS):
            raise GroundingError(f"{phrase!r}: which drawer? expected top, middle or bottom")
        memory["place"] = phrase
    elif skill.verb in ("turn_on", "turn_off"):
        memory["place"] = _thing(scene, skill.obj or "stove", memory["place"], "place")


def _thing(scene, phrase: str | None, previous: str | None, kind: str) -> str:
    """The phrase, checked against the scene; ``it`` is the previous object or place."""
    if phrase in (None, "", "it"):
        if previous is None:
            raise LanguageError(f"'it' refers to no earlier {kind}")
        return previous
    candidates(scene, phrase.removeprefix("each "))
    return phrase
